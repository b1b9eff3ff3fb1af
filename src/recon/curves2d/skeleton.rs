//! The projected body skeleton as 2D bone segments, grouped by limb: which limb a boundary point is
//! nearest to, the limb's direction there, which way the body points, and which side faces the camera.

// Joint numbers are SMPL's (crate::body::JOINT_NAMES). Collar bones belong to the neck group: the
// neckline reaches them, while an armhole or a sleeve sits around the shoulder joint and beyond.

use crate::body::NUM_JOINTS;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Limb {
    /// Spine, neck, head and collar bones.
    Trunk,
    LeftArm,
    RightArm,
    LeftLeg,
    RightLeg,
}

const PELVIS: usize = 0;
const NECK: usize = 12;

/// Bones as (limb, proximal joint, distal joint, counts for direction).
const BONES: [(Limb, usize, usize, bool); 17] = [
    (Limb::Trunk, 0, 3, true),
    (Limb::Trunk, 3, 6, true),
    (Limb::Trunk, 6, 9, true),
    (Limb::Trunk, 9, 12, true),
    (Limb::Trunk, 12, 15, true),
    (Limb::Trunk, 12, 13, false),
    (Limb::Trunk, 12, 14, false),
    (Limb::LeftArm, 16, 18, true),
    (Limb::LeftArm, 18, 20, true),
    (Limb::LeftArm, 20, 22, true),
    (Limb::RightArm, 17, 19, true),
    (Limb::RightArm, 19, 21, true),
    (Limb::RightArm, 21, 23, true),
    (Limb::LeftLeg, 1, 4, true),
    (Limb::LeftLeg, 4, 7, true),
    (Limb::RightLeg, 2, 5, true),
    (Limb::RightLeg, 5, 8, true),
];

/// Feet (ankle to toe) count for the leg a point is nearest to, not for its direction.
const FEET: [(Limb, usize, usize); 2] = [(Limb::LeftLeg, 7, 10), (Limb::RightLeg, 8, 11)];

pub(crate) struct Skeleton {
    joints: [[f32; 2]; NUM_JOINTS],
    /// Unit vector from the pelvis towards the ankles: "down the body" in the image.
    pub down: [f32; 2],
    /// Pelvis to neck, pixels: the scale of the body in the image.
    pub torso_px: f32,
    /// Which side is nearer the camera when left and right limbs overlap in the image; None when the
    /// joints cannot say (facing the camera or away, where limbs do not overlap anyway).
    pub near_left: Option<bool>,
}

/// The nearest bone of a limb: its distance and the unit direction of the nearest directional bone.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Nearest {
    pub distance: f32,
    pub direction: [f32; 2],
    /// Which directional bone of the limb, counted from the body (arm: upper arm, forearm, hand),
    /// and where along it (0 proximal, 1 distal) the point projects.
    pub bone: usize,
    pub along: f32,
}

