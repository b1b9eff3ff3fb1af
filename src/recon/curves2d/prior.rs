//! Where each feature curve should appear in a frame: the garment templates' curve loops posed by the
//! skinning field and projected. It names the garment-against-background cracks no label rule can.

// A neckline wider than the neck, a cuff or armhole seen edge-on, a hem at the side of the body: each
// is a stretch of the garment's silhouette, and only the garment's shape says which stretch. The
// templates carry that shape; the parsing map still says exactly where the boundary runs.

use super::skeleton::segment_distance;
use crate::body::skinning;
use crate::body::{BodyModel, NUM_JOINTS, ShapedBody, SkinningField};
use crate::camera::Camera;
use crate::capture::Frame;
use crate::garment::{CurveName, GarmentType, Template, TemplateError, garment_weights, make_template};
use crate::render::{DepthSampling, MeshView, RasterOptions, point_visible_with, rasterize_world};

/// One template curve loop in a frame's pixels, closed (its last point joins its first).
#[derive(Debug, Clone, PartialEq)]
pub struct PriorCurve {
    pub garment: GarmentType,
    pub curve: CurveName,
    pub points: Vec<[f32; 2]>,
    /// Per point: not hidden in the frame by the posed templates or body.
    visible: Vec<bool>,
    /// Bounding box of the points, for a quick reject: min x, min y, max x, max y.
    bounds: [f32; 4],
}

impl PriorCurve {
    /// A loop from its projected points; points behind the camera are to be left out by the caller.
    pub fn new(garment: GarmentType, curve: CurveName, points: Vec<[f32; 2]>) -> Self {
        let mut bounds = [f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY];
        for p in &points {
            bounds = [
                bounds[0].min(p[0]),
                bounds[1].min(p[1]),
                bounds[2].max(p[0]),
                bounds[3].max(p[1]),
            ];
        }
        Self {
            garment,
            curve,
            visible: vec![true; points.len()],
            points,
            bounds,
        }
    }

    /// The loop with per-point visibility (one flag per point; a wrong count leaves all visible).
    pub fn with_visibility(mut self, visible: Vec<bool>) -> Self {
        if visible.len() == self.points.len() {
            self.visible = visible;
        }
        self
    }

    /// Per point: not hidden in the frame by the posed templates or body in front of it.
    pub fn visible(&self) -> &[bool] {
        &self.visible
    }

    /// Whether the loop passes within `reach` of p only where it is hidden: the curve is behind
    /// something there, and a label boundary at p is something else's outline. (A hem seen edge-on
    /// projects its hidden back half next to its visible front, so any visible stretch nearby keeps p.)
    pub fn hidden_near(&self, p: [f32; 2], reach: f32) -> bool {
        if self.box_misses(p, reach) {
            return false;
        }
        // A point without a flag (points edited after the fact) counts as seen.
        let seen = |k: usize| self.visible.get(k).copied().unwrap_or(true);
        let n = self.points.len();
        let mut near = false;
        for i in 0..n {
            let j = (i + 1) % n;
            if segment_distance(p, self.points[i], self.points[j]) <= reach {
                if seen(i) || seen(j) {
                    return false;
                }
                near = true;
            }
        }
        near
    }

