//! Differentiable soft silhouette of a point cloud splatted against an occluder depth buffer, the soft
//! IoU against a dilated parsing mask, and the loss's closed-form gradient with respect to the world points.

use rayon::prelude::*;
use thiserror::Error;

use super::MAX_SIDE;
use crate::camera::Camera;

/// Rows of the image per parallel band of the forward pass: small enough to spread 256 rows over a few
/// threads, large enough that a disk (2r+1 rows) rarely spans more than two bands.
const BAND_ROWS: usize = 16;

#[derive(Debug, Error, PartialEq)]
pub enum SplatError {
    #[error("image size {width}x{height} is out of range (1 to {MAX_SIDE} a side)")]
    Size { width: usize, height: usize },
    #[error("splat radius {0} px must be finite and positive")]
    Radius(f32),
    #[error("{what} has {found} values, the {width}x{height} image needs {}", width * height)]
    Length {
        what: &'static str,
        found: usize,
        width: usize,
        height: usize,
    },
    #[error("coverage has {coverage} pixels but the target mask {target}")]
    Mismatch { coverage: usize, target: usize },
}

/// How points are splatted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplatOptions {
    /// Disk radius in pixels.
    pub radius: f32,
    /// A point counts at a pixel while its camera depth is at most the occluder depth there plus this
    /// (world units): a garment lying on the body must not be hidden by the body's own z-buffer at the
    /// pixels around its vertices, where the body's depth is sampled a few pixels away.
    pub depth_tolerance: f32,
    /// Points at camera depth <= near (or with a non-finite coordinate) are dropped: no coverage, zero
    /// gradient.
    pub near: f32,
}

/// Depth tolerance, world units, of a garment's splat against another garment: cloth worn under cloth
/// lies a few millimetres inside it (a waistband under a top's hem), which the body's tolerance would
/// count as seen.
pub const LAYER_TOLERANCE: f32 = 2e-3;

/// The occluder depth a garment's splat is tested against at one pixel, from the body's depth there and
/// the nearest other garment's: that garment moved forward so only `LAYER_TOLERANCE` applies to it.
pub fn layered_occluder(body: f32, garment: f32, options: &SplatOptions) -> f32 {
    body.min(garment - (options.depth_tolerance - LAYER_TOLERANCE).max(0.0))
}

impl Default for SplatOptions {
    fn default() -> Self {
        Self {
            radius: 3.0,
            depth_tolerance: 1e-2,
            near: 1e-3,
        }
    }
}

/// One point as the splat sees it.
#[derive(Debug, Clone, Copy)]
struct Splat {
    u: f32,
    v: f32,
    z: f32,
    /// Its window of pixels, clipped to the image; empty (`x0 > x1`) for dropped points.
    x0: i64,
    x1: i64,
    y0: i64,
    y1: i64,
    /// `∂(u, v)/∂x_world`, the pinhole Jacobian at the point.
    jacobian: [[f32; 3]; 2],
}

impl Splat {
    fn new(camera: &Camera, p: [f32; 3], width: usize, height: usize, options: &SplatOptions) -> Self {
        let ([u, v], z) = camera.project_with_depth(p);
        let dropped = Splat {
            u,
            v,
            z,
            x0: 0,
            x1: -1,
            y0: 0,
            y1: -1,
            jacobian: [[0.0; 3]; 2],
        };
        if !(p.iter().all(|c| c.is_finite()) && z > options.near && u.is_finite() && v.is_finite()) {
            return dropped;
        }
        let r = options.radius;
        let clip = |lo: f32, hi: f32, side: usize| {
            (
                (lo.ceil() as i64).max(0),
                (hi.floor() as i64).min(side as i64 - 1),
            )
        };
        let (x0, x1) = clip(u - r, u + r, width);
        let (y0, y1) = clip(v - r, v + r, height);
        Splat {
            x0,
            x1,
            y0,
            y1,
            jacobian: pinhole_jacobian(camera, p),
            ..dropped
        }
    }

    fn touches_image(&self) -> bool {
        self.x0 <= self.x1 && self.y0 <= self.y1
    }
}

/// `∂(u, v)/∂x` for u = cx + fx·c₀/c₂, v = cy + fy·c₁/c₂, c = R·x + t.
fn pinhole_jacobian(camera: &Camera, p: [f32; 3]) -> [[f32; 3]; 2] {
    let c = camera.to_camera(p).map(f64::from);
    let r = &camera.rotation;
    let (a, b) = (c[0] / c[2], c[1] / c[2]);
    let (gu, gv) = (camera.fx / c[2], camera.fy / c[2]);
    [
        [0, 1, 2].map(|j| (gu * (r[0][j] - a * r[2][j])) as f32),
        [0, 1, 2].map(|j| (gv * (r[1][j] - b * r[2][j])) as f32),
    ]
}

