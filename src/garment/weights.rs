//! Skinning weights of a garment: the body's skinning field where the garment lies, except that a
//! skirt's or dress's hanging tube leans towards the pelvis's weights the lower it hangs.

// Read off the field alone, a hem between the knees takes the nearest leg's weights, and the tube
// splits between the legs as soon as they part. Cloth hangs from the hips: the deeper a vertex of the
// tube, the larger the pelvis's share, so the hem follows the hips and only partly the legs.

use crate::body::{NUM_JOINTS, SkinningField, WeightSource};
use crate::garment::{GarmentType, Template};

/// The tube starts this far below the pelvis joint (metres): where templates stop following the body.
pub const HANG_BELOW_PELVIS: f32 = 0.07;
/// The pelvis's share of a tube vertex's weights at the top of the tube and at its lowest point.
pub const PELVIS_SHARE: [f32; 2] = [0.2, 0.7];

/// Canonical height where a skirt's or dress's tube starts to hang, for the subject's pelvis joint.
pub fn hang_top(pelvis: [f32; 3]) -> f32 {
    pelvis[1] - HANG_BELOW_PELVIS
}

/// Whether a garment type has a hanging tube.
pub fn hangs(garment: GarmentType) -> bool {
    matches!(garment, GarmentType::Dress | GarmentType::Skirt)
}

/// The hanging rule of one skirt or dress: where its tube starts and ends, and the pelvis's weights.
#[derive(Debug, Clone, Copy)]
pub struct Hanging {
    top: f32,
    depth: f32,
    centre: [f32; NUM_JOINTS],
}

impl Hanging {
    /// The rule for `template` (None for garments that do not hang), with the subject's pelvis joint at
    /// `pelvis` (canonical, y up).
    pub fn of(template: &Template, field: &SkinningField, pelvis: [f32; 3]) -> Option<Self> {
        if !hangs(template.garment_type) {
            return None;
        }
        let top = hang_top(pelvis);
        let bottom = template.mesh.vertices.iter().map(|p| p[1]).fold(top, f32::min);
        Some(Self {
            top,
            depth: (top - bottom).max(1e-3),
            centre: field.weights_at(pelvis),
        })
    }

    /// The pelvis's share at height y, and its derivative along y.
    fn share(&self, y: f32) -> (f32, f32) {
        if y >= self.top {
            return (0.0, 0.0);
        }
        let t = (self.top - y) / self.depth;
        let slope = PELVIS_SHARE[1] - PELVIS_SHARE[0];
        if t >= 1.0 {
            (PELVIS_SHARE[1], 0.0)
        } else {
            (PELVIS_SHARE[0] + slope * t, -slope / self.depth)
        }
    }

    /// Field weights `w` (with gradient `dw`) at p, leaned towards the pelvis. Both rows sum to 1, and
    /// so does the blend.
    pub fn blend(
        &self,
        p: [f32; 3],
        w: [f32; NUM_JOINTS],
        dw: [[f32; 3]; NUM_JOINTS],
    ) -> ([f32; NUM_JOINTS], [[f32; 3]; NUM_JOINTS]) {
        let (b, db) = self.share(p[1]);
        if b == 0.0 {
            return (w, dw);
        }
        let out = std::array::from_fn(|j| (1.0 - b) * w[j] + b * self.centre[j]);
        let grad = std::array::from_fn(|j| {
            let mut g = dw[j].map(|x| (1.0 - b) * x);
            g[1] += (self.centre[j] - w[j]) * db;
            g
        });
        (out, grad)
    }
}

/// A garment's weight source: the field, with the hanging rule when the garment has one.
pub struct GarmentWeights<'a> {
    pub field: &'a SkinningField,
    pub hanging: Option<Hanging>,
}

impl WeightSource for GarmentWeights<'_> {
    fn weights_and_gradient(&self, p: [f32; 3]) -> ([f32; NUM_JOINTS], [[f32; 3]; NUM_JOINTS]) {
        let (w, dw) = self.field.weights_and_gradient(p);
        match &self.hanging {
            Some(h) => h.blend(p, w, dw),
            None => (w, dw),
        }
    }

    /// The weights alone: the dynamics stage reads them at every displaced vertex of every frame it
    /// poses, where the field's gradient was a tenth of the loop's time.
    fn weights_at(&self, p: [f32; 3]) -> [f32; NUM_JOINTS] {
        let w = self.field.weights_at(p);
        match &self.hanging {
            Some(h) => h.blend(p, w, [[0.0; 3]; NUM_JOINTS]).0,
            None => w,
        }
    }
}