    /// The nearest point of the closed loop to p, and its distance.
    pub fn closest(&self, p: [f32; 2]) -> Option<([f32; 2], f32)> {
        let n = self.points.len();
        (0..n)
            .map(|i| closest_on_segment(p, self.points[i], self.points[(i + 1) % n]))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The loop translated by `d` pixels.
    pub fn shifted(&self, d: [f32; 2]) -> Self {
        let b = self.bounds;
        Self {
            garment: self.garment,
            curve: self.curve,
            points: self.points.iter().map(|p| [p[0] + d[0], p[1] + d[1]]).collect(),
            visible: self.visible.clone(),
            bounds: [b[0] + d[0], b[1] + d[1], b[2] + d[0], b[3] + d[1]],
        }
    }

    /// The translation that brings this loop onto `observed` points of the same curve (a few rounds of
    /// translation-only ICP, each over the points within `reach` of the moved loop), bounded by `limit`.
    /// The template's rims sit a few centimetres off the garment's; the rims' label boundaries, where a
    /// frame shows them, say by how much. (Fitting a scale as well grew necklines onto the shoulders:
    /// the pieces a frame shows are short arcs that fix a size badly.)
    pub fn registered(&self, observed: &[[f32; 2]], reach: f32, limit: f32) -> Self {
        let mut shift = [0.0f32; 2];
        for _ in 0..ICP_ROUNDS {
            let moved = self.shifted(shift);
            let (mut sum, mut n) = ([0.0f32; 2], 0usize);
            for &p in observed {
                if let Some((q, d)) = moved.closest(p)
                    && d <= reach
                {
                    sum = [sum[0] + p[0] - q[0], sum[1] + p[1] - q[1]];
                    n += 1;
                }
            }
            if n < ICP_MIN_POINTS {
                break;
            }
            let step = [sum[0] / n as f32, sum[1] / n as f32];
            shift = [shift[0] + step[0], shift[1] + step[1]];
            let len = (shift[0] * shift[0] + shift[1] * shift[1]).sqrt();
            if len > limit {
                shift = [shift[0] * limit / len, shift[1] * limit / len];
            }
            if step[0].abs() + step[1].abs() < 0.05 {
                break;
            }
        }
        self.shifted(shift)
    }

    /// Whether p is farther than `reach` from the loop's bounding box (or the loop is empty).
    fn box_misses(&self, p: [f32; 2], reach: f32) -> bool {
        let b = self.bounds;
        self.points.is_empty()
            || p[0] < b[0] - reach
            || p[1] < b[1] - reach
            || p[0] > b[2] + reach
            || p[1] > b[3] + reach
    }

    /// Distance from p to the closed loop, or infinity when p is farther than `reach` from its box.
    pub fn distance_within(&self, p: [f32; 2], reach: f32) -> f32 {
        if self.box_misses(p, reach) {
            return f32::INFINITY;
        }
        let n = self.points.len();
        (0..n)
            .map(|i| segment_distance(p, self.points[i], self.points[(i + 1) % n]))
            .fold(f32::INFINITY, f32::min)
    }
}

/// Rounds of the prior's registration to the frame's label boundaries.
const ICP_ROUNDS: usize = 6;
/// Fewer boundary points than this leave the prior where the template put it.
const ICP_MIN_POINTS: usize = 6;

fn closest_on_segment(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> ([f32; 2], f32) {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 1e-12 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
    (q, ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
}

/// A prior point counts as hidden when something in front of it is nearer the camera by more than this
/// (metres): only clear occlusions (a shoulder before a neckline seen from below, an arm before a
/// cuff), not the template's own surface around its rim, nor a loose fit.
pub const PRIOR_OCCLUSION_TOLERANCE: f32 = 0.03;

/// The templates' curve loops in one frame: skinned with the frame's pose and the templates' own vertex
/// `weights` (as the pipeline poses the garments), projected by `camera`, each point marked hidden where
/// the posed templates or body cover it. A loop with any point behind the camera is left out (it would
/// fold across the image).
pub fn template_prior(
    templates: &[Template],
    weights: &[Vec<[f32; NUM_JOINTS]>],
    body: &BodyModel,
    shaped: &ShapedBody,
    camera: &Camera,
    frame: &Frame,
) -> Vec<PriorCurve> {
    let (_, skinning, _) = body.joint_transforms(&shaped.joints, &frame.pose, frame.trans);
    let posed: Vec<Vec<[f32; 3]>> = templates
        .iter()
        .zip(weights)
        .map(|(t, w)| skinning.apply_all(&t.mesh.vertices, w))
        .collect();
    let body_posed = skinning.apply_all(&shaped.vertices, &body.weights);
    let mut meshes: Vec<MeshView> = posed
        .iter()
        .zip(templates)
        .map(|(v, t)| (v.as_slice(), t.mesh.faces.as_slice()))
        .collect();
    meshes.push((body_posed.as_slice(), body.faces.as_slice()));
    let options = RasterOptions {
        parallel: false,
        ..Default::default()
    };
    let (w, h) = (frame.parsing.width() as usize, frame.parsing.height() as usize);
    let raster = rasterize_world(&meshes, |p| camera.screen(p), w, h, &options).ok();
    let mut out = Vec::new();
    for (t, posed) in templates.iter().zip(&posed) {
        for (name, lp) in &t.curves {
            let pts: Option<Vec<[f32; 3]>> = lp
                .iter()
                .filter_map(|&v| posed.get(v as usize).map(|&p| camera.screen(p)))
                .map(|s| (s[2] > 0.0 && s[0].is_finite() && s[1].is_finite()).then_some(s))
                .collect();
            let Some(pts) = pts.filter(|p| p.len() >= 3) else {
                continue;
            };
            let visible = pts
                .iter()
                .map(|&s| {
                    raster.as_ref().is_none_or(|r| {
                        point_visible_with(r, s, PRIOR_OCCLUSION_TOLERANCE, DepthSampling::Nearest)
                    })
                })
                .collect();
            let uv = pts.iter().map(|s| [s[0], s[1]]).collect();
            out.push(PriorCurve::new(t.garment_type, *name, uv).with_visibility(visible));
        }
    }
    out
}

/// What a prior needs when no pipeline has made it: the outfit's templates on the subject and their
/// skinning weights (benchmarks, tests, tools).
pub struct TemplateGuide {
    pub templates: Vec<Template>,
    pub weights: Vec<Vec<[f32; NUM_JOINTS]>>,
}

impl TemplateGuide {
    pub fn new(body: &BodyModel, shaped: &ShapedBody, outfit: &[GarmentType]) -> Result<Self, TemplateError> {
        let field = SkinningField::build(
            &shaped.vertices,
            &body.weights,
            skinning::DEFAULT_RESOLUTION,
            skinning::DEFAULT_MARGIN,
        );
        let templates: Vec<Template> = outfit
            .iter()
            .map(|&g| make_template(body, shaped, g))
            .collect::<Result<_, _>>()?;
        let pelvis = shaped.pelvis();
        let weights = templates
            .iter()
            .map(|t| garment_weights(t, &field, pelvis))
            .collect();
        Ok(Self { templates, weights })
    }

    /// The prior of one frame.
    pub fn prior(
        &self,
        body: &BodyModel,
        shaped: &ShapedBody,
        camera: &Camera,
        frame: &Frame,
    ) -> Vec<PriorCurve> {
        template_prior(&self.templates, &self.weights, body, shaped, camera, frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_a_closed_square() {
        let sq = PriorCurve::new(
            GarmentType::LongPants,
            CurveName::LeftPant,
            vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]],
        );
        // The closing side (0,10)-(0,0) counts.
        assert!((sq.distance_within([-2.0, 5.0], 5.0) - 2.0).abs() < 1e-6);
        assert!((sq.distance_within([5.0, 4.0], 5.0) - 4.0).abs() < 1e-6);
        assert!(sq.distance_within([30.0, 5.0], 5.0).is_infinite());
        assert!((sq.distance_within([13.0, 14.0], 10.0) - 5.0).abs() < 1e-6);
    }

    #[test]
    fn a_point_is_hidden_only_where_every_nearby_stretch_is() {
        // A flat ellipse as a hem seen nearly edge-on: the back half (y < 80) hidden, 4 px from the front.
        let n = 64;
        let points: Vec<[f32; 2]> = (0..n)
            .map(|i| {
                let a = i as f32 / n as f32 * std::f32::consts::TAU;
                [100.0 + 40.0 * a.cos(), 80.0 + 2.0 * a.sin()]
            })
            .collect();
        let visible: Vec<bool> = points.iter().map(|p| p[1] >= 80.0).collect();
        let hem =
            PriorCurve::new(GarmentType::Skirt, CurveName::BottomCurve, points).with_visibility(visible);
        // On the back half, but the front half is within reach: kept.
        assert!(!hem.hidden_near([100.0, 78.0], 6.0));
        // Within reach of the back half only: hidden.
        assert!(hem.hidden_near([100.0, 74.0], 5.0));
        // Near nothing: not hidden (the prior says nothing there).
        assert!(!hem.hidden_near([100.0, 40.0], 5.0));
        // Shifting keeps the flags with their points.
        assert!(hem.shifted([0.0, 10.0]).hidden_near([100.0, 84.0], 5.0));
        // A wrong count of flags leaves the loop visible.
        let unflagged = hem.clone().with_visibility(vec![false; 3]);
        assert_eq!(unflagged.visible, hem.visible);
    }

    #[test]
    fn the_back_of_a_neckline_is_hidden_by_the_neck_in_a_front_view() {
        let body = BodyModel::embedded().unwrap();
        let shaped = body.shaped(&[]).unwrap();
        let guide = TemplateGuide::new(&body, &shaped, &[GarmentType::LongSleeveUpper]).unwrap();
        let camera = Camera::identity(600.0, 600.0, 128.0, 128.0);
        let mut pose = [0.0f32; 72];
        // Upright in OpenCV axes (y down), facing the camera.
        pose[0] = std::f32::consts::PI;
        let frame = Frame {
            index: 0,
            image: image::RgbImage::new(256, 256),
            parsing: image::GrayImage::new(256, 256),
            mask: None,
            pose,
            trans: [0.0, 0.3, 3.0],
            curve_labels: Vec::new(),
        };
        let prior = guide.prior(&body, &shaped, &camera, &frame);
        let neck = prior.iter().find(|c| c.curve == CurveName::Neck).unwrap();
        // Which neck vertices face the camera: their canonical z (the body faces +z).
        let t = &guide.templates[0];
        let lp = &t.curves.iter().find(|(n, _)| *n == CurveName::Neck).unwrap().1;
        let rim: Vec<[f32; 3]> = lp.iter().map(|&v| t.mesh.vertices[v as usize]).collect();
        let mid = rim.iter().map(|p| p[2]).sum::<f32>() / rim.len() as f32;
        let half_width = rim.iter().map(|p| p[0].abs()).fold(0.0, f32::max);
        let (mut front, mut back) = ((0, 0), (0, 0));
        // The middle half of the rim's width: its sides show beside the neck.
        for (p, v) in rim.iter().zip(&neck.visible) {
            if p[0].abs() > 0.5 * half_width {
                continue;
            }
            let side = if p[2] > mid { &mut front } else { &mut back };
            side.0 += *v as usize;
            side.1 += 1;
        }
        assert!(front.1 > 5 && back.1 > 5, "{front:?} {back:?}");
        assert!(front.0 as f32 >= 0.9 * front.1 as f32, "front seen {front:?}");
        assert!(back.0 as f32 <= 0.1 * back.1 as f32, "back seen {back:?}");
    }

    #[test]
    fn registration_recovers_a_translation_within_its_limit() {
        let circle: Vec<[f32; 2]> = (0..64)
            .map(|i| {
                let a = i as f32 / 64.0 * std::f32::consts::TAU;
                [100.0 + 20.0 * a.cos(), 80.0 + 12.0 * a.sin()]
            })
            .collect();
        let prior = PriorCurve::new(GarmentType::Dress, CurveName::Neck, circle.clone());
        // Only the lower half is observed, moved by (3, -2).
        let observed: Vec<[f32; 2]> = circle
            .iter()
            .filter(|p| p[1] > 80.0)
            .map(|p| [p[0] + 3.0, p[1] - 2.0])
            .collect();
        let moved = prior.registered(&observed, 8.0, 10.0);
        assert!(
            (moved.points[0][0] - circle[0][0] - 3.0).abs() < 0.3,
            "{:?}",
            moved.points[0]
        );
        assert!(
            (moved.points[0][1] - circle[0][1] + 2.0).abs() < 0.3,
            "{:?}",
            moved.points[0]
        );
        let bounded = prior.registered(&observed, 8.0, 1.0);
        let d = [
            bounded.points[0][0] - circle[0][0],
            bounded.points[0][1] - circle[0][1],
        ];
        assert!(((d[0] * d[0] + d[1] * d[1]).sqrt() - 1.0).abs() < 1e-4);
        // Too few points: unchanged.
        assert_eq!(prior.registered(&observed[..3], 8.0, 10.0), prior);
    }
}
