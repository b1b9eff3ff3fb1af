//! Mask-guided consistency (SelfRecon, REC-MV): each garment's marching-cubes proxy is posed into a batch
//! of frames, splatted as a soft silhouette with the body and the other garments as occluders, scored by
//! IoU against its parsing label, and the IoU's gradient at the proxy steps the SDF through its zero set.
//!
//! REC-MV moves the vertices by the gradient and pulls the SDF onto them. Here the gradient reaches the
//! network directly through the zero set's implicit derivative (a vertex moves by -δf ∇f/|∇f|² when f
//! changes by δf), which needs no refit: with vertex steps and a refit of the SDF to them before each
//! re-extraction, a dress's mask loss over all views went 0.1355 -> 0.1351 in 60 iterations; stepped
//! directly (a first form of this step: mesh normals, every proxy vertex, a constant rate), 0.1355 ->
//! 0.0692 (20 frames, 256 px), and its canonical CD to the truth 1.57 -> 0.62 cm.
//!
//! The SDF step also keeps the zero set through the garment's curves and, for a bottom garment, across
//! the cap of its waist (REC-MV's closed surface of a curve), which no mask sees under a top. The
//! per-frame non-rigid deformation joins where [`Views::pose`] poses a point.

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::Tensor;
use rayon::prelude::*;

use super::igr::cosine_rate;
use super::net::{Sdf, SdfWeights};
use super::proxy;
use crate::body::NUM_JOINTS;
use crate::camera::Camera;
use crate::geometry::Mesh;
use crate::geometry::marching_cubes::MarchingCubesError;
use crate::geometry::mesh::dot;
use crate::metrics::SplitMix64;
use crate::render::splat::{SplatError, SplatOptions, layered_occluder, silhouette_loss};
use crate::render::{MeshView, RasterOptions, RenderError, rasterize_world};