/// Skinning weights for every vertex of `template`, whose subject's pelvis joint is at `pelvis`
/// (canonical, y up). Each row sums to 1.
pub fn garment_weights(
    template: &Template,
    field: &SkinningField,
    pelvis: [f32; 3],
) -> Vec<[f32; NUM_JOINTS]> {
    let source = GarmentWeights {
        field,
        hanging: Hanging::of(template, field, pelvis),
    };
    template
        .mesh
        .vertices
        .iter()
        .map(|&p| source.weights_at(p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::{BodyModel, skinning};
    use crate::garment::make_template;

    /// The weights-only path gives the weights of the path with gradients, inside the grid and past it.
    #[test]
    fn weights_alone_are_the_weights_with_gradients() {
        let body = BodyModel::embedded().unwrap();
        let shaped = body.shaped(&[0.0; 10]).unwrap();
        let field = SkinningField::build(&shaped.vertices, &body.weights, 32, 0.1);
        let template = make_template(&body, &shaped, GarmentType::Skirt).unwrap();
        let source = GarmentWeights {
            field: &field,
            hanging: Hanging::of(&template, &field, shaped.pelvis()),
        };
        assert!(source.hanging.is_some());
        for i in 0..200 {
            let t = i as f32 / 200.0;
            let p = [2.0 * t - 1.0, 1.6 - 3.0 * t, 0.4 * (7.0 * t).sin()];
            let (with, _) = source.weights_and_gradient(p);
            let alone = source.weights_at(p);
            for j in 0..NUM_JOINTS {
                assert!(
                    (with[j] - alone[j]).abs() < 1e-6,
                    "point {p:?} joint {j}: {} vs {}",
                    with[j],
                    alone[j]
                );
            }
        }
    }

    #[test]
    fn a_skirt_hem_hangs_from_the_pelvis_and_a_shirt_reads_the_field() {
        let body = BodyModel::embedded().unwrap();
        let shaped = body.shaped(&[0.0; 10]).unwrap();
        let field = SkinningField::build(
            &shaped.vertices,
            &body.weights,
            skinning::DEFAULT_RESOLUTION,
            skinning::DEFAULT_MARGIN,
        );
        let pelvis = shaped.pelvis();
        let centre = field.weights_at(pelvis);
        let skirt = make_template(&body, &shaped, GarmentType::Skirt).unwrap();
        let w = garment_weights(&skirt, &field, pelvis);
        assert_eq!(w.len(), skirt.mesh.vertices.len());
        let top = hang_top(pelvis);
        let lowest = skirt
            .mesh
            .vertices
            .iter()
            .map(|p| p[1])
            .fold(f32::INFINITY, f32::min);
        for (p, row) in skirt.mesh.vertices.iter().zip(&w) {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            let own = field.weights_at(*p);
            if p[1] >= top {
                assert_eq!(*row, own);
            } else if p[1] < lowest + 1e-4 {
                // At the hem: 70% pelvis, 30% the field, renormalized (both rows already sum to 1).
                for j in 0..NUM_JOINTS {
                    let want = 0.3 * own[j] + 0.7 * centre[j];
                    assert!((row[j] - want).abs() < 1e-5, "joint {j}: {} vs {want}", row[j]);
                }
            }
        }
        // The hem's left and right sides hang from the same hips: their weights differ far less than
        // the field's do.
        let hem: Vec<usize> = (0..w.len())
            .filter(|&i| skirt.mesh.vertices[i][1] < lowest + 0.01)
            .collect();
        let (left, right) = (
            hem.iter()
                .copied()
                .max_by(|&a, &b| skirt.mesh.vertices[a][0].total_cmp(&skirt.mesh.vertices[b][0])),
            hem.iter()
                .copied()
                .min_by(|&a, &b| skirt.mesh.vertices[a][0].total_cmp(&skirt.mesh.vertices[b][0])),
        );
        let (l, r) = (left.unwrap(), right.unwrap());
        let l1 = |a: &[f32; NUM_JOINTS], b: &[f32; NUM_JOINTS]| {
            a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>()
        };
        let field_gap = l1(
            &field.weights_at(skirt.mesh.vertices[l]),
            &field.weights_at(skirt.mesh.vertices[r]),
        );
        assert!(field_gap > 0.5, "{field_gap}");
        assert!(l1(&w[l], &w[r]) < 0.35 * field_gap);
        // The blend's gradient matches central differences inside the tube.
        let source = GarmentWeights {
            field: &field,
            hanging: Hanging::of(&skirt, &field, pelvis),
        };
        for &v in hem.iter().take(3) {
            let p0 = skirt.mesh.vertices[v];
            let p = [p0[0], 0.5 * (p0[1] + top), p0[2]];
            let (_, g) = source.weights_and_gradient(p);
            for d in 0..3 {
                let h = 1e-3f32;
                let (mut hi, mut lo) = (p, p);
                hi[d] += h;
                lo[d] -= h;
                let (wh, wl) = (source.weights_at(hi), source.weights_at(lo));
                for j in 0..NUM_JOINTS {
                    let fd = (wh[j] - wl[j]) / (2.0 * h);
                    assert!(
                        (fd - g[j][d]).abs() < 0.05 + 0.05 * fd.abs(),
                        "joint {j} axis {d}: {fd} vs {}",
                        g[j][d]
                    );
                }
            }
        }
        let shirt = make_template(&body, &shaped, GarmentType::LongSleeveUpper).unwrap();
        let ws = garment_weights(&shirt, &field, pelvis);
        assert!(
            shirt
                .mesh
                .vertices
                .iter()
                .zip(&ws)
                .all(|(p, w)| field.weights_at(*p) == *w)
        );
    }
}
