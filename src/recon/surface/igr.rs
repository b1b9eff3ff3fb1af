//! SDF initialization by implicit geometric regularization (IGR, Gropp et al. 2020): the network is fitted
//! to oriented surface samples of the closed template (|f|, normal agreement) with the eikonal term in space,
//! and to the signed distance of the closed template at points off it.
//!
//! The distance term is ours, not IGR's: the eikonal term alone leaves the sign of far space free, and a
//! long-sleeved top's fit grew a spurious surface in a corner of its box larger than the garment itself.
//!
//! Losses are in network units (the garment's box spans [-1, 1]) so the weights mean the same for a skirt
//! and a shirt. Batches come from a fixed pool of samples with a seeded stream: the same input gives the
//! same network.

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;

use rayon::prelude::*;

use super::net::Sdf;
use crate::geometry::PointGrid;
use crate::geometry::mesh::{Mesh, dot, normalize, sub};
use crate::metrics::{SplitMix64, sample_surface_faces};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IgrOptions {
    pub steps: usize,
    pub surface_batch: usize,
    /// Points off the surface per step for the eikonal term: half near samples, half uniform in the box.
    pub space_batch: usize,
    pub learning_rate: f64,
    pub normal_weight: f32,
    pub eikonal_weight: f32,
    /// Weight of |f - d| at the space points, d the signed distance to the closed template.
    pub distance_weight: f32,
    /// Spread of the near samples around the surface, in network units.
    pub near_sigma: f32,
    pub seed: u64,
}

impl Default for IgrOptions {
    fn default() -> Self {
        Self {
            steps: 300,
            surface_batch: 2048,
            space_batch: 1024,
            learning_rate: 5e-3,
            normal_weight: 1.0,
            eikonal_weight: 0.1,
            distance_weight: 1.0,
            near_sigma: 0.05,
            seed: 1,
        }
    }
}

/// Oriented points on a closed surface, in canonical metres.
#[derive(Debug, Clone, Default)]
pub struct OrientedSamples {
    pub points: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
}

impl OrientedSamples {
    /// `n` area-uniform samples of `mesh` with its face normals (outward for an outward mesh).
    pub fn of_mesh(mesh: &Mesh, n: usize, seed: u64) -> Result<Self, crate::metrics::MetricsError> {
        let normals = mesh.face_area_normals();
        let (points, normals) = sample_surface_faces(&mesh.vertices, &mesh.faces, n, seed)?
            .into_iter()
            .map(|(p, f)| (p, normalize(normals[f])))
            .unzip();
        Ok(Self { points, normals })
    }
}

/// Loss after each step's parts, for progress reports and tests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IgrLosses {
    pub surface: f32,
    pub normal: f32,
    pub eikonal: f32,
    pub distance: f32,
}

/// Fits `sdf` (on an autodiff device) to `samples`; `step_done(step, losses)` is told after every step and
/// stops the fit when it returns false (cancel). Returns the network and the last step's losses.
pub fn fit(
    mut sdf: Sdf,
    samples: &OrientedSamples,
    options: &IgrOptions,
    mut step_done: impl FnMut(usize, IgrLosses) -> bool,
) -> (Sdf, IgrLosses) {
    let mut optim = AdamConfig::new().init();
    let mut rng = SplitMix64::new(options.seed);
    let mut last = IgrLosses::default();
    if samples.points.is_empty() {
        return (sdf, last);
    }
    let space = SpacePool::new(&sdf, samples, options, &mut rng);
    for step in 0..options.steps {
        let batch = batch(samples, &space, options, &mut rng);
        let (loss, losses) = igr_loss(&sdf, &batch, options);
        let grads = GradientsParams::from_grads(loss.backward(), &sdf.net);
        let lr = cosine_rate(options.learning_rate, step, options.steps);
        sdf.net = optim.step(lr, sdf.net, grads);
        last = losses;
        if !step_done(step, losses) {
            break;
        }
    }
    (sdf, last)
}