/// The soft silhouette of one garment's points in one frame, with what its backward pass needs.
///
/// Each projected point k is a disk of radius r pixels with weight `w_k(p) = 1 - d²/r²` at pixel centre p
/// (d its distance from the point), counted only where the point is not behind the occluders at p. The
/// coverage is `m(p) = 1 - Π_k (1 - w_k(p))`, the alpha of the disks composited as layers of alpha w_k
/// (what REC-MV's point renderer does). Why this composition: it is bounded in [0, 1] and smooth inside
/// the disks (a clamped sum is neither), it does not depend on the order of the points (a garment's own
/// silhouette does not care which of its vertices is in front), a lone disk centre saturates its pixel,
/// and `∂m/∂w_k = Π_{j≠k} (1 - w_j)` is closed form. Since `1 - w_k = d²/r²`, the transmittance
/// `T = 1 - m` is a product of squared distances and `∂m/∂u_k = 2 (x - u_k) T / d²`: no division by a
/// `1 - w_k` that can round to zero, and no r left over.
#[derive(Debug, Clone)]
pub struct SoftSilhouette<'a> {
    pub width: usize,
    pub height: usize,
    /// m(p) in [0, 1], row-major.
    pub coverage: Vec<f32>,
    /// 1 - m(p), kept apart because it is the product the gradient divides, and `1 - coverage` loses
    /// it where m is near 1.
    transmittance: Vec<f32>,
    splats: Vec<Splat>,
    occluder_depth: &'a [f32],
    options: SplatOptions,
}

impl<'a> SoftSilhouette<'a> {
    /// Splats `points` (world space) seen by `camera` into a `width x height` image. `occluder_depth` is
    /// per pixel the nearest camera depth of the other surfaces (body, other garments; `f32::INFINITY`
    /// where there are none), e.g. `Raster::depth`. Runs on the current rayon pool, in bands of rows;
    /// the result does not depend on the number of threads.
    pub fn render(
        camera: &Camera,
        width: usize,
        height: usize,
        points: &[[f32; 3]],
        occluder_depth: &'a [f32],
        options: &SplatOptions,
    ) -> Result<Self, SplatError> {
        check_size(width, height)?;
        check_len("occluder depth", occluder_depth.len(), width, height)?;
        if !(options.radius.is_finite() && options.radius > 0.0) {
            return Err(SplatError::Radius(options.radius));
        }
        let splats: Vec<Splat> = points
            .par_iter()
            .map(|&p| Splat::new(camera, p, width, height, options))
            .collect();
        let bands = band_lists(&splats, height);
        let mut transmittance = vec![1.0f32; width * height];
        transmittance
            .par_chunks_mut(BAND_ROWS * width)
            .zip(&bands)
            .enumerate()
            .for_each(|(b, (t, list))| {
                let rows = (b * BAND_ROWS) as i64..(b * BAND_ROWS) as i64 + (t.len() / width) as i64;
                let occ = &occluder_depth[rows.start as usize * width..][..t.len()];
                for &k in list {
                    splat_into_band(&splats[k as usize], rows.clone(), width, occ, options, t);
                }
            });
        let coverage = transmittance.par_iter().map(|&t| 1.0 - t).collect();
        Ok(Self {
            width,
            height,
            coverage,
            transmittance,
            splats,
            occluder_depth,
            options: *options,
        })
    }

    /// `∂L/∂x_world` of every point given `∂L/∂m` per pixel (row-major), the occlusion test held fixed.
    /// Dropped points and points whose disk reaches no pixel centre of the image get zero.
    pub fn backward(&self, grad_coverage: &[f32]) -> Result<Vec<[f32; 3]>, SplatError> {
        check_len("coverage gradient", grad_coverage.len(), self.width, self.height)?;
        Ok(self
            .splats
            .par_iter()
            .map(|s| {
                let [gu, gv] = self.pixel_gradient(s, grad_coverage);
                let j = &s.jacobian;
                [0, 1, 2].map(|i| gu * j[0][i] + gv * j[1][i])
            })
            .collect())
    }

