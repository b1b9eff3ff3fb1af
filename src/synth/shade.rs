//! Appearance and labels of synthetic frames: ATR labels of body parts and garments, skin and garment
//! colours, procedural textures, the background, and the parsing and image noise of `--noise`.

// "Left" is the subject's left throughout (SCHP labels the person's left): the body's +x side in
// canonical space, which appears on the image's right while the subject faces the camera.

use super::garment::{Pattern, PatternKind};
use super::rng::Rng;
use crate::body::{BodyModel, NUM_JOINTS, ShapedBody, joint_index};
use crate::garment::GarmentType;
use crate::geometry::mesh::dot;

pub const BACKGROUND: u8 = 0;
pub const HAIR: u8 = 2;
pub const UPPER_CLOTHES: u8 = 4;
pub const SKIRT: u8 = 5;
pub const PANTS: u8 = 6;
pub const DRESS: u8 = 7;
pub const LEFT_SHOE: u8 = 9;
pub const RIGHT_SHOE: u8 = 10;
pub const FACE: u8 = 11;
pub const LEFT_LEG: u8 = 12;
pub const RIGHT_LEG: u8 = 13;
pub const LEFT_ARM: u8 = 14;
pub const RIGHT_ARM: u8 = 15;

/// The ATR label SCHP gives a garment type (ATR has no coat: coats are upper-clothes).
pub fn garment_label(g: GarmentType) -> u8 {
    match g {
        GarmentType::ShortSleeveUpper
        | GarmentType::LongSleeveUpper
        | GarmentType::NoSleeveUpper
        | GarmentType::Tube
        | GarmentType::Coat => UPPER_CLOTHES,
        GarmentType::Dress => DRESS,
        GarmentType::Skirt => SKIRT,
        GarmentType::LongPants | GarmentType::ShortPants => PANTS,
    }
}

/// The ATR label of each body vertex, from its dominant skinning joint: head and neck are face (hair on
/// the top and back of the head), shoulders to hands are arms, hips and knees legs, ankles and feet
/// shoes. ATR has no class for bare torso skin; it is labelled face (as neck skin), and the pelvis's
/// skin takes the leg label of its side.
pub fn body_labels(body: &BodyModel, shaped: &ShapedBody) -> Vec<u8> {
    let j = |name: &str| joint_index(name).unwrap_or(0);
    let head = shaped.joints[j("head")].map(|x| x as f32);
    let top = shaped.vertices.iter().map(|v| v[1]).fold(f32::MIN, f32::max);
    let side = |x: f32, left: u8, right: u8| if x >= 0.0 { left } else { right };
    let mut table = [FACE; NUM_JOINTS];
    for (name, label) in [
        ("left_collar", LEFT_ARM),
        ("left_shoulder", LEFT_ARM),
        ("left_elbow", LEFT_ARM),
        ("left_wrist", LEFT_ARM),
        ("left_hand", LEFT_ARM),
        ("right_collar", RIGHT_ARM),
        ("right_shoulder", RIGHT_ARM),
        ("right_elbow", RIGHT_ARM),
        ("right_wrist", RIGHT_ARM),
        ("right_hand", RIGHT_ARM),
        ("left_hip", LEFT_LEG),
        ("left_knee", LEFT_LEG),
        ("right_hip", RIGHT_LEG),
        ("right_knee", RIGHT_LEG),
        ("left_ankle", LEFT_SHOE),
        ("left_foot", LEFT_SHOE),
        ("right_ankle", RIGHT_SHOE),
        ("right_foot", RIGHT_SHOE),
    ] {
        table[j(name)] = label;
    }
    let head_joint = j("head");
    body.weights
        .iter()
        .zip(&shaped.vertices)
        .map(|(w, p)| {
            let dominant = (0..NUM_JOINTS)
                .max_by(|&a, &b| w[a].total_cmp(&w[b]).then(b.cmp(&a)))
                .unwrap_or(0);
            if dominant == 0 {
                return side(p[0], LEFT_LEG, RIGHT_LEG);
            }
            if dominant == head_joint {
                let crown = p[1] > head[1] + 0.4 * (top - head[1]);
                let back = p[2] < head[2] - 0.02 && p[1] > head[1] - 0.03;
                if crown || back {
                    return HAIR;
                }
            }
            table[dominant]
        })
        .collect()
}