/// Cosine decay to a tenth of the starting rate: a large rate finds the shape, a small one its detail.
pub(crate) fn cosine_rate(start: f64, step: usize, steps: usize) -> f64 {
    let t = step as f64 / steps.max(1) as f64;
    start * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
}

/// Space points with their signed distance to the closed template, drawn once: half near the surface,
/// half uniform in the box. The distance is to the nearest sample, signed by that sample's normal.
struct SpacePool {
    points: Vec<[f32; 3]>,
    distances: Vec<f32>,
}

/// Space points per batch element in the pool: enough variety, a one-off cost.
const POOL_FACTOR: usize = 16;

impl SpacePool {
    fn new(sdf: &Sdf, samples: &OrientedSamples, options: &IgrOptions, rng: &mut SplitMix64) -> Self {
        let (norm, sigma) = (sdf.normalization, options.near_sigma * sdf.normalization.scale);
        let pool = samples.points.len() as u64;
        let points: Vec<[f32; 3]> = (0..options.space_batch * POOL_FACTOR)
            .map(|k| {
                if k % 2 == 0 {
                    let s = samples.points[(rng.next_u64() % pool) as usize];
                    [0, 1, 2].map(|a| s[a] + sigma * gaussian(rng))
                } else {
                    [0, 1, 2].map(|a| norm.center[a] + norm.scale * (2.0 * rng.next_f64() as f32 - 1.0))
                }
            })
            .collect();
        // Cells of a twentieth of the box keep far queries to a few shells.
        let grid = PointGrid::new(&samples.points, Some(norm.scale / 10.0));
        let distances = points
            .par_iter()
            .map(|&p| {
                grid.nearest(p).map_or(0.0, |(i, d2)| {
                    let offset = sub(p, samples.points[i as usize]);
                    d2.sqrt().copysign(dot(offset, samples.normals[i as usize]))
                })
            })
            .collect();
        Self { points, distances }
    }
}

/// One step's points: surface samples with their normals, then space points with their distances.
struct Batch {
    points: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    distances: Vec<f32>,
}

fn batch(samples: &OrientedSamples, space: &SpacePool, options: &IgrOptions, rng: &mut SplitMix64) -> Batch {
    let mut points = Vec::with_capacity(options.surface_batch + options.space_batch);
    let mut normals = Vec::with_capacity(options.surface_batch);
    for _ in 0..options.surface_batch {
        let i = (rng.next_u64() % samples.points.len() as u64) as usize;
        points.push(samples.points[i]);
        normals.push(samples.normals[i]);
    }
    let mut distances = Vec::with_capacity(options.space_batch);
    for _ in 0..options.space_batch {
        let i = (rng.next_u64() % space.points.len().max(1) as u64) as usize;
        points.push(space.points[i]);
        distances.push(space.distances[i]);
    }
    Batch {
        points,
        normals,
        distances,
    }
}