fn sub(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn unit(v: [f32; 2]) -> Option<[f32; 2]> {
    let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
    (n > 1e-6 && n.is_finite()).then(|| [v[0] / n, v[1] / n])
}

pub(crate) fn dot(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}

/// Distance from p to the segment ab (infinite when a joint is unknown).
pub(crate) fn segment_distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let ab = sub(b, a);
    let ap = sub(p, a);
    let len2 = dot(ab, ab);
    let t = if len2 > 1e-12 {
        (dot(ap, ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1]];
    let r = dot(d, d).sqrt();
    if r.is_finite() { r } else { f32::INFINITY }
}

impl Skeleton {
    pub fn new(joints: &[[f32; 2]; NUM_JOINTS]) -> Self {
        let j = *joints;
        let ankles = [0.5 * (j[7][0] + j[8][0]), 0.5 * (j[7][1] + j[8][1])];
        let down = unit(sub(ankles, j[PELVIS]))
            .or_else(|| unit(sub(j[PELVIS], j[NECK])))
            .unwrap_or([0.0, 1.0]);
        let up = sub(j[NECK], j[PELVIS]);
        let torso_px = dot(up, up).sqrt();
        let torso_px = if torso_px.is_finite() && torso_px > 1.0 {
            torso_px
        } else {
            100.0
        };
        // Toes point where the body faces. Facing image-right with the head up (a cross product > 0 in
        // y-down pixels) puts the subject's right side nearer the camera.
        let toes = [
            0.5 * (j[10][0] - j[7][0] + j[11][0] - j[8][0]),
            0.5 * (j[10][1] - j[7][1] + j[11][1] - j[8][1]),
        ];
        let cross = up[0] * toes[1] - up[1] * toes[0];
        let toe_len = dot(toes, toes).sqrt();
        let near_left =
            (cross.is_finite() && toe_len > 0.02 * torso_px && cross.abs() > 0.3 * toe_len * torso_px)
                .then_some(cross < 0.0);
        Self {
            joints: j,
            down,
            torso_px,
            near_left,
        }
    }

    /// The head and neck joints, which lie on the head's skin when it is seen.
    pub fn head_points(&self) -> [[f32; 2]; 2] {
        [self.joints[15], self.joints[NECK]]
    }

    /// Distance from p to the neck joint (infinite when unknown).
    pub fn neck_distance(&self, p: [f32; 2]) -> f32 {
        segment_distance(p, self.joints[NECK], self.joints[NECK])
    }

    /// The nearest bone of `limb` to p.
    pub fn nearest(&self, limb: Limb, p: [f32; 2]) -> Nearest {
        let mut best = Nearest {
            distance: f32::INFINITY,
            direction: self.down,
            bone: 0,
            along: 0.0,
        };
        let mut best_dir = f32::INFINITY;
        let mut bone = 0;
        for &(l, a, b, directional) in &BONES {
            if l != limb {
                continue;
            }
            let (ja, jb) = (self.joints[a], self.joints[b]);
            let d = segment_distance(p, ja, jb);
            if d < best.distance {
                best.distance = d;
            }
            if directional {
                if d < best_dir
                    && let Some(u) = unit(sub(jb, ja))
                {
                    best_dir = d;
                    best.direction = u;
                    best.bone = bone;
                    let len = dot(sub(jb, ja), sub(jb, ja)).sqrt();
                    best.along = (dot(sub(p, ja), u) / len).clamp(0.0, 1.0);
                }
                bone += 1;
            }
        }
        for &(l, a, b) in &FEET {
            if l == limb {
                best.distance = best
                    .distance
                    .min(segment_distance(p, self.joints[a], self.joints[b]));
            }
        }
        best
    }

    /// The limb among `limbs` nearest to p, with its nearest bone. Left and right limbs within the tie
    /// margin of each other go to the side nearer the camera when that is known.
    pub fn nearest_of(&self, limbs: &[Limb], p: [f32; 2], tie_ratio: f32) -> Option<(Limb, Nearest)> {
        let mut all: Vec<(Limb, Nearest)> = limbs.iter().map(|&l| (l, self.nearest(l, p))).collect();
        all.sort_by(|a, b| a.1.distance.total_cmp(&b.1.distance));
        let first = *all.first()?;
        if !first.1.distance.is_finite() {
            return None;
        }
        let Some(&second) = all.get(1) else {
            return Some(first);
        };
        let pair = |l: Limb| match l {
            Limb::LeftArm => Some((Limb::RightArm, true)),
            Limb::RightArm => Some((Limb::LeftArm, false)),
            Limb::LeftLeg => Some((Limb::RightLeg, true)),
            Limb::RightLeg => Some((Limb::LeftLeg, false)),
            Limb::Trunk => None,
        };
        if let (Some((mirror, first_is_left)), Some(near_left)) = (pair(first.0), self.near_left)
            && second.0 == mirror
            && second.1.distance - first.1.distance < tie_ratio * self.torso_px
            && near_left != first_is_left
        {
            return Some(second);
        }
        Some(first)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A front-facing stick figure, 100 px torso, subject's left on the image right.
    fn front() -> [[f32; 2]; NUM_JOINTS] {
        let mut j = [[0.0f32; 2]; NUM_JOINTS];
        j[0] = [100.0, 200.0];
        j[1] = [110.0, 205.0];
        j[2] = [90.0, 205.0];
        j[3] = [100.0, 170.0];
        j[4] = [112.0, 260.0];
        j[5] = [88.0, 260.0];
        j[6] = [100.0, 140.0];
        j[7] = [114.0, 320.0];
        j[8] = [86.0, 320.0];
        j[9] = [100.0, 120.0];
        j[10] = [116.0, 326.0];
        j[11] = [84.0, 326.0];
        j[12] = [100.0, 100.0];
        j[13] = [108.0, 105.0];
        j[14] = [92.0, 105.0];
        j[15] = [100.0, 80.0];
        j[16] = [125.0, 108.0];
        j[17] = [75.0, 108.0];
        j[18] = [145.0, 150.0];
        j[19] = [55.0, 150.0];
        j[20] = [160.0, 190.0];
        j[21] = [40.0, 190.0];
        j[22] = [164.0, 200.0];
        j[23] = [36.0, 200.0];
        j
    }

    #[test]
    fn down_points_to_the_ankles_and_sides_are_the_subjects() {
        let s = Skeleton::new(&front());
        assert!(s.down[1] > 0.99, "{:?}", s.down);
        assert_eq!(s.torso_px, 100.0);
        let limbs = [Limb::Trunk, Limb::LeftArm, Limb::RightArm];
        assert_eq!(
            s.nearest_of(&limbs, [158.0, 185.0], 0.08).unwrap().0,
            Limb::LeftArm
        );
        assert_eq!(
            s.nearest_of(&limbs, [42.0, 185.0], 0.08).unwrap().0,
            Limb::RightArm
        );
        assert_eq!(s.nearest_of(&limbs, [100.0, 110.0], 0.08).unwrap().0, Limb::Trunk);
        // Toes point at the camera (down in the image): no side is known to be nearer.
        assert_eq!(s.near_left, None);
    }

    #[test]
    fn overlapping_limbs_go_to_the_side_facing_the_camera() {
        // Side view facing image right: both arms hang at the same place, toes point right.
        let mut j = front();
        for (l, r) in [
            (16, 17),
            (18, 19),
            (20, 21),
            (22, 23),
            (1, 2),
            (4, 5),
            (7, 8),
            (10, 11),
        ] {
            j[l][0] = 100.0 + 0.5;
            j[r][0] = 100.0 - 0.5;
        }
        j[10] = [125.0, 326.0];
        j[11] = [125.0, 326.0];
        let s = Skeleton::new(&j);
        assert_eq!(s.near_left, Some(false));
        let limbs = [Limb::LeftArm, Limb::RightArm];
        assert_eq!(
            s.nearest_of(&limbs, [103.0, 190.0], 0.08).unwrap().0,
            Limb::RightArm
        );
        // Facing image left instead: the left side is near.
        j[10] = [75.0, 326.0];
        j[11] = [75.0, 326.0];
        let s = Skeleton::new(&j);
        assert_eq!(s.near_left, Some(true));
        assert_eq!(
            s.nearest_of(&limbs, [97.0, 190.0], 0.08).unwrap().0,
            Limb::LeftArm
        );
    }

    #[test]
    fn unknown_joints_give_no_limb() {
        let s = Skeleton::new(&[[f32::NAN; 2]; NUM_JOINTS]);
        assert_eq!(s.down, [0.0, 1.0]);
        assert!(s.nearest_of(&[Limb::LeftArm], [1.0, 1.0], 0.08).is_none());
    }
}
