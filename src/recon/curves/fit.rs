//! Fitting canonical 3D curves to 2D visible curves over keyframes: the projection Chamfer through skinning
//! and the camera, the slope and on-surface terms, with analytic gradients and Adam.
//!
//! Two stages as in REC-MV (notes 5.3, 5.2): a rigid one (scale, rotation, translation per curve, about 150
//! steps) and a non-rigid one over the per-point steps (a_i, b_i). The skinning Jacobian includes the
//! weights' own spatial gradient from the skinning field, `M + sum_k (A_k p) grad w_k^T`: near joints it is
//! a tenth of the total and dropping it biases the fit.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use super::model::{Curve3d, Rigid, a3, v3};
use crate::body::{SkinningTransforms, WeightSource};
use crate::camera::Camera;
use crate::garment::{CurveName, hangs};
use crate::geometry::PointGrid;

/// One keyframe's view of one curve: what the camera saw, and which of the curve's points it could see.
#[derive(Debug, Clone)]
pub struct CurveObservation {
    /// Target points in pixels (the visible 2D curve pieces, densely sampled).
    pub targets: Vec<[f64; 2]>,
    /// Per curve point: visible in this frame (surface-aware z-buffer test).
    pub visible: Vec<bool>,
}

/// One keyframe: its skinning transforms, and per curve its observation (None when not seen at all).
#[derive(Debug, Clone)]
pub struct Keyframe {
    pub frame: usize,
    pub skinning: SkinningTransforms,
    pub observations: Vec<Option<CurveObservation>>,
}

/// Loss weights and schedule.
#[derive(Debug, Clone, Copy)]
pub struct FitOptions {
    pub rigid_steps: usize,
    pub nonrigid_steps: usize,
    /// Huber threshold of the projection term, pixels.
    pub huber_px: f64,
    pub slope_weight: f64,
    /// Weight of the squared distance (m^2) to the garment surface, against squared pixels.
    pub surface_weight: f64,
    /// Keeps the per-point steps near their start (b in metres, a relative).
    pub step_weight: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            rigid_steps: 150,
            nonrigid_steps: 200,
            huber_px: 10.0,
            slope_weight: 20.0,
            surface_weight: 2.0e4,
            step_weight: 50.0,
        }
    }
}

/// Past this many Huber thresholds a residual is treated as an outlier (a false 2D piece, a mislabelled
/// side) and exerts no pull.
const OUTLIER_FACTOR: f64 = 3.0;
/// Weight of the Chamfer direction from projected curve points to the detected pieces.
const CURVE_TO_TARGET_WEIGHT: f64 = 0.2;

/// The losses of one evaluation, for progress reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct FitLosses {
    pub projection: f64,
    pub slope: f64,
    pub surface: f64,
    /// Mean distance, in pixels, of visible projected points to their nearest target point.
    pub reprojection_px: f64,
}