/// Skin, hair and shoe colours of the subject.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BodyColours {
    pub skin: [u8; 3],
    pub hair: [u8; 3],
    pub shoes: [u8; 3],
}

impl BodyColours {
    pub fn sample(rng: &mut Rng) -> Self {
        let tone = rng.range(0.0, 1.0);
        let skin = [
            (235.0 - 90.0 * tone) as u8,
            (190.0 - 95.0 * tone) as u8,
            (160.0 - 95.0 * tone) as u8,
        ];
        let hair = [[40, 28, 20], [90, 60, 35], [20, 20, 22], [150, 110, 60]][rng.below(4)];
        let shoes = [[45, 45, 55], [230, 230, 230], [90, 50, 30]][rng.below(3)];
        Self { skin, hair, shoes }
    }

    pub fn of_label(&self, label: u8) -> [u8; 3] {
        match label {
            HAIR => self.hair,
            LEFT_SHOE | RIGHT_SHOE => self.shoes,
            _ => self.skin,
        }
    }
}

/// Value noise in [0, 1] on the integer lattice, trilinearly interpolated.
fn value_noise(p: [f32; 3], salt: u64) -> f32 {
    let hash = |i: i32, j: i32, k: i32| -> f32 {
        let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ (k as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
            ^ salt;
        h ^= h >> 33;
        h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
        h ^= h >> 33;
        (h >> 40) as f32 / (1u64 << 24) as f32
    };
    let f = p.map(f32::floor);
    let t = [p[0] - f[0], p[1] - f[1], p[2] - f[2]].map(|x| x * x * (3.0 - 2.0 * x));
    let (i, j, k) = (f[0] as i32, f[1] as i32, f[2] as i32);
    let mut v = 0.0;
    for c in 0..8 {
        let (dx, dy, dz) = (c & 1, (c >> 1) & 1, (c >> 2) & 1);
        let w = (if dx == 1 { t[0] } else { 1.0 - t[0] })
            * (if dy == 1 { t[1] } else { 1.0 - t[1] })
            * (if dz == 1 { t[2] } else { 1.0 - t[2] });
        v += w * hash(i + dx, j + dy, k + dz);
    }
    v
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A garment's colour (0-255 floats) at canonical position `p`.
pub fn pattern_albedo(pattern: &Pattern, p: [f32; 3]) -> [f32; 3] {
    let tau = std::f32::consts::TAU;
    let t = match pattern.kind {
        PatternKind::Stripes => {
            smoothstep(-0.2, 0.2, (tau * dot(pattern.direction, p) / pattern.scale).sin())
        }
        PatternKind::Checks => {
            let s = (tau * p[0] / pattern.scale).sin()
                * (tau * p[1] / pattern.scale).sin()
                * (tau * (p[2] + 0.25 * pattern.scale) / pattern.scale).sin();
            smoothstep(-0.05, 0.05, s)
        }
        PatternKind::Noise => {
            let q = p.map(|x| x / pattern.scale);
            let n = 0.65 * value_noise(q, 17) + 0.35 * value_noise(q.map(|x| 2.3 * x), 29);
            smoothstep(0.35, 0.65, n)
        }
    };
    std::array::from_fn(|k| pattern.base[k] as f32 * (1.0 - t) + pattern.accent[k] as f32 * t)
}

/// The backdrop: a wall with soft vertical panels above a darker floor.
pub fn background(x: usize, y: usize, width: usize, height: usize, tint: [f32; 3]) -> [f32; 3] {
    let v = y as f32 / height.max(1) as f32;
    let u = x as f32 / width.max(1) as f32;
    let floor = v > 0.88;
    let panel = 0.04 * (std::f32::consts::TAU * 6.0 * u).sin();
    let k = if floor {
        0.62 - 0.1 * (v - 0.88)
    } else {
        0.95 - 0.2 * v + panel
    };
    tint.map(|c| c * k)
}

/// Grows or shrinks every label region of a parsing map by a random 1..=r pixels (per region), as a
/// real parser's boundaries wander. Regions are processed in label order; a shrinking region hands
/// its border pixels to the neighbouring label.
pub fn perturb_parsing(map: &mut [u8], width: usize, height: usize, radius: (u32, u32), rng: &mut Rng) {
    let mut present = [false; 256];
    let (mut x0, mut y0, mut x1, mut y1) = (width, height, 0usize, 0usize);
    for (i, &l) in map.iter().enumerate() {
        if l != BACKGROUND {
            present[l as usize] = true;
            let (x, y) = (i % width, i / width);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
    }
    if x0 > x1 {
        return;
    }
    let pad = radius.1 as usize + 1;
    let (x0, y0) = (x0.saturating_sub(pad), y0.saturating_sub(pad));
    let (x1, y1) = ((x1 + pad).min(width - 1), (y1 + pad).min(height - 1));
    let mut scratch = map.to_vec();
    for label in 1..=255u8 {
        if !present[label as usize] {
            continue;
        }
        let grow = rng.unit() < 0.5;
        let r = radius.0 + rng.below((radius.1 - radius.0 + 1) as usize) as u32;
        for _ in 0..r {
            scratch.copy_from_slice(map);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let i = y * width + x;
                    let here = scratch[i];
                    let mut neighbour = None;
                    for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        if nx < 0 || ny < 0 || nx >= width as i64 || ny >= height as i64 {
                            continue;
                        }
                        let n = scratch[ny as usize * width + nx as usize];
                        let hit = if grow { n == label } else { n != label };
                        if hit {
                            neighbour = Some(n);
                            break;
                        }
                    }
                    match (grow, neighbour) {
                        (true, Some(_)) if here != label => map[i] = label,
                        (false, Some(n)) if here == label => map[i] = n,
                        _ => {}
                    }
                }
            }
        }
    }
}