/// What the loop sees of the frames it fits to.
pub trait Views: Sync {
    fn count(&self) -> usize;
    /// Working image size (width, height) of every view.
    fn size(&self) -> (usize, usize);
    fn camera(&self, view: usize) -> &Camera;
    /// The garment's parsing label in this view, dilated, at the working size.
    fn target(&self, view: usize, garment: usize) -> &[bool];
    /// The body posed into this view, drawn as an occluder (world space).
    fn body(&self, view: usize) -> (&[[f32; 3]], &[[u32; 3]]);
    /// Skinning weights of canonical points of a garment (fixed while the proxy is).
    fn weights(&self, garment: usize, points: &[[f32; 3]]) -> Vec<[f32; NUM_JOINTS]>;
    /// World positions of canonical points in a view, and per point the linear part of its transform.
    fn pose(
        &self,
        view: usize,
        points: &[[f32; 3]],
        weights: &[[f32; NUM_JOINTS]],
    ) -> (Vec<[f32; 3]>, Vec<[f32; 9]>);
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConsistencyOptions {
    pub iterations: usize,
    pub views_per_iteration: usize,
    pub remesh_every: usize,
    /// Marching-cubes cells along the garment box's side.
    pub cells: usize,
    pub splat: SplatOptions,
    /// Adam rate of the SDF's step on the mask loss at the start; it decays to a tenth (cosine).
    pub learning_rate: f64,
    /// Weights of the SDF step's other terms: through the curves, across the caps, unit gradient.
    pub curve_weight: f32,
    pub cap_weight: f32,
    pub eikonal_weight: f32,
    /// Eikonal points per step, near the proxy.
    pub eikonal_points: usize,
    /// Proxy vertices the mask loss reaches the network through per step, drawn anew each step from those
    /// with a gradient: the network's cost is per point, and a random subset is an unbiased estimate.
    pub surrogate_points: usize,
    pub seed: u64,
}

impl Default for ConsistencyOptions {
    fn default() -> Self {
        Self {
            iterations: 60,
            views_per_iteration: 4,
            remesh_every: 20,
            cells: 64,
            // Measured on a top and pants (20 frames, 256 px): radius 2 with the label dilated by one pixel
            // lowered the splat loss while the meshes' IoU fell (pants 0.903 -> 0.896); 1.25 raised both.
            splat: SplatOptions {
                radius: 1.25,
                ..SplatOptions::default()
            },
            learning_rate: 5e-4,
            curve_weight: 1.0,
            cap_weight: 1.0,
            eikonal_weight: 0.1,
            eikonal_points: 1024,
            surrogate_points: 4096,
            seed: 5,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConsistencyError {
    #[error("marching cubes: {0}")]
    MarchingCubes(#[from] MarchingCubesError),
    #[error("splat: {0}")]
    Splat(#[from] SplatError),
    #[error("occluders: {0}")]
    Render(#[from] RenderError),
    #[error("garment {0}: the SDF has no zero set left")]
    Vanished(usize),
    #[error("cancelled")]
    Cancelled,
}

/// Points the SDF of one garment must keep on its zero set besides the proxy: its curves, its caps.
#[derive(Debug, Clone, Default)]
pub struct Anchors {
    pub curves: Vec<[f32; 3]>,
    pub caps: Vec<[f32; 3]>,
}

/// One garment's proxy between re-extractions.
struct Proxy {
    mesh: Mesh,
    weights: Vec<[f32; NUM_JOINTS]>,
    /// Per vertex ∇f/|∇f|² at extraction: how it moves per unit of f (the zero set's implicit derivative).
    directions: Vec<[f32; 3]>,
}

/// A garment's proxy in one view: world positions and each vertex's 3x3 linear map (row-major).
type Posed = (Vec<[f32; 3]>, Vec<[f32; 9]>);
/// Per garment the batch's mean mask loss, and per garment and vertex its canonical gradient.
type MaskGradients = (Vec<f64>, Vec<Vec<[f32; 3]>>);

/// Mean mask loss per iteration, per garment: what progress shows and tests check.
pub type LossHistory = Vec<Vec<f64>>;

/// Runs the loop on every garment's SDF (autodiff device) jointly, since each occludes the others.
/// `iteration_done(i, losses)` is called after each iteration and cancels when it returns false.
pub fn optimize(
    sdfs: &mut Vec<Sdf>,
    anchors: &[Anchors],
    views: &dyn Views,
    options: &ConsistencyOptions,
    mut iteration_done: impl FnMut(usize, &[f64]) -> bool,
) -> Result<LossHistory, ConsistencyError> {
    let mut optims: Vec<_> = sdfs.iter().map(|_| AdamConfig::new().init()).collect();
    let mut proxies: Vec<Proxy> = Vec::new();
    let mut rng = SplitMix64::new(options.seed);
    let mut history = Vec::with_capacity(options.iterations);
    let mut best: Vec<Option<Best>> = sdfs.iter().map(|_| None).collect();
    for it in 0..options.iterations {
        if it % options.remesh_every.max(1) == 0 {
            proxies = remesh(sdfs, views, options)?;
            keep_best(&mut best, sdfs, &proxies, views, options)?;
        }
        let batch: Vec<usize> = (0..options.views_per_iteration)
            .map(|k| (it * options.views_per_iteration + k) * 7919 % views.count().max(1))
            .collect();
        let (losses, gradients) = mask_gradients(&proxies, views, &batch, options)?;
        let stepped: Vec<Sdf> = std::mem::take(sdfs)
            .into_iter()
            .zip(optims.iter_mut())
            .zip(proxies.iter_mut().zip(&gradients).zip(anchors))
            .map(|((sdf, optim), ((proxy, gradient), anchors))| {
                let step = MaskStep {
                    gradient,
                    anchors,
                    options,
                    learning_rate: cosine_rate(options.learning_rate, it, options.iterations),
                };
                step.apply(sdf, optim, proxy, &mut rng)
            })
            .collect();
        *sdfs = stepped;
        let done = iteration_done(it, &losses);
        history.push(losses);
        if !done {
            return Err(ConsistencyError::Cancelled);
        }
    }
    if options.iterations > 0 {
        let proxies = remesh(sdfs, views, options)?;
        keep_best(&mut best, sdfs, &proxies, views, options)?;
        for (sdf, best) in sdfs.iter_mut().zip(best) {
            if let Some(restored) = best.and_then(|b| Sdf::from_weights(&b.weights, &sdf.device)) {
                *sdf = restored;
            }
        }
    }
    Ok(history)
}

/// A garment's lowest mask loss over all views at a re-extraction so far, and its SDF then.
struct Best {
    loss: f64,
    weights: SdfWeights,
}

/// Scores every garment's fresh proxy on all views and keeps each SDF that beats its best so far: a batch
/// of a few views is a noisy gradient, and on some captures the loop wandered off and ended worse than it
/// began (a pants' mean IoU 0.90 -> 0.87); the loop's result is never worse than its start on the masks.
fn keep_best(
    best: &mut [Option<Best>],
    sdfs: &[Sdf],
    proxies: &[Proxy],
    views: &dyn Views,
    options: &ConsistencyOptions,
) -> Result<(), ConsistencyError> {
    let all: Vec<usize> = (0..views.count()).collect();
    let (losses, _) = mask_gradients(proxies, views, &all, options)?;
    for ((slot, sdf), loss) in best.iter_mut().zip(sdfs).zip(losses) {
        if slot.as_ref().is_none_or(|b| loss < b.loss) {
            *slot = Some(Best {
                loss,
                weights: sdf.weights(),
            });
        }
    }
    Ok(())
}

fn remesh(
    sdfs: &[Sdf],
    views: &dyn Views,
    options: &ConsistencyOptions,
) -> Result<Vec<Proxy>, ConsistencyError> {
    sdfs.iter()
        .enumerate()
        .map(|(g, sdf)| {
            let surface = proxy::extract(sdf, options.cells)?;
            if surface.mesh.vertices.is_empty() {
                return Err(ConsistencyError::Vanished(g));
            }
            let weights = views.weights(g, &surface.mesh.vertices);
            let (_, gradients) = sdf.values_and_gradients(&surface.mesh.vertices);
            let directions = gradients
                .iter()
                .map(|g| {
                    let g2 = dot(*g, *g).max(MIN_GRADIENT2);
                    g.map(|c| c / g2)
                })
                .collect();
            Ok(Proxy {
                mesh: surface.mesh,
                weights,
                directions,
            })
        })
        .collect()
}

/// Per garment the mean mask loss over the batch and the canonical gradient of its sum.
fn mask_gradients(
    proxies: &[Proxy],
    views: &dyn Views,
    batch: &[usize],
    options: &ConsistencyOptions,
) -> Result<MaskGradients, ConsistencyError> {
    let mut losses = vec![0.0; proxies.len()];
    let mut gradients: Vec<Vec<[f32; 3]>> = proxies
        .iter()
        .map(|p| vec![[0.0; 3]; p.mesh.vertices.len()])
        .collect();
    let (width, height) = views.size();
    for &view in batch {
        let posed: Vec<Posed> = proxies
            .par_iter()
            .map(|p| views.pose(view, &p.mesh.vertices, &p.weights))
            .collect();
        let camera = views.camera(view);
        let body = rasterize_world(
            &[views.body(view)],
            |p| camera.screen(p),
            width,
            height,
            &RasterOptions::default(),
        )?
        .depth;
        for g in 0..proxies.len() {
            let depth = occluder_depth(views, view, (proxies, &posed), &body, g, &options.splat)?;
            let loss = silhouette_loss(
                camera,
                width,
                height,
                &posed[g].0,
                &depth,
                views.target(view, g),
                &options.splat,
            )?;
            losses[g] += loss.loss / batch.len() as f64;
            let linear = &posed[g].1;
            for ((acc, gw), a) in gradients[g].iter_mut().zip(&loss.gradient).zip(linear) {
                // Canonical gradient: A^T times the world gradient (A row-major 3x3).
                for k in 0..3 {
                    acc[k] += a[k] * gw[0] + a[3 + k] * gw[1] + a[6 + k] * gw[2];
                }
            }
        }
    }
    Ok((losses, gradients))
}

/// The occluder depth at each pixel: the body's (`body`, already drawn) and every garment's but
/// `garment`'s, the garments layered (`render::splat::layered_occluder`).
fn occluder_depth(
    views: &dyn Views,
    view: usize,
    (proxies, posed): (&[Proxy], &[Posed]),
    body: &[f32],
    garment: usize,
    splat: &SplatOptions,
) -> Result<Vec<f32>, ConsistencyError> {
    let (width, height) = views.size();
    let camera = views.camera(view);
    let others: Vec<MeshView> = proxies
        .iter()
        .enumerate()
        .filter(|(g, _)| *g != garment)
        .map(|(g, p)| (posed[g].0.as_slice(), p.mesh.faces.as_slice()))
        .collect();
    if others.is_empty() {
        return Ok(body.to_vec());
    }
    let garments = rasterize_world(
        &others,
        |p| camera.screen(p),
        width,
        height,
        &RasterOptions::default(),
    )?
    .depth;
    Ok(body
        .iter()
        .zip(&garments)
        .map(|(&b, &g)| layered_occluder(b, g, splat))
        .collect())
}

/// Floor of |∇f|² in a proxy's directions, so a flat spot of the SDF cannot send a vertex far.
const MIN_GRADIENT2: f32 = 0.25;

/// Largest move of a proxy vertex towards the new zero set per step, metres: the directions are from the
/// last extraction, and a clamped step cannot run away where they have gone stale. At 5 mm the proxy
/// lagged behind a shrinking sphere's zero set and the SDF overshot (0.44 -> 0.21 m, truth 0.24).
const MAX_PROJECTION: f32 = 0.02;

/// One garment's Adam step of its SDF on the mask loss through its zero set: the loss's gradient g at a
/// proxy vertex reaches the network as the coefficient -(g·∇f/|∇f|²) on f there, besides the anchors
/// and the eikonal term. The proxy then follows the new zero set by one Newton step.
struct MaskStep<'a> {
    gradient: &'a [[f32; 3]],
    anchors: &'a Anchors,
    options: &'a ConsistencyOptions,
    learning_rate: f64,
}

impl MaskStep<'_> {
    fn apply(
        &self,
        mut sdf: Sdf,
        optim: &mut burn::optim::ModuleOptimizer,
        proxy: &mut Proxy,
        rng: &mut SplitMix64,
    ) -> Sdf {
        let Some(mut loss) = self.surrogate(&sdf, proxy, rng) else {
            return sdf;
        };
        loss = loss + self.anchor_terms(&sdf, proxy, rng);
        let grads = GradientsParams::from_grads(loss.backward(), &sdf.net);
        sdf.net = optim.step(self.learning_rate, sdf.net, grads);
        let values = sdf.values(&proxy.mesh.vertices);
        for ((v, f), d) in proxy.mesh.vertices.iter_mut().zip(values).zip(&proxy.directions) {
            for k in 0..3 {
                v[k] -= (f * d[k]).clamp(-MAX_PROJECTION, MAX_PROJECTION);
            }
        }
        sdf
    }

    /// Σ c_v f(v) over a random subset of the vertices with a gradient, scaled so that its expectation is
    /// the mean over all vertices with the coefficients normalized to mean magnitude 1 (Adam sees the
    /// shape of the gradient, not the image's scale). `None` when no vertex has a gradient.
    fn surrogate(&self, sdf: &Sdf, proxy: &Proxy, rng: &mut SplitMix64) -> Option<Tensor<1>> {
        let coefficients: Vec<f32> = self
            .gradient
            .iter()
            .zip(&proxy.directions)
            .map(|(g, d)| -dot(*g, *d))
            .collect();
        let n = coefficients.len();
        let mean_abs = coefficients.iter().map(|c| c.abs()).sum::<f32>() / n.max(1) as f32;
        if mean_abs <= 0.0 || !mean_abs.is_finite() {
            return None;
        }
        let moving: Vec<usize> = (0..n).filter(|&i| coefficients[i] != 0.0).collect();
        let drawn: Vec<usize> = if moving.len() <= self.options.surrogate_points {
            moving.clone()
        } else {
            (0..self.options.surrogate_points)
                .map(|_| moving[(rng.next_u64() % moving.len() as u64) as usize])
                .collect()
        };
        let share = moving.len() as f32 / (drawn.len().max(1) * n) as f32 / mean_abs;
        let (points, weights): (Vec<[f32; 3]>, Vec<f32>) = drawn
            .iter()
            .map(|&i| (proxy.mesh.vertices[i], coefficients[i] * share))
            .unzip();
        let unit = sdf
            .query(&points, false)
            .value
            .div_scalar(sdf.normalization.scale);
        let weights = Tensor::<1>::from_floats(weights.as_slice(), &sdf.device);
        Some((unit.reshape([points.len()]) * weights).sum())
    }

    /// The curves and caps on the zero set (RMS of f in network units) and unit gradient near the proxy.
    fn anchor_terms(&self, sdf: &Sdf, proxy: &Proxy, rng: &mut SplitMix64) -> Tensor<1> {
        let (options, anchors, scale) = (self.options, self.anchors, sdf.normalization.scale);
        let unit_rms = |points: &[[f32; 3]]| {
            let unit = sdf.query(points, false).value.div_scalar(scale);
            unit.powi_scalar(2).mean().add_scalar(1e-12).sqrt()
        };
        let n = proxy.mesh.vertices.len().max(1) as u64;
        let near: Vec<[f32; 3]> = (0..options.eikonal_points)
            .map(|_| {
                let p = proxy.mesh.vertices[(rng.next_u64() % n) as usize];
                p.map(|c| c + 0.02 * scale * (2.0 * rng.next_f64() as f32 - 1.0))
            })
            .collect();
        let mut loss = match sdf.query(&near, true).gradient {
            Some(g) => {
                let norms = g.powi_scalar(2).sum_dim(1).add_scalar(1e-12).sqrt();
                norms
                    .sub_scalar(1.0)
                    .powi_scalar(2)
                    .mean()
                    .mul_scalar(options.eikonal_weight)
            }
            None => Tensor::<1>::zeros([1], &sdf.device),
        };
        if !anchors.curves.is_empty() && options.curve_weight > 0.0 {
            let curves = subsample(&anchors.curves, options.surrogate_points, rng);
            loss = loss + unit_rms(&curves).mul_scalar(options.curve_weight);
        }
        if !anchors.caps.is_empty() && options.cap_weight > 0.0 {
            let caps = subsample(&anchors.caps, options.surrogate_points / 4, rng);
            loss = loss + unit_rms(&caps).mul_scalar(options.cap_weight);
        }
        loss
    }
}

/// `count` of `points` drawn with replacement, or all of them when there are no more.
fn subsample(points: &[[f32; 3]], count: usize, rng: &mut SplitMix64) -> Vec<[f32; 3]> {
    if points.len() <= count {
        return points.to_vec();
    }
    (0..count)
        .map(|_| points[(rng.next_u64() % points.len() as u64) as usize])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::{dot, norm, sub};
    use crate::recon::surface::net::{Normalization, SdfConfig};
    use burn::prelude::Device;

    const SIDE: usize = 64;
    const TRUE_RADIUS: f32 = 0.24;

    /// Four cameras around a sphere at the origin; each target is the true sphere's silhouette, dilated
    /// by a pixel as the capture's labels are (the splat's soft edge reaches past the points).
    struct Spheres {
        cameras: Vec<Camera>,
        targets: Vec<Vec<bool>>,
    }

    impl Spheres {
        fn new() -> Self {
            let cameras: Vec<Camera> = (0..4)
                .map(|k| {
                    let a = std::f64::consts::FRAC_PI_2 * k as f64;
                    let (s, c) = a.sin_cos();
                    // Camera axes as rows: right, down, forward (towards the origin from distance 1.5).
                    let rotation = [[c, 0.0, -s], [0.0, -1.0, 0.0], [-s, 0.0, -c]];
                    let eye = [1.5 * s, 0.0, 1.5 * c];
                    let translation =
                        [0, 1, 2].map(|i| -(0..3).map(|j| rotation[i][j] * eye[j]).sum::<f64>());
                    Camera {
                        rotation,
                        translation,
                        ..Camera::identity(80.0, 80.0, 31.5, 31.5)
                    }
                })
                .collect();
            let targets = cameras
                .iter()
                .map(|cam| {
                    (0..SIDE * SIDE)
                        .map(|i| {
                            let (o, d) = cam.pixel_ray((i % SIDE) as f32, (i / SIDE) as f32);
                            let t = -dot(o, d);
                            let closest = [0, 1, 2].map(|k| o[k] + t * d[k]);
                            norm(sub(closest, [0.0; 3])) <= TRUE_RADIUS
                        })
                        .collect::<Vec<bool>>()
                })
                .map(|t| crate::render::splat::dilate(&t, SIDE, SIDE, 1).unwrap())
                .collect();
            Self { cameras, targets }
        }
    }

    impl Views for Spheres {
        fn count(&self) -> usize {
            self.cameras.len()
        }
        fn size(&self) -> (usize, usize) {
            (SIDE, SIDE)
        }
        fn camera(&self, view: usize) -> &Camera {
            &self.cameras[view]
        }
        fn target(&self, view: usize, _: usize) -> &[bool] {
            &self.targets[view]
        }
        fn body(&self, _: usize) -> (&[[f32; 3]], &[[u32; 3]]) {
            (&[], &[])
        }
        fn weights(&self, _: usize, points: &[[f32; 3]]) -> Vec<[f32; NUM_JOINTS]> {
            vec![[0.0; NUM_JOINTS]; points.len()]
        }
        fn pose(
            &self,
            _: usize,
            points: &[[f32; 3]],
            _: &[[f32; NUM_JOINTS]],
        ) -> (Vec<[f32; 3]>, Vec<[f32; 9]>) {
            let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
            (points.to_vec(), vec![identity; points.len()])
        }
    }

    fn mean_radius(sdf: &Sdf) -> f32 {
        let mesh = proxy::extract(sdf, 48).unwrap().mesh;
        mesh.vertices.iter().map(|&p| norm(p)).sum::<f32>() / mesh.vertices.len() as f32
    }

    /// A sphere too large for its silhouettes shrinks towards the true one under the mask loop alone.
    #[test]
    fn the_masks_pull_a_too_large_sphere_towards_the_true_one() {
        let device = Device::flex().autodiff();
        let config = SdfConfig {
            width: 64,
            hidden_layers: 3,
            init_radius: 0.6,
        };
        let norm = Normalization {
            center: [0.0; 3],
            scale: 0.5,
        };
        let mut sdfs = vec![Sdf::new(config, norm, 3, &device)];
        let start = mean_radius(&sdfs[0]);
        let options = ConsistencyOptions {
            iterations: 30,
            remesh_every: 10,
            cells: 32,
            ..ConsistencyOptions::default()
        };
        let history = optimize(
            &mut sdfs,
            &[Anchors::default()],
            &Spheres::new(),
            &options,
            |_, _| true,
        )
        .unwrap();
        let end = mean_radius(&sdfs[0]);
        println!(
            "radius {start} -> {end}; mask loss {first} -> {last}",
            first = history[0][0],
            last = history[history.len() - 1][0]
        );
        // Measured: 0.441 -> 0.231 m (mask loss 0.711 -> 0.189); a pixel is 1.9 cm at the sphere.
        assert!(
            (end - TRUE_RADIUS).abs() < 0.02,
            "radius {start} -> {end}, truth {TRUE_RADIUS}"
        );
    }
}