/// Loss and gradient with respect to each curve point (canonical), for one curve over all keyframes.
pub fn projection_gradient(
    points: &[[f64; 3]],
    curve: usize,
    keyframes: &[Keyframe],
    field: &dyn WeightSource,
    camera: &Camera,
    huber: f64,
) -> (f64, Vec<[f64; 3]>, f64) {
    let n = points.len();
    let weights: Vec<([f32; 24], [[f32; 3]; 24])> = points
        .iter()
        .map(|p| field.weights_and_gradient(p.map(|x| x as f32)))
        .collect();
    let r_cam = Matrix3::from_row_slice(&camera.rotation.concat());
    let t_cam = v3(camera.translation);
    let per_frame: Vec<(f64, Vec<[f64; 3]>, f64, usize)> = keyframes
        .par_iter()
        .filter_map(|kf| {
            let obs = kf.observations.get(curve)?.as_ref()?;
            let vis: Vec<usize> = (0..n)
                .filter(|&i| obs.visible.get(i).copied().unwrap_or(false))
                .collect();
            if vis.is_empty() || obs.targets.is_empty() {
                return None;
            }
            let mut grad = vec![[0.0f64; 3]; n];
            // Project the visible points, keeping each one's Jacobian d(uv)/d(canonical point).
            let mut uv = Vec::with_capacity(vis.len());
            let mut jac = Vec::with_capacity(vis.len());
            for &i in &vis {
                let (w, dw) = &weights[i];
                let m = kf.skinning.blend(w);
                let mut a = Matrix3::new(
                    m[0] as f64,
                    m[1] as f64,
                    m[2] as f64,
                    m[4] as f64,
                    m[5] as f64,
                    m[6] as f64,
                    m[8] as f64,
                    m[9] as f64,
                    m[10] as f64,
                );
                let t = Vector3::new(m[3] as f64, m[7] as f64, m[11] as f64);
                let p = v3(points[i]);
                let xw = a * p + t;
                for (k, g) in dw.iter().enumerate() {
                    if g.iter().all(|x| *x == 0.0) {
                        continue;
                    }
                    let tk = &kf.skinning.0[k];
                    let ak = Vector3::new(
                        tk[0] as f64 * p.x + tk[1] as f64 * p.y + tk[2] as f64 * p.z + tk[3] as f64,
                        tk[4] as f64 * p.x + tk[5] as f64 * p.y + tk[6] as f64 * p.z + tk[7] as f64,
                        tk[8] as f64 * p.x + tk[9] as f64 * p.y + tk[10] as f64 * p.z + tk[11] as f64,
                    );
                    a += ak * Vector3::new(g[0] as f64, g[1] as f64, g[2] as f64).transpose();
                }
                let xc = r_cam * xw + t_cam;
                let z = xc.z.max(1e-6);
                uv.push([camera.fx * xc.x / z + camera.cx, camera.fy * xc.y / z + camera.cy]);
                let duv_dxc = nalgebra::Matrix2x3::new(
                    camera.fx / z,
                    0.0,
                    -camera.fx * xc.x / (z * z),
                    0.0,
                    camera.fy / z,
                    -camera.fy * xc.y / (z * z),
                );
                jac.push(duv_dxc * r_cam * a);
            }
            let cut = OUTLIER_FACTOR * huber;
            let rho = |d2: f64| -> (f64, f64) {
                // Value and d(value)/d(d^2): quadratic, then linear (Huber), then flat past `cut`, so a
                // falsely detected curve piece far away pulls nothing.
                let d = d2.sqrt();
                if d <= huber {
                    (d2, 1.0)
                } else if d > cut {
                    (huber * (2.0 * cut - huber), 0.0)
                } else {
                    (huber * (2.0 * d - huber), huber / d.max(1e-12))
                }
            };
            let mut loss = 0.0;
            let mut guv = vec![[0.0f64; 2]; vis.len()];
            let mut reproj = 0.0;
            let nearest = |p: [f64; 2], set: &[[f64; 2]]| -> (usize, f64) {
                set.iter()
                    .enumerate()
                    .map(|(j, q)| (j, (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)))
                    .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
            };
            // Detected pieces cover only part of what is visible (the extraction's recall is about 0.8), so
            // the curve-to-target direction would shrink loops toward what was found; it gets a small weight.
            let inv_p = CURVE_TO_TARGET_WEIGHT / vis.len() as f64;
            for (k, p) in uv.iter().enumerate() {
                let (j, d2) = nearest(*p, &obs.targets);
                let (v, dv) = rho(d2);
                loss += v * inv_p;
                reproj += d2.sqrt() / vis.len() as f64;
                let q = obs.targets[j];
                guv[k][0] += 2.0 * dv * (p[0] - q[0]) * inv_p;
                guv[k][1] += 2.0 * dv * (p[1] - q[1]) * inv_p;
            }
            let inv_q = 1.0 / obs.targets.len() as f64;
            for q in &obs.targets {
                let (k, d2) = nearest(*q, &uv);
                let (v, dv) = rho(d2);
                loss += v * inv_q;
                guv[k][0] += 2.0 * dv * (uv[k][0] - q[0]) * inv_q;
                guv[k][1] += 2.0 * dv * (uv[k][1] - q[1]) * inv_q;
            }
            for (k, &i) in vis.iter().enumerate() {
                let g = jac[k].transpose() * nalgebra::Vector2::new(guv[k][0], guv[k][1]);
                grad[i] = [g.x, g.y, g.z];
            }
            Some((loss, grad, reproj, 1))
        })
        .collect();
    let frames = per_frame.len().max(1) as f64;
    let mut grad = vec![[0.0f64; 3]; n];
    let mut loss = 0.0;
    let mut reproj = 0.0;
    for (l, g, r, _) in &per_frame {
        loss += l / frames;
        reproj += r / frames;
        for i in 0..n {
            for k in 0..3 {
                grad[i][k] += g[i][k] / frames;
            }
        }
    }
    (loss, grad, reproj)
}