/// Adds Gaussian noise of `sigma` (0-255 units) to every channel.
pub fn add_image_noise(pixels: &mut [u8], sigma: f32, rng: &mut Rng) {
    for p in pixels {
        *p = (*p as f32 + sigma * rng.gauss()).round().clamp(0.0, 255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growing_and_shrinking_move_boundaries_by_the_radius() {
        let (w, h) = (40, 40);
        let square = |map: &mut Vec<u8>| {
            for y in 10..30 {
                for x in 10..30 {
                    map[y * w + x] = 4;
                }
            }
        };
        let mut counts = Vec::new();
        for seed in 0..8 {
            let mut map = vec![0u8; w * h];
            square(&mut map);
            perturb_parsing(&mut map, w, h, (2, 2), &mut Rng::stream(seed, "parsing", 0));
            counts.push(map.iter().filter(|&&l| l == 4).count());
        }
        // A 20x20 square grown by 2 (4-neighbour steps: a diamond-cornered 24x24) or shrunk to 16x16.
        assert!(
            counts.iter().all(|&c| c == 16 * 16 || c == 24 * 24 - 4 * 3),
            "{counts:?}"
        );
        assert!(counts.contains(&256) && counts.contains(&564), "{counts:?}");
    }

    #[test]
    fn patterns_use_both_colours_and_noise_is_bounded() {
        for kind in [PatternKind::Stripes, PatternKind::Checks, PatternKind::Noise] {
            let pattern = Pattern {
                kind,
                base: [200, 0, 0],
                accent: [0, 0, 200],
                scale: 0.05,
                direction: [0.0, 1.0, 0.0],
            };
            let reds: Vec<f32> = (0..400)
                .map(|i| pattern_albedo(&pattern, [0.013 * i as f32, 0.007 * i as f32, 0.003 * i as f32])[0])
                .collect();
            assert!(
                reds.iter().any(|&r| r > 150.0) && reds.iter().any(|&r| r < 50.0),
                "{kind:?}"
            );
        }
        let mut px = vec![128u8; 1000];
        add_image_noise(&mut px, 5.0, &mut Rng::stream(1, "image", 0));
        let mean = px.iter().map(|&p| p as f32).sum::<f32>() / 1000.0;
        assert!((mean - 128.0).abs() < 1.0 && px.iter().any(|&p| p != 128));
    }
}