    /// `∂L/∂(u, v)` of one point: Σ_p ∂L/∂m · 2 (p - (u, v)) T / d² over the pixels it covers.
    fn pixel_gradient(&self, s: &Splat, grad: &[f32]) -> [f32; 2] {
        let r2 = self.options.radius * self.options.radius;
        let (mut gu, mut gv) = (0.0f32, 0.0f32);
        for y in s.y0..=s.y1 {
            let dy = y as f32 - s.v;
            let row = y as usize * self.width;
            for x in s.x0..=s.x1 {
                let dx = x as f32 - s.u;
                let d2 = dx * dx + dy * dy;
                let i = row + x as usize;
                // At d = 0 the weight is at its maximum, so its derivative (and the term) is zero.
                if d2 >= r2
                    || d2 == 0.0
                    || !in_front(s.z, self.occluder_depth[i], self.options.depth_tolerance)
                {
                    continue;
                }
                let a = 2.0 * grad[i] * self.transmittance[i] / d2;
                gu += a * dx;
                gv += a * dy;
            }
        }
        [gu, gv]
    }
}

/// Multiplies one point's factors `d²/r²` into the transmittance of the band holding image rows `rows`.
fn splat_into_band(
    s: &Splat,
    rows: std::ops::Range<i64>,
    width: usize,
    occ: &[f32],
    options: &SplatOptions,
    t: &mut [f32],
) {
    let r2 = options.radius * options.radius;
    let inv_r2 = 1.0 / r2;
    for y in s.y0.max(rows.start)..=s.y1.min(rows.end - 1) {
        let dy = y as f32 - s.v;
        let dy2 = dy * dy;
        let row = (y - rows.start) as usize * width;
        for x in s.x0..=s.x1 {
            let dx = x as f32 - s.u;
            let d2 = dx * dx + dy2;
            let i = row + x as usize;
            if d2 < r2 && in_front(s.z, occ[i], options.depth_tolerance) {
                t[i] *= d2 * inv_r2;
            }
        }
    }
}

/// The hard occlusion test, one expression for both passes so that they agree to the last bit.
fn in_front(z: f32, occluder: f32, tolerance: f32) -> bool {
    z <= occluder + tolerance
}

/// For each band of `BAND_ROWS` rows, the points whose window reaches it, in point order (so every pixel
/// multiplies its factors in the same order whatever the thread count).
fn band_lists(splats: &[Splat], height: usize) -> Vec<Vec<u32>> {
    let mut bands = vec![Vec::new(); height.div_ceil(BAND_ROWS)];
    for (k, s) in splats.iter().enumerate().filter(|(_, s)| s.touches_image()) {
        for band in &mut bands[s.y0 as usize / BAND_ROWS..=s.y1 as usize / BAND_ROWS] {
            band.push(k as u32);
        }
    }
    bands
}

fn check_size(width: usize, height: usize) -> Result<(), SplatError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(SplatError::Size { width, height });
    }
    Ok(())
}

fn check_len(what: &'static str, found: usize, width: usize, height: usize) -> Result<(), SplatError> {
    if found != width * height {
        return Err(SplatError::Length {
            what,
            found,
            width,
            height,
        });
    }
    Ok(())
}