/// Slope term: the sum over the closed loop of 1 - cos(angle between consecutive edges), and its gradient.
pub fn slope_gradient(points: &[[f64; 3]]) -> (f64, Vec<[f64; 3]>) {
    let n = points.len();
    let mut grad = vec![[0.0f64; 3]; n];
    let mut loss = 0.0;
    for i in 0..n {
        let (prev, next) = ((i + n - 1) % n, (i + 1) % n);
        let e1 = v3(points[i]) - v3(points[prev]);
        let e2 = v3(points[next]) - v3(points[i]);
        let (l1, l2) = (e1.norm().max(1e-12), e2.norm().max(1e-12));
        let cos = e1.dot(&e2) / (l1 * l2);
        loss += 1.0 - cos;
        let d_e1 = -(e2 / (l1 * l2) - e1 * (cos / (l1 * l1)));
        let d_e2 = -(e1 / (l1 * l2) - e2 * (cos / (l2 * l2)));
        for k in 0..3 {
            grad[i][k] += d_e1[k] - d_e2[k];
            grad[prev][k] -= d_e1[k];
            grad[next][k] += d_e2[k];
        }
    }
    (loss, grad)
}

/// On-surface term: mean squared distance from each point to its nearest surface sample.
pub fn surface_gradient(points: &[[f64; 3]], surface: &PointGrid) -> (f64, Vec<[f64; 3]>) {
    let n = points.len().max(1) as f64;
    let mut loss = 0.0;
    let grad = points
        .iter()
        .map(|p| {
            let q = surface
                .nearest(p.map(|x| x as f32))
                .map(|(i, _)| surface.points()[i as usize]);
            match q {
                Some(q) => {
                    let d = [p[0] - q[0] as f64, p[1] - q[1] as f64, p[2] - q[2] as f64];
                    loss += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / n;
                    d.map(|x| 2.0 * x / n)
                }
                None => [0.0; 3],
            }
        })
        .collect();
    (loss, grad)
}

/// Adam on a flat parameter vector.
#[derive(Debug, Clone)]
pub struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Adam {
    pub fn new(n: usize) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }
    /// One step with per-parameter learning rates.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64], lr: &[f64]) {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        self.t += 1;
        let (c1, c2) = (1.0 - B1.powi(self.t), 1.0 - B2.powi(self.t));
        for i in 0..params.len() {
            self.m[i] = B1 * self.m[i] + (1.0 - B1) * grad[i];
            self.v[i] = B2 * self.v[i] + (1.0 - B2) * grad[i] * grad[i];
            params[i] -= lr[i] * (self.m[i] / c1) / ((self.v[i] / c2).sqrt() + 1e-12);
        }
    }
}