fn gaussian(rng: &mut SplitMix64) -> f32 {
    let (u1, u2) = (rng.next_f64().max(1e-300), rng.next_f64());
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// The loss on one batch: the first `normals.len()` points are on the surface.
fn igr_loss(sdf: &Sdf, batch: &Batch, options: &IgrOptions) -> (Tensor<1>, IgrLosses) {
    let (on, off) = (batch.normals.len(), batch.distances.len());
    let out = sdf.query(&batch.points, true);
    let Some(gradient) = out.gradient else {
        unreachable!("queried with tangents")
    };
    let unit = out.value.div_scalar(sdf.normalization.scale);
    let surface = unit.clone().narrow(0, 0, on).abs().mean();
    let target =
        Tensor::<1>::from_floats(batch.distances.as_slice(), &sdf.device).div_scalar(sdf.normalization.scale);
    let distance = (unit.narrow(0, on, off).reshape([off]) - target).abs().mean();
    let flat: Vec<f32> = batch.normals.iter().flatten().copied().collect();
    let n = Tensor::<1>::from_floats(flat.as_slice(), &sdf.device).reshape([on, 3]);
    let normal = (gradient.clone().narrow(0, 0, on) - n)
        .powi_scalar(2)
        .sum_dim(1)
        .add_scalar(1e-12)
        .sqrt()
        .mean();
    let norms = gradient.powi_scalar(2).sum_dim(1).add_scalar(1e-12).sqrt();
    let eikonal = norms.sub_scalar(1.0).powi_scalar(2).mean();
    let total = surface.clone()
        + normal.clone().mul_scalar(options.normal_weight)
        + eikonal.clone().mul_scalar(options.eikonal_weight)
        + distance.clone().mul_scalar(options.distance_weight);
    let scalar = |t: Tensor<1>| t.into_scalar::<f32>();
    let losses = IgrLosses {
        surface: scalar(surface),
        normal: scalar(normal),
        eikonal: scalar(eikonal),
        distance: scalar(distance),
    };
    (total, losses)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recon::surface::net::{Normalization, SdfConfig};

    /// An ellipsoid with semi-axes (0.3, 0.5, 0.2) m: the outward unit sphere, scaled per axis.
    fn ellipsoid() -> Mesh {
        let mut m = crate::geometry::shapes::uv_sphere(1.0, [0.0; 3], 48, 24);
        for v in &mut m.vertices {
            *v = [0.3 * v[0], 0.5 * v[1], 0.2 * v[2]];
        }
        m
    }

    /// Distance of `p` to the ellipsoid surface, approximated by the radial scaling (exact enough for
    /// a check at the centimetre level on this mildly eccentric shape).
    fn ellipsoid_offset(p: [f32; 3]) -> f32 {
        let q = (p[0] / 0.3).powi(2) + (p[1] / 0.5).powi(2) + (p[2] / 0.2).powi(2);
        let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        r * (1.0 - 1.0 / q.sqrt())
    }

    #[test]
    fn igr_fits_an_ellipsoid_whose_zero_set_lies_on_it() {
        let mesh = ellipsoid();
        let samples = OrientedSamples::of_mesh(&mesh, 20_000, 4).unwrap();
        let device = Device::flex().autodiff();
        let config = SdfConfig {
            width: 64,
            hidden_layers: 3,
            init_radius: 0.5,
        };
        let norm = Normalization::around(&mesh.vertices, 0.25);
        let sdf = Sdf::new(config, norm, 2, &device);
        let options = IgrOptions {
            steps: 250,
            surface_batch: 1024,
            space_batch: 512,
            ..IgrOptions::default()
        };
        let mut first = None;
        let (sdf, last) = fit(sdf, &samples, &options, |_, l| {
            first.get_or_insert(l);
            true
        });
        let first = first.unwrap();
        assert!(
            last.surface < 0.25 * first.surface,
            "surface loss {} -> {}",
            first.surface,
            last.surface
        );

        // The whole box the network covers, as the surface stage extracts it (largest piece).
        let surface = crate::recon::surface::proxy::extract(&sdf, 64).unwrap();
        let offsets: Vec<f32> = surface
            .mesh
            .vertices
            .iter()
            .map(|&p| ellipsoid_offset(p).abs())
            .collect();
        let mean = offsets.iter().sum::<f32>() / offsets.len() as f32;
        let worst = offsets.iter().copied().fold(0.0, f32::max);
        assert!(
            mean < 0.006 && worst < 0.03,
            "zero set off the ellipsoid: mean {mean} m, worst {worst} m"
        );
        // Normals point out: the SDF grows along the outward direction.
        let values = sdf.values(&[[0.0, 0.0, 0.0], [0.36, 0.0, 0.0], [0.0, 0.0, 0.26]]);
        assert!(
            values[0] < -0.1 && values[1] > 0.02 && values[2] > 0.02,
            "{values:?}"
        );
    }
}