/// Soft IoU loss `1 - Σ m·g / Σ (m + g - m·g)` of a coverage against a target mask, and `∂L/∂m` per
/// pixel: `-1/U` inside the target, `I/U²` outside (I, U the two sums). Both empty: loss 0, gradient 0.
/// Sums in f64 over fixed chunks, so the result does not depend on the thread count.
pub fn iou_loss(coverage: &[f32], target: &[bool]) -> Result<(f64, Vec<f32>), SplatError> {
    if coverage.len() != target.len() {
        return Err(SplatError::Mismatch {
            coverage: coverage.len(),
            target: target.len(),
        });
    }
    let (inter, union) = coverage
        .par_chunks(4096)
        .zip(target.par_chunks(4096))
        .map(|(m, g)| {
            m.iter().zip(g).fold((0.0f64, 0.0f64), |(i, u), (&m, &g)| {
                if g {
                    (i + m as f64, u + 1.0)
                } else {
                    (i, u + m as f64)
                }
            })
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold((0.0, 0.0), |(i, u), (a, b)| (i + a, u + b));
    if union <= 0.0 {
        return Ok((0.0, vec![0.0; coverage.len()]));
    }
    let (inside, outside) = ((-1.0 / union) as f32, (inter / (union * union)) as f32);
    let grad = target
        .par_iter()
        .map(|&g| if g { inside } else { outside })
        .collect();
    Ok((1.0 - inter / union, grad))
}

/// Square max filter of side `2·radius + 1` (REC-MV's max-pool dilation of the parsing label, stride 1,
/// padded with false), row-major. Two separable passes of running counts: O(pixels) whatever the radius.
pub fn dilate(mask: &[bool], width: usize, height: usize, radius: usize) -> Result<Vec<bool>, SplatError> {
    check_size(width, height)?;
    check_len("mask", mask.len(), width, height)?;
    let rows: Vec<bool> = mask
        .par_chunks(width)
        .flat_map_iter(|row| dilate_line(row, radius))
        .collect();
    // Column counts: counts[y * width + x] = trues of `rows` in column x above row y.
    let mut counts = vec![0u32; (height + 1) * width];
    for y in 0..height {
        let (above, below) = counts.split_at_mut((y + 1) * width);
        let prev = &above[y * width..];
        for ((c, &p), &m) in below[..width]
            .iter_mut()
            .zip(prev)
            .zip(&rows[y * width..][..width])
        {
            *c = p + m as u32;
        }
    }
    Ok((0..height)
        .into_par_iter()
        .flat_map_iter(|y| {
            let lo = &counts[y.saturating_sub(radius) * width..][..width];
            let hi = &counts[(y + radius + 1).min(height) * width..][..width];
            hi.iter().zip(lo).map(|(h, l)| h > l).collect::<Vec<_>>()
        })
        .collect())
}

/// One row of the max filter, from prefix counts.
fn dilate_line(line: &[bool], radius: usize) -> Vec<bool> {
    let mut prefix = Vec::with_capacity(line.len() + 1);
    prefix.push(0u32);
    for &b in line {
        prefix.push(prefix[prefix.len() - 1] + b as u32);
    }
    (0..line.len())
        .map(|x| prefix[(x + radius + 1).min(line.len())] > prefix[x.saturating_sub(radius)])
        .collect()
}

/// What one frame's mask term gives a garment: the loss, its IoU and the gradient per world point.
#[derive(Debug, Clone, PartialEq)]
pub struct SilhouetteLoss {
    /// `1 - soft IoU`.
    pub loss: f64,
    /// `∂loss/∂x_world` per point, in the points' order.
    pub gradient: Vec<[f32; 3]>,
}

/// Render, score against `target` (the dilated parsing mask) and differentiate in one call.
pub fn silhouette_loss(
    camera: &Camera,
    width: usize,
    height: usize,
    points: &[[f32; 3]],
    occluder_depth: &[f32],
    target: &[bool],
    options: &SplatOptions,
) -> Result<SilhouetteLoss, SplatError> {
    check_size(width, height)?;
    check_len("target mask", target.len(), width, height)?;
    let silhouette = SoftSilhouette::render(camera, width, height, points, occluder_depth, options)?;
    let (loss, grad) = iou_loss(&silhouette.coverage, target)?;
    Ok(SilhouetteLoss {
        loss,
        gradient: silhouette.backward(&grad)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{RasterOptions, rasterize};
    use nalgebra::UnitQuaternion;

    /// SplitMix64 in [0, 1): test data without a rand dependency.
    fn uniform(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let z = (*state ^ (*state >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn tilted_camera(f: f64, cx: f64, cy: f64) -> Camera {
        let r = UnitQuaternion::from_euler_angles(0.2, -0.4, 0.7)
            .to_rotation_matrix()
            .into_inner();
        let mut m = [
            [0.0, 0.0, 0.0, 0.1],
            [0.0, 0.0, 0.0, -0.2],
            [0.0, 0.0, 0.0, 0.5],
            [0.0, 0.0, 0.0, 1.0],
        ];
        for (i, row) in m.iter_mut().take(3).enumerate() {
            for (j, v) in row.iter_mut().take(3).enumerate() {
                *v = r[(i, j)];
            }
        }
        Camera::from_world_to_camera_4x4(f, f * 1.1, cx, cy, m).unwrap()
    }

    /// The world point that `camera` sees at pixel (u, v) and depth z, in f64.
    fn unproject(camera: &Camera, u: f64, v: f64, z: f64) -> [f64; 3] {
        let c = [
            (u - camera.cx) * z / camera.fx,
            (v - camera.cy) * z / camera.fy,
            z,
        ];
        let d = [0, 1, 2].map(|i| c[i] - camera.translation[i]);
        let r = &camera.rotation;
        [0, 1, 2].map(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2])
    }

    /// The splat and its IoU loss written out in f64, pixel by pixel over every point: the truth for the
    /// finite differences.
    fn reference_loss(
        camera: &Camera,
        (w, h): (usize, usize),
        points: &[[f64; 3]],
        occluder: &[f32],
        target: &[bool],
        options: &SplatOptions,
    ) -> f64 {
        let r2 = (options.radius as f64).powi(2);
        let r = &camera.rotation;
        let screen: Vec<[f64; 3]> = points
            .iter()
            .map(|p| {
                let c = [0, 1, 2]
                    .map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + camera.translation[i]);
                [
                    camera.cx + camera.fx * c[0] / c[2],
                    camera.cy + camera.fy * c[1] / c[2],
                    c[2],
                ]
            })
            .collect();
        let (mut inter, mut union) = (0.0, 0.0);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let mut t = 1.0;
                for &[u, v, z] in &screen {
                    let d2 = (x as f64 - u).powi(2) + (y as f64 - v).powi(2);
                    if z > options.near as f64
                        && d2 < r2
                        && z <= occluder[i] as f64 + options.depth_tolerance as f64
                    {
                        t *= d2 / r2;
                    }
                }
                let m = 1.0 - t;
                inter += if target[i] { m } else { 0.0 };
                union += if target[i] { 1.0 } else { m };
            }
        }
        1.0 - inter / union
    }

    fn disk_mask((w, h): (usize, usize), centre: [f64; 2], radius: f64) -> Vec<bool> {
        (0..w * h)
            .map(|i| ((i % w) as f64 - centre[0]).hypot((i / w) as f64 - centre[1]) <= radius)
            .collect()
    }

    /// Random points in view, none within `margin` px of a disk edge at any pixel centre and none within
    /// 1 cm of the occlusion threshold, where the loss is not differentiable.
    fn smooth_points(
        camera: &Camera,
        n: usize,
        options: &SplatOptions,
        threshold: f64,
        seed: u64,
    ) -> Vec<[f64; 3]> {
        let mut state = seed;
        let margin = 0.05;
        let r = options.radius as f64;
        let mut points = Vec::new();
        while points.len() < n {
            let (u, v) = (3.0 + 26.0 * uniform(&mut state), 3.0 + 26.0 * uniform(&mut state));
            let z = 2.0 + uniform(&mut state);
            let near_edge = (0..32 * 32).any(|i| {
                let d = ((i % 32) as f64 - u).hypot((i / 32) as f64 - v);
                (d - r).abs() < margin
            });
            if !near_edge && (z - threshold).abs() > 0.01 {
                points.push(unproject(camera, u, v, z));
            }
        }
        points
    }

    fn to_f32(points: &[[f64; 3]]) -> Vec<[f32; 3]> {
        points.iter().map(|p| p.map(|c| c as f32)).collect()
    }

    #[test]
    fn gradient_matches_central_differences_of_an_f64_reference() {
        let size = (32, 32);
        let camera = tilted_camera(40.0, 15.5, 16.0);
        let options = SplatOptions {
            radius: 3.5,
            depth_tolerance: 0.01,
            near: 1e-3,
        };
        // An occluder at 2.5 over the left half hides the points behind it there.
        let occluder: Vec<f32> = (0..32 * 32)
            .map(|i| if i % 32 < 16 { 2.5 } else { f32::INFINITY })
            .collect();
        let target = disk_mask(size, [15.0, 17.0], 9.0);
        let points = smooth_points(&camera, 60, &options, 2.51, 7);
        let points32 = to_f32(&points);
        let got = silhouette_loss(&camera, 32, 32, &points32, &occluder, &target, &options).unwrap();
        let loss_ref = reference_loss(&camera, size, &points, &occluder, &target, &options);
        assert!((got.loss - loss_ref).abs() < 1e-5, "{} vs {loss_ref}", got.loss);

        let h = 1e-5;
        let mut numeric = vec![[0.0f64; 3]; points.len()];
        for k in 0..points.len() {
            for c in 0..3 {
                let mut p = points.clone();
                p[k][c] += h;
                let plus = reference_loss(&camera, size, &p, &occluder, &target, &options);
                p[k][c] -= 2.0 * h;
                let minus = reference_loss(&camera, size, &p, &occluder, &target, &options);
                numeric[k][c] = (plus - minus) / (2.0 * h);
            }
        }
        let scale = numeric.iter().flatten().fold(0.0f64, |a, &b| a.max(b.abs()));
        assert!(scale > 1e-3, "the configuration has no gradient: {scale}");
        let (mut worst, mut significant) = (0.0f64, 0);
        for (a, n) in got.gradient.iter().zip(&numeric) {
            for c in 0..3 {
                let err = (a[c] as f64 - n[c]).abs();
                assert!(err < 1e-3 * scale, "{a:?} vs {n:?}");
                if n[c].abs() > 1e-2 * scale {
                    worst = worst.max(err / n[c].abs());
                    significant += 1;
                }
            }
        }
        println!(
            "{significant} significant components of {}, worst relative error {worst:.2e}",
            3 * points.len()
        );
        assert!(significant > 60, "{significant}");
        assert!(worst < 1e-2, "{worst}");
    }

    fn front_camera() -> Camera {
        // Point (0, 0, 2) lands exactly on pixel centre (10, 12); 0.02 m sideways is 0.5 px.
        Camera::identity(50.0, 50.0, 10.0, 12.0)
    }

    #[test]
    fn one_point_at_a_pixel_centre_covers_one_minus_d2_over_r2() {
        let open = vec![f32::INFINITY; 24 * 24];
        let options = SplatOptions::default();
        let s = SoftSilhouette::render(&front_camera(), 24, 24, &[[0.0, 0.0, 2.0]], &open, &options).unwrap();
        let mut inside = 0;
        for y in 0..24 {
            for x in 0..24 {
                let d2 = ((x as f64 - 10.0).powi(2) + (y as f64 - 12.0).powi(2)) / 9.0;
                let want = if d2 < 1.0 { 1.0 - d2 } else { 0.0 };
                let m = s.coverage[y * 24 + x] as f64;
                assert!((m - want).abs() < 1e-6, "({x}, {y}): {m} vs {want}");
                inside += (d2 < 1.0) as usize;
            }
        }
        assert_eq!(s.coverage[12 * 24 + 10], 1.0);
        // Integer offsets with dx^2 + dy^2 < 9: 5 in each of the columns dx = -2..=2.
        assert_eq!(inside, 25, "pixel centres strictly inside a radius-3 disk");

        // A second point half a pixel right composites as 1 - (1 - w1)(1 - w2).
        let two = [[0.0, 0.0, 2.0], [0.02, 0.0, 2.0]];
        let s = SoftSilhouette::render(&front_camera(), 24, 24, &two, &open, &options).unwrap();
        for (x, y) in [(9, 12), (11, 12), (12, 13), (8, 10), (13, 12)] {
            let w = |u: f64| (1.0 - ((x as f64 - u).powi(2) + (y as f64 - 12.0).powi(2)) / 9.0).max(0.0);
            let want = 1.0 - (1.0 - w(10.0)) * (1.0 - w(10.5));
            assert!((s.coverage[y * 24 + x] as f64 - want).abs() < 1e-6, "({x}, {y})");
        }
    }

    #[test]
    fn occluders_in_front_hide_points_and_their_gradient() {
        let (w, h) = (24, 24);
        let camera = front_camera();
        let points = [[0.0, 0.0, 2.0], [0.05, 0.01, 2.0], [-0.07, -0.03, 2.0]];
        let target = disk_mask((w, h), [12.0, 12.0], 6.0);
        let options = SplatOptions::default();
        let plane = |z: f32, right: f32| {
            let screen = [
                [-1.0, -1.0, z],
                [right, -1.0, z],
                [right, 25.0, z],
                [-1.0, 25.0, z],
            ];
            rasterize(&screen, &[[0, 1, 2], [0, 2, 3]], w, h, &RasterOptions::default()).unwrap()
        };
        let open = vec![f32::INFINITY; w * h];
        let free = silhouette_loss(&camera, w, h, &points, &open, &target, &options).unwrap();
        let free_m = SoftSilhouette::render(&camera, w, h, &points, &open, &options)
            .unwrap()
            .coverage;
        assert!(
            free.gradient.iter().all(|g| g.iter().any(|&c| c.abs() > 1e-3)),
            "{:?}",
            free.gradient
        );

        let front = plane(1.5, 25.0);
        assert_eq!(front.covered_count(), w * h);
        let hidden = SoftSilhouette::render(&camera, w, h, &points, &front.depth, &options).unwrap();
        assert!(hidden.coverage.iter().all(|&m| m == 0.0));
        let hidden = silhouette_loss(&camera, w, h, &points, &front.depth, &target, &options).unwrap();
        assert_eq!(hidden.loss, 1.0);
        assert!(
            hidden.gradient.iter().flatten().all(|&g| g == 0.0),
            "{:?}",
            hidden.gradient
        );

        let behind = plane(2.5, 25.0);
        let seen = silhouette_loss(&camera, w, h, &points, &behind.depth, &target, &options).unwrap();
        assert_eq!(seen, free);

        // An occluder over the columns x <= 9 only: zero there, untouched elsewhere.
        let half = plane(1.5, 9.5);
        let m = SoftSilhouette::render(&camera, w, h, &points, &half.depth, &options)
            .unwrap()
            .coverage;
        for i in 0..w * h {
            let want = if half.depth[i].is_finite() { 0.0 } else { free_m[i] };
            assert_eq!(m[i], want, "pixel {i}");
        }
        assert!(m.iter().zip(&free_m).any(|(a, b)| a != b) && m.iter().any(|&v| v > 0.5));
    }

    /// A point 5 mm behind the skin counts as seen (cloth lying on the body), a point 5 mm behind
    /// another garment does not (a waistband under a top), and one 1 mm behind either is seen.
    #[test]
    fn garments_hide_cloth_under_them_where_the_body_would_not() {
        let (w, h) = (24, 24);
        let options = SplatOptions::default();
        let coverage = |z: f32, occluder: [f32; 2]| {
            let depth = vec![layered_occluder(occluder[0], occluder[1], &options); w * h];
            let s =
                SoftSilhouette::render(&front_camera(), w, h, &[[0.0, 0.0, z]], &depth, &options).unwrap();
            s.coverage[12 * w + 10]
        };
        let surface = 2.0;
        assert_eq!(coverage(surface + 0.005, [surface, f32::INFINITY]), 1.0);
        assert_eq!(coverage(surface + 0.005, [f32::INFINITY, surface]), 0.0);
        assert_eq!(coverage(surface + 0.001, [f32::INFINITY, surface]), 1.0);
        assert_eq!(coverage(surface + 0.001, [surface, f32::INFINITY]), 1.0);
        assert_eq!(coverage(surface + 0.02, [surface, f32::INFINITY]), 0.0);
    }

    #[test]
    fn points_behind_the_camera_or_off_the_image_get_nothing() {
        let (w, h) = (24, 24);
        let open = vec![f32::INFINITY; w * h];
        let target = disk_mask((w, h), [3.0, 12.0], 5.0);
        let options = SplatOptions::default();
        // Behind the camera (its mirrored pixel would be in the image), far left of the image, NaN, and
        // 1.5 px left of the image: the last one's disk still reaches columns 0 and 1.
        let points = [
            [0.0, 0.0, -2.0],
            [-2.0, 0.0, 2.0],
            [f32::NAN, 0.0, 2.0],
            [-0.46, 0.0, 2.0],
        ];
        let s = SoftSilhouette::render(&front_camera(), w, h, &points, &open, &options).unwrap();
        let loss = silhouette_loss(&front_camera(), w, h, &points, &open, &target, &options).unwrap();
        assert_eq!(&loss.gradient[..3], &[[0.0; 3]; 3]);
        assert!(loss.gradient[3][0].abs() > 1e-4, "{:?}", loss.gradient[3]);
        let touched: Vec<usize> = (0..w * h)
            .filter(|&i| s.coverage[i] > 0.0)
            .map(|i| i % w)
            .collect();
        assert!(
            !touched.is_empty() && touched.iter().all(|&x| x <= 1),
            "{touched:?}"
        );
    }

    #[test]
    fn descent_grows_a_too_small_disk_of_points_towards_its_target() {
        let (w, h) = (64, 64);
        let camera = Camera::identity(100.0, 100.0, 32.0, 32.0);
        let target = disk_mask((w, h), [32.0, 32.0], 14.0);
        let open = vec![f32::INFINITY; w * h];
        let options = SplatOptions::default();
        // A grid of points 1.5 px apart filling a disk of radius 10 px at depth 2.
        let mut points = Vec::new();
        for i in -7i32..=7 {
            for j in -7i32..=7 {
                let (u, v) = (1.5 * i as f32, 1.5 * j as f32);
                if u.hypot(v) <= 10.0 {
                    points.push([u * 0.02, v * 0.02, 2.0]);
                }
            }
        }
        let mut ious = Vec::new();
        for _ in 0..50 {
            let step = silhouette_loss(&camera, w, h, &points, &open, &target, &options).unwrap();
            ious.push(1.0 - step.loss);
            // Normalized steps (the largest move 0.3 px = 6 mm at depth 2): the gradient's own scale
            // depends on the image and the number of points, and a fixed rate overshoots.
            let largest = step
                .gradient
                .iter()
                .map(|g| g.iter().map(|c| c * c).sum::<f32>().sqrt())
                .fold(0.0f32, f32::max);
            let rate = if largest > 0.0 { 0.006 / largest } else { 0.0 };
            for (p, g) in points.iter_mut().zip(&step.gradient) {
                for c in 0..3 {
                    p[c] -= rate * g[c];
                }
            }
        }
        let last = 1.0
            - silhouette_loss(&camera, w, h, &points, &open, &target, &options)
                .unwrap()
                .loss;
        println!("soft IoU {:.4} -> {last:.4}", ious[0]);
        // Rising, up to the jitter of a converged outline (measured dips of at most 2.5e-3).
        assert!(ious.windows(2).all(|p| p[1] >= p[0] - 5e-3), "{ious:?}");
        assert!(last - ious[0] > 0.1, "{ious:?} {last}");
    }

    #[test]
    fn iou_loss_known_answer_and_its_derivative() {
        let m = [0.5f32, 1.0, 0.0, 0.25];
        let g = [true, true, false, false];
        // I = 0.5 + 1 = 1.5, U = 1 + 1 + 0 + 0.25 = 2.25.
        let (loss, grad) = iou_loss(&m, &g).unwrap();
        assert!((loss - 1.0 / 3.0).abs() < 1e-12, "{loss}");
        let want = [-1.0 / 2.25, -1.0 / 2.25, 1.5 / (2.25 * 2.25), 1.5 / (2.25 * 2.25)];
        for (a, b) in grad.iter().zip(want) {
            assert!((*a as f64 - b).abs() < 1e-7, "{grad:?}");
        }
        let formula = |m: &[f64]| {
            let i: f64 = m.iter().zip(g).map(|(m, g)| m * g as u8 as f64).sum();
            let u: f64 = m
                .iter()
                .zip(g)
                .map(|(m, g)| m + g as u8 as f64 - m * g as u8 as f64)
                .sum();
            1.0 - i / u
        };
        for p in 0..4 {
            let mut plus: Vec<f64> = m.iter().map(|&x| x as f64).collect();
            let mut minus = plus.clone();
            plus[p] += 1e-6;
            minus[p] -= 1e-6;
            let fd = (formula(&plus) - formula(&minus)) / 2e-6;
            assert!((fd - grad[p] as f64).abs() < 1e-6, "{p}: {fd} vs {}", grad[p]);
        }
        assert_eq!(iou_loss(&[0.0; 3], &[false; 3]).unwrap(), (0.0, vec![0.0; 3]));
        assert_eq!(iou_loss(&[1.0; 2], &[true; 2]).unwrap().0, 0.0);
        assert!(matches!(
            iou_loss(&[0.0; 3], &[false; 2]),
            Err(SplatError::Mismatch { .. })
        ));
    }

    #[test]
    fn dilate_matches_a_brute_force_max_filter() {
        let mut state = 11u64;
        for (w, h) in [(1, 1), (1, 7), (9, 1), (13, 11), (32, 20)] {
            let mask: Vec<bool> = (0..w * h).map(|_| uniform(&mut state) < 0.08).collect();
            for radius in [0, 1, 2, 4, 40] {
                let got = dilate(&mask, w, h, radius).unwrap();
                for y in 0..h {
                    for x in 0..w {
                        let want = (0..h).any(|yy| {
                            (0..w).any(|xx| {
                                mask[yy * w + xx] && xx.abs_diff(x) <= radius && yy.abs_diff(y) <= radius
                            })
                        });
                        assert_eq!(got[y * w + x], want, "{w}x{h} r={radius} at ({x}, {y})");
                    }
                }
            }
            assert_eq!(dilate(&mask, w, h, 0).unwrap(), mask);
        }
        assert!(matches!(
            dilate(&[true; 5], 2, 2, 1),
            Err(SplatError::Length { .. })
        ));
        assert!(matches!(dilate(&[], 0, 0, 1), Err(SplatError::Size { .. })));
    }

    #[test]
    fn thread_count_does_not_change_the_result() {
        let camera = tilted_camera(40.0, 15.5, 16.0);
        let options = SplatOptions::default();
        let points = to_f32(&smooth_points(&camera, 200, &options, 0.0, 3));
        let occluder: Vec<f32> = (0..32 * 32).map(|i| 2.2 + (i % 7) as f32 * 0.1).collect();
        let target = disk_mask((32, 32), [16.0, 16.0], 10.0);
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| silhouette_loss(&camera, 32, 32, &points, &occluder, &target, &options).unwrap())
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let camera = front_camera();
        let open = vec![f32::INFINITY; 16];
        let ok = SplatOptions::default();
        let zero = SplatOptions { radius: 0.0, ..ok };
        assert_eq!(
            SoftSilhouette::render(&camera, 4, 4, &[], &open, &zero).unwrap_err(),
            SplatError::Radius(0.0)
        );
        assert!(matches!(
            SoftSilhouette::render(&camera, 4, 5, &[], &open, &ok),
            Err(SplatError::Length { .. })
        ));
        assert!(matches!(
            SoftSilhouette::render(&camera, 0, 4, &[], &[], &ok),
            Err(SplatError::Size { .. })
        ));
        let s = SoftSilhouette::render(&camera, 4, 4, &[], &open, &ok).unwrap();
        assert!(matches!(s.backward(&[0.0; 3]), Err(SplatError::Length { .. })));
        assert!(matches!(
            silhouette_loss(&camera, 4, 4, &[], &open, &[false; 3], &ok),
            Err(SplatError::Length { .. })
        ));
    }
}