/// Rigid stage for one curve: returns the best transform found (scale, rotation, translation).
pub fn fit_rigid(
    curve: &Curve3d,
    index: usize,
    keyframes: &[Keyframe],
    field: &dyn WeightSource,
    camera: &Camera,
    options: &FitOptions,
    cancelled: &dyn Fn() -> bool,
) -> (Rigid, FitLosses) {
    let base = curve.points();
    let c = v3(curve.center);
    // Parameters: scale, rotation (3), translation (3).
    let mut params = vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let lr = [0.005, 0.002, 0.002, 0.002, 0.004, 0.004, 0.004];
    let mut adam = Adam::new(7);
    let mut best = (f64::INFINITY, Rigid::default(), FitLosses::default());
    let level = hangs_level(curve);
    for _ in 0..options.rigid_steps {
        if cancelled() {
            break;
        }
        let rigid = Rigid {
            scale: params[0],
            rotation: [params[1], params[2], params[3]],
            translation: [params[4], params[5], params[6]],
        };
        let r = rigid.rotation();
        let q: Vec<Vector3<f64>> = base.iter().map(|p| r * ((v3(*p) - c) * rigid.scale)).collect();
        let pts: Vec<[f64; 3]> = q.iter().map(|q| a3(c + v3(rigid.translation) + q)).collect();
        let (loss, g, reproj) = projection_gradient(&pts, index, keyframes, field, camera, options.huber_px);
        if loss < best.0 {
            best = (
                loss,
                rigid,
                FitLosses {
                    projection: loss,
                    reprojection_px: reproj,
                    ..Default::default()
                },
            );
        }
        let mut grad = [0.0f64; 7];
        for (i, gi) in g.iter().enumerate() {
            let gv = v3(*gi);
            // d p / d s = R (p0 - c); a left rotation perturbation d moves p by d x q.
            grad[0] += gv.dot(&(r * (v3(base[i]) - c)));
            let rot = q[i].cross(&gv);
            for k in 0..3 {
                grad[1 + k] += rot[k];
                grad[4 + k] += gv[k];
            }
        }
        adam.step(&mut params, &grad, &lr);
        params[0] = params[0].clamp(0.5, 2.0);
        if level {
            let n = v3(curve.normal);
            let about_normal = n * v3([params[1], params[2], params[3]]).dot(&n);
            params[1..4].copy_from_slice(&[about_normal.x, about_normal.y, about_normal.z]);
        }
    }
    (best.1, best.2)
}

/// A skirt's or dress's hem, whose rigid fit only turns it about its normal: hanging cloth at rest ends
/// in a level loop, and a walk's views see only the hem's front, which the legs lift as they swing; the
/// fit tilted the loop to follow the front and dropped the unseen back (posed, 2-2.8 cm below the truth).
/// Level, the whole hem takes the lift. On walking captures at 60 frames, 512 px, standard, the posed hem
/// error went 2.33 -> 2.02, 3.17 -> 2.60, 2.87 -> 2.41 and 1.75 -> 1.81 cm on the tuning seeds 3 and 5
/// (levelling the non-rigid steps too: 1.98, 2.70, 2.45 and 1.85, CD higher on five of the six garments).
pub fn hangs_level(curve: &Curve3d) -> bool {
    hangs(curve.garment) && curve.name == CurveName::BottomCurve
}

/// Non-rigid stage for one curve: optimizes its per-point steps in place.
#[allow(clippy::too_many_arguments)]
pub fn fit_nonrigid(
    curve: &mut Curve3d,
    index: usize,
    keyframes: &[Keyframe],
    field: &dyn WeightSource,
    camera: &Camera,
    surface: &PointGrid,
    options: &FitOptions,
    cancelled: &dyn Fn() -> bool,
) -> FitLosses {
    let n = curve.len();
    let mut params: Vec<f64> = curve.a.iter().chain(&curve.b).copied().collect();
    let start = params.clone();
    let mean_radius = curve.radii.iter().sum::<f64>() / n.max(1) as f64;
    // Steps of about half a centimetre: a is relative to the radius, b is metres.
    let lr: Vec<f64> = (0..2 * n)
        .map(|i| {
            if i < n {
                0.005 / (mean_radius / 0.1).max(0.2)
            } else {
                0.0005
            }
        })
        .collect();
    let mut adam = Adam::new(2 * n);
    let mut losses = FitLosses::default();
    for _ in 0..options.nonrigid_steps {
        if cancelled() {
            break;
        }
        curve.a.copy_from_slice(&params[..n]);
        curve.b.copy_from_slice(&params[n..]);
        let pts = curve.points();
        let (proj, gp, reproj) = projection_gradient(&pts, index, keyframes, field, camera, options.huber_px);
        let (slope, gs) = slope_gradient(&pts);
        let (surf, go) = surface_gradient(&pts, surface);
        losses = FitLosses {
            projection: proj,
            slope,
            surface: surf,
            reprojection_px: reproj,
        };
        let mut grad = vec![0.0f64; 2 * n];
        for i in 0..n {
            let g = v3(gp[i]) + v3(gs[i]) * options.slope_weight + v3(go[i]) * options.surface_weight;
            let radial = if curve.a[i] > 0.0 { curve.radii[i] } else { 0.0 };
            grad[i] = g.dot(&v3(curve.dirs[i])) * radial;
            grad[n + i] = g.dot(&v3(curve.normal));
        }
        for i in 0..2 * n {
            let scale = if i < n { 1.0 } else { 1.0 / 0.01 };
            grad[i] += 2.0 * options.step_weight * (params[i] - start[i]) * scale * scale * 1e-2;
        }
        adam.step(&mut params, &grad, &lr);
    }
    curve.a.copy_from_slice(&params[..n]);
    curve.b.copy_from_slice(&params[n..]);
    losses
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::{BodyModel, SkinningField, skinning};
    use crate::garment::GarmentType;
    use nalgebra::Rotation3;
    use std::sync::OnceLock;

    fn setup() -> &'static (BodyModel, SkinningField) {
        static S: OnceLock<(BodyModel, SkinningField)> = OnceLock::new();
        S.get_or_init(|| {
            let b = BodyModel::embedded().unwrap();
            let f = SkinningField::build(&b.v_template, &b.weights, 32, skinning::DEFAULT_MARGIN);
            (b, f)
        })
    }

    /// The body turned to face a camera 3 m away, with `pose_tweaks` (joint axis-angle entries) on top.
    fn turned_view(pose_tweaks: &[(usize, f32)]) -> (SkinningTransforms, Camera) {
        let (body, _) = setup();
        let shaped = body.shaped(&[]).unwrap();
        let mut pose = [0.0f32; 72];
        pose[0] = std::f32::consts::PI;
        for &(i, v) in pose_tweaks {
            pose[i] = v;
        }
        let (_, skinning, _) = body.joint_transforms(&shaped.joints, &pose, [0.0, 0.0, 3.0]);
        (skinning, Camera::identity(500.0, 500.0, 256.0, 256.0))
    }

    /// Where a canonical point, skinned by the field, lands in the camera's image.
    fn image_point(skinning: &SkinningTransforms, camera: &Camera, p: [f64; 3]) -> [f64; 2] {
        let (_, field) = setup();
        let p = p.map(|x| x as f32);
        let ([u, v], _) = camera.project_with_depth(skinning.apply(&field.weights_at(p), p));
        [u as f64, v as f64]
    }

    fn ring(n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                let t = i as f64 / n as f64 * std::f64::consts::TAU;
                [
                    0.15 * t.cos(),
                    -0.2 + 0.02 * (3.0 * t).sin(),
                    0.12 * t.sin() - 0.05,
                ]
            })
            .collect()
    }

    #[test]
    fn projection_gradient_matches_finite_differences() {
        let (_, field) = setup();
        let (skinning, camera) = turned_view(&[(4, 0.4)]);
        let pts = ring(24);
        // Targets: the ring's own projection moved a few pixels, so nearest neighbours are unambiguous.
        let targets: Vec<[f64; 2]> = pts
            .iter()
            .map(|&p| {
                let [u, v] = image_point(&skinning, &camera, p);
                [u + 6.0, v - 4.0]
            })
            .collect();
        let kf = Keyframe {
            frame: 0,
            skinning,
            observations: vec![Some(CurveObservation {
                targets,
                visible: (0..24).map(|i| i % 5 != 0).collect(),
            })],
        };
        let kfs = [kf];
        for huber in [1e6, 15.0] {
            let (_, g, _) = projection_gradient(&pts, 0, &kfs, field, &camera, huber);
            // Skinning weights are f32, so a tiny step drowns in rounding; a millimetre is a fifth of a pixel.
            let h = 2e-4;
            for i in [1, 7, 13] {
                for k in 0..3 {
                    let mut hi = pts.clone();
                    let mut lo = pts.clone();
                    hi[i][k] += h;
                    lo[i][k] -= h;
                    let (lh, _, _) = projection_gradient(&hi, 0, &kfs, field, &camera, huber);
                    let (ll, _, _) = projection_gradient(&lo, 0, &kfs, field, &camera, huber);
                    let numeric = (lh - ll) / (2.0 * h);
                    let tol = 2e-2 * numeric.abs() + 2.0;
                    assert!(
                        (numeric - g[i][k]).abs() < tol,
                        "point {i} axis {k}: {numeric} vs {}",
                        g[i][k]
                    );
                }
            }
        }
    }

    #[test]
    fn slope_gradient_matches_finite_differences() {
        let pts = ring(12);
        let (_, g) = slope_gradient(&pts);
        let h = 1e-7;
        for i in 0..12 {
            for k in 0..3 {
                let mut hi = pts.clone();
                let mut lo = pts.clone();
                hi[i][k] += h;
                lo[i][k] -= h;
                let numeric = (slope_gradient(&hi).0 - slope_gradient(&lo).0) / (2.0 * h);
                assert!(
                    (numeric - g[i][k]).abs() < 1e-4 * numeric.abs().max(1.0),
                    "{numeric} vs {}",
                    g[i][k]
                );
            }
        }
        // A regular polygon's slope loss is n (1 - cos(2 pi / n)).
        let flat: Vec<[f64; 3]> = (0..12)
            .map(|i| {
                let t = i as f64 / 12.0 * std::f64::consts::TAU;
                [t.cos(), 0.0, t.sin()]
            })
            .collect();
        let expected = 12.0 * (1.0 - (std::f64::consts::TAU / 12.0).cos());
        assert!((slope_gradient(&flat).0 - expected).abs() < 1e-12);
    }

    /// A hem seen only on its front, whose front rose and tilted: a skirt's hem follows by rising
    /// level (its rotation stays about its normal), a curve that does not hang follows the tilt.
    #[test]
    fn a_hanging_hem_stays_level_in_the_rigid_fit() {
        let (_, field) = setup();
        let (skinning, camera) = turned_view(&[]);
        let n = 48;
        let hem: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let t = i as f32 / n as f32 * std::f32::consts::TAU;
                [0.25 * t.cos(), -0.45, 0.2 * t.sin()]
            })
            .collect();
        let tilt = Rotation3::from_axis_angle(&Vector3::x_axis(), -0.2);
        let front: Vec<bool> = hem.iter().map(|p| p[2] > 0.05).collect();
        let targets: Vec<[f64; 2]> = hem
            .iter()
            .zip(&front)
            .filter(|(_, f)| **f)
            .map(|(p, _)| {
                let q = tilt * Vector3::new(p[0] as f64, p[1] as f64 + 0.45, p[2] as f64);
                image_point(&skinning, &camera, [q.x, q.y - 0.45 + 0.03, q.z])
            })
            .collect();
        let keyframes = [Keyframe {
            frame: 0,
            skinning,
            observations: vec![Some(CurveObservation {
                targets,
                visible: front,
            })],
        }];
        let fit = |garment, name| {
            let curve = Curve3d::from_loop(garment, name, &hem, n);
            let (rigid, losses) = fit_rigid(
                &curve,
                0,
                &keyframes,
                field,
                &camera,
                &FitOptions::default(),
                &|| false,
            );
            let mut moved = curve.clone();
            moved.apply_rigid(&rigid);
            (rigid, losses, moved)
        };
        let (rigid, losses, moved) = fit(GarmentType::Skirt, CurveName::BottomCurve);
        let [rx, _, rz] = rigid.rotation;
        assert!(rx.hypot(rz) < 1e-9, "tilted by {rx} {rz}");
        assert!(
            moved.centroid()[1] > -0.45 + 0.02,
            "rose to {}",
            moved.centroid()[1]
        );
        assert!(losses.reprojection_px < 6.0, "{}", losses.reprojection_px);
        let (rigid, _, _) = fit(GarmentType::Skirt, CurveName::UpperBottom);
        assert!(rigid.rotation[0] < -0.05, "{:?}", rigid.rotation);
    }
}
