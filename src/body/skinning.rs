//! Skinning weights for any point of canonical space: a voxel grid fitted to the body's vertex weights
//! and diffused outward, read by trilinear interpolation with its analytic spatial gradient.
//!
//! The grid values minimise `sum_v |trilinear(W)(v) - w_v|^2 + lambda * sum_edges |W_i - W_j|^2` over
//! the body vertices v: near the surface the field reproduces the model's weights, away from it the
//! Laplacian term makes the weights harmonic, which is diffusion from the surface outward. One
//! coordinate convention: world metres, node (i, j, k) at `origin + cell * (i, j, k)`; points outside
//! the grid read the border (clamped), with zero gradient across it.
//!
//! Memory: `nodes * 24 * 4` bytes. The embedded body at the default 64 cells on the long side with
//! 0.2 m margins has 65 x 65 x 23 nodes: about 9 MB.

use rayon::prelude::*;

use super::model::{NUM_JOINTS, SkinningTransforms};
use crate::geometry::mesh::points_bounds;

type W = [f32; NUM_JOINTS];

/// Default cells on the grid's long side.
pub const DEFAULT_RESOLUTION: usize = 64;
/// Default space around the body's bounds, so loose garments stay inside the grid.
pub const DEFAULT_MARGIN: f32 = 0.2;
/// Weight of the smoothness term against the vertex fit; small, so the fit near the surface is tight and
/// the Laplacian only decides where there is no data.
const LAPLACIAN_WEIGHT: f32 = 1e-3;

#[derive(Debug, Clone)]
pub struct SkinningField {
    origin: [f32; 3],
    cell: f32,
    dims: [usize; 3],
    values: Vec<W>,
}

impl SkinningField {
    /// Fits the field to `vertices` with their `weights` (canonical space).
    pub fn build(vertices: &[[f32; 3]], weights: &[W], resolution: usize, margin: f32) -> Self {
        let resolution = resolution.max(2);
        let (lo, hi) = points_bounds(vertices);
        let lo = lo.map(|x| x - margin);
        let hi = hi.map(|x| x + margin);
        let long = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max).max(1e-3);
        let cell = long / resolution as f32;
        let dims = [0, 1, 2].map(|k| (((hi[k] - lo[k]) / cell).ceil() as usize).max(1) + 1);
        let mut field = Self {
            origin: lo,
            cell,
            dims,
            values: vec![[0.0; NUM_JOINTS]; dims.iter().product()],
        };
        field.fit(vertices, weights);
        field
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    pub fn cell_size(&self) -> f32 {
        self.cell
    }
    pub fn origin(&self) -> [f32; 3] {
        self.origin
    }
    pub fn memory_bytes(&self) -> usize {
        self.values.len() * std::mem::size_of::<W>()
    }

    fn node(&self, i: usize, j: usize, k: usize) -> usize {
        (i * self.dims[1] + j) * self.dims[2] + k
    }

    /// Cell index and fractional position of `p`, clamped to the grid.
    fn locate(&self, p: [f32; 3]) -> ([usize; 3], [f32; 3], [bool; 3]) {
        let mut idx = [0usize; 3];
        let mut frac = [0.0f32; 3];
        let mut inside = [true; 3];
        for k in 0..3 {
            let x = (p[k] - self.origin[k]) / self.cell;
            let max_cell = (self.dims[k] - 1) as f32;
            let xc = if x.is_finite() {
                x.clamp(0.0, max_cell)
            } else {
                0.0
            };
            inside[k] = x == xc;
            let i = (xc.floor() as usize).min(self.dims[k] - 2);
            idx[k] = i;
            frac[k] = xc - i as f32;
        }
        (idx, frac, inside)
    }

    /// The 8 corner nodes of `p`'s cell and their trilinear weights.
    fn corners(&self, p: [f32; 3]) -> [(usize, f32); 8] {
        let ([i, j, k], [fx, fy, fz], _) = self.locate(p);
        let mut out = [(0usize, 0.0f32); 8];
        for (c, o) in out.iter_mut().enumerate() {
            let (dx, dy, dz) = ((c >> 2) & 1, (c >> 1) & 1, c & 1);
            let w = (if dx == 1 { fx } else { 1.0 - fx })
                * (if dy == 1 { fy } else { 1.0 - fy })
                * (if dz == 1 { fz } else { 1.0 - fz });
            *o = (self.node(i + dx, j + dy, k + dz), w);
        }
        out
    }

    /// Skinning weights at a canonical point (they sum to 1).
    pub fn weights_at(&self, p: [f32; 3]) -> W {
        let mut out = [0.0f32; NUM_JOINTS];
        for (n, w) in self.corners(p) {
            if w != 0.0 {
                for (o, v) in out.iter_mut().zip(&self.values[n]) {
                    *o += w * v;
                }
            }
        }
        out
    }

    /// Weights and their spatial gradient `d w_j / d p` (zero along axes where `p` is outside the grid).
    pub fn weights_and_gradient(&self, p: [f32; 3]) -> (W, [[f32; 3]; NUM_JOINTS]) {
        let ([i, j, k], f, inside) = self.locate(p);
        let mut w = [0.0f32; NUM_JOINTS];
        let mut g = [[0.0f32; 3]; NUM_JOINTS];
        for c in 0..8 {
            let d = [(c >> 2) & 1, (c >> 1) & 1, c & 1];
            let lin = |a: usize| if d[a] == 1 { f[a] } else { 1.0 - f[a] };
            let dlin = |a: usize| if d[a] == 1 { 1.0 } else { -1.0 };
            let weight = lin(0) * lin(1) * lin(2);
            let grad = [
                dlin(0) * lin(1) * lin(2) / self.cell,
                lin(0) * dlin(1) * lin(2) / self.cell,
                lin(0) * lin(1) * dlin(2) / self.cell,
            ];
            let v = &self.values[self.node(i + d[0], j + d[1], k + d[2])];
            for jn in 0..NUM_JOINTS {
                w[jn] += weight * v[jn];
                for a in 0..3 {
                    if inside[a] {
                        g[jn][a] += grad[a] * v[jn];
                    }
                }
            }
        }
        (w, g)
    }

    /// Poses canonical points: linear blend skinning with the field's weights.
    pub fn lbs(&self, points: &[[f32; 3]], skinning: &SkinningTransforms) -> Vec<[f32; 3]> {
        points
            .par_iter()
            .map(|p| skinning.apply(&self.weights_at(*p), *p))
            .collect()
    }

    /// Fits the nodes around the surface by conjugate gradients on the normal equations (all joints at
    /// once), then fills the rest of the grid outward: nearest-band labels by breadth-first search,
    /// smoothed by Jacobi passes with the fitted band held fixed.
    fn fit(&mut self, vertices: &[[f32; 3]], weights: &[W]) {
        const ITERATIONS: usize = 150;
        const OUTWARD_PASSES: usize = 24;
        let nodes = self.values.len();
        let dims = self.dims;
        let strides = [dims[1] * dims[2], dims[2], 1];
        let neighbours = move |n: usize| -> ([usize; 6], usize) {
            let ijk = [n / strides[0], (n / strides[1]) % dims[1], n % dims[2]];
            let mut out = [0usize; 6];
            let mut c = 0;
            for a in 0..3 {
                if ijk[a] > 0 {
                    out[c] = n - strides[a];
                    c += 1;
                }
                if ijk[a] + 1 < dims[a] {
                    out[c] = n + strides[a];
                    c += 1;
                }
            }
            (out, c)
        };
        let corners: Vec<[(usize, f32); 8]> = vertices.par_iter().map(|v| self.corners(*v)).collect();

        // Band: the corner nodes of cells holding vertices. Only they take part in the fit.
        let mut band_id = vec![u32::MAX; nodes];
        let mut band: Vec<usize> = Vec::new();
        for cs in &corners {
            for &(n, _) in cs {
                if band_id[n] == u32::MAX {
                    band_id[n] = band.len() as u32;
                    band.push(n);
                }
            }
        }
        let nb = band.len();
        // Transposed data term, band node to (vertex, trilinear weight), so both products run in parallel.
        let mut start = vec![0usize; nb + 1];
        for cs in &corners {
            for &(n, _) in cs {
                start[band_id[n] as usize + 1] += 1;
            }
        }
        for b in 0..nb {
            start[b + 1] += start[b];
        }
        let mut fill = start.clone();
        let mut node_vertices = vec![(0u32, 0.0f32); start[nb]];
        for (v, cs) in corners.iter().enumerate() {
            for &(n, w) in cs {
                let b = band_id[n] as usize;
                node_vertices[fill[b]] = (v as u32, w);
                fill[b] += 1;
            }
        }
        let band_neighbours: Vec<([u32; 6], usize)> = band
            .par_iter()
            .map(|&n| {
                let (nbs, c) = neighbours(n);
                let mut out = [0u32; 6];
                let mut k = 0;
                for &m in &nbs[..c] {
                    if band_id[m] != u32::MAX {
                        out[k] = band_id[m];
                        k += 1;
                    }
                }
                (out, k)
            })
            .collect();
        let diag: Vec<f32> = (0..nb)
            .into_par_iter()
            .map(|b| {
                let data: f32 = node_vertices[start[b]..start[b + 1]]
                    .iter()
                    .map(|(_, w)| w * w)
                    .sum();
                data + LAPLACIAN_WEIGHT * band_neighbours[b].1 as f32 + 1e-9
            })
            .collect();
        let band_corners: Vec<[(u32, f32); 8]> = corners
            .iter()
            .map(|cs| cs.map(|(n, w)| (band_id[n], w)))
            .collect();

        // A x = B^T B x + lambda L x over the band.
        let apply = |x: &[W]| -> Vec<W> {
            let at: Vec<W> = band_corners
                .par_iter()
                .map(|cs| {
                    let mut at = [0.0f32; NUM_JOINTS];
                    for &(b, w) in cs {
                        for jn in 0..NUM_JOINTS {
                            at[jn] += w * x[b as usize][jn];
                        }
                    }
                    at
                })
                .collect();
            (0..nb)
                .into_par_iter()
                .map(|b| {
                    let mut o = [0.0f32; NUM_JOINTS];
                    let (nbs, c) = band_neighbours[b];
                    for &m in &nbs[..c] {
                        for jn in 0..NUM_JOINTS {
                            o[jn] += LAPLACIAN_WEIGHT * (x[b][jn] - x[m as usize][jn]);
                        }
                    }
                    for &(v, w) in &node_vertices[start[b]..start[b + 1]] {
                        for jn in 0..NUM_JOINTS {
                            o[jn] += w * at[v as usize][jn];
                        }
                    }
                    o
                })
                .collect()
        };
        let rhs: Vec<W> = (0..nb)
            .into_par_iter()
            .map(|b| {
                let mut o = [0.0f32; NUM_JOINTS];
                for &(v, w) in &node_vertices[start[b]..start[b + 1]] {
                    for jn in 0..NUM_JOINTS {
                        o[jn] += w * weights[v as usize][jn];
                    }
                }
                o
            })
            .collect();
        // Start from the data-weighted mean of each node's vertices: already close to the answer.
        let mut x: Vec<W> = (0..nb)
            .into_par_iter()
            .map(|b| {
                let total: f32 = node_vertices[start[b]..start[b + 1]].iter().map(|(_, w)| w).sum();
                let mut o = [0.0f32; NUM_JOINTS];
                for &(v, w) in &node_vertices[start[b]..start[b + 1]] {
                    for jn in 0..NUM_JOINTS {
                        o[jn] += w / total.max(1e-12) * weights[v as usize][jn];
                    }
                }
                o
            })
            .collect();
        let ax = apply(&x);
        let mut r: Vec<W> = rhs
            .iter()
            .zip(&ax)
            .map(|(b, a)| std::array::from_fn(|j| b[j] - a[j]))
            .collect();
        let mut z: Vec<W> = r.iter().zip(&diag).map(|(r, d)| r.map(|v| v / d)).collect();
        let mut p = z.clone();
        let dotw = |a: &[W], b: &[W]| -> [f64; NUM_JOINTS] {
            a.par_iter()
                .zip(b)
                .fold(
                    || [0.0f64; NUM_JOINTS],
                    |mut acc, (x, y)| {
                        for j in 0..NUM_JOINTS {
                            acc[j] += (x[j] * y[j]) as f64;
                        }
                        acc
                    },
                )
                .reduce(|| [0.0; NUM_JOINTS], |a, b| std::array::from_fn(|j| a[j] + b[j]))
        };
        let mut rz = dotw(&r, &z);
        for _ in 0..ITERATIONS {
            let ap = apply(&p);
            let pap = dotw(&p, &ap);
            let alpha: [f32; NUM_JOINTS] = std::array::from_fn(|j| {
                if pap[j] > 1e-30 {
                    (rz[j] / pap[j]) as f32
                } else {
                    0.0
                }
            });
            x.par_iter_mut().zip(&p).for_each(|(x, p)| {
                for j in 0..NUM_JOINTS {
                    x[j] += alpha[j] * p[j];
                }
            });
            r.par_iter_mut().zip(&ap).for_each(|(r, ap)| {
                for j in 0..NUM_JOINTS {
                    r[j] -= alpha[j] * ap[j];
                }
            });
            z.par_iter_mut()
                .zip(&r)
                .zip(&diag)
                .for_each(|((z, r), d)| *z = r.map(|v| v / d));
            let rz_new = dotw(&r, &z);
            let beta: [f32; NUM_JOINTS] = std::array::from_fn(|j| {
                if rz[j] > 1e-30 {
                    (rz_new[j] / rz[j]) as f32
                } else {
                    0.0
                }
            });
            p.par_iter_mut().zip(&z).for_each(|(p, z)| {
                for j in 0..NUM_JOINTS {
                    p[j] = z[j] + beta[j] * p[j];
                }
            });
            rz = rz_new;
        }
        for v in &mut x {
            normalize_weights(v);
        }

        // Outward: every other node takes the value of the band node it reaches first.
        let mut values = vec![[0.0f32; NUM_JOINTS]; nodes];
        let mut fixed = vec![false; nodes];
        let mut queue = std::collections::VecDeque::with_capacity(nodes);
        for (b, &n) in band.iter().enumerate() {
            values[n] = x[b];
            fixed[n] = true;
            queue.push_back(n);
        }
        let mut reached = fixed.clone();
        while let Some(n) = queue.pop_front() {
            let (nbs, c) = neighbours(n);
            for &m in &nbs[..c] {
                if !reached[m] {
                    reached[m] = true;
                    values[m] = values[n];
                    queue.push_back(m);
                }
            }
        }
        // Jacobi passes turn the label copies into a smooth (harmonic-like) field.
        for _ in 0..OUTWARD_PASSES {
            let prev = &values;
            let next: Vec<W> = (0..nodes)
                .into_par_iter()
                .map(|n| {
                    if fixed[n] {
                        return prev[n];
                    }
                    let (nbs, c) = neighbours(n);
                    let mut o = [0.0f32; NUM_JOINTS];
                    for &m in &nbs[..c] {
                        for jn in 0..NUM_JOINTS {
                            o[jn] += prev[m][jn];
                        }
                    }
                    o.map(|v| v / c as f32)
                })
                .collect();
            values = next;
        }
        let mut x = values;
        for v in &mut x {
            normalize_weights(v);
        }
        self.values = x;
    }
}

/// Least squares can overshoot slightly past [0, 1]; skinning weights must stay a partition of unity.
fn normalize_weights(v: &mut W) {
    let mut sum = 0.0;
    for w in v.iter_mut() {
        *w = w.max(0.0);
        sum += *w;
    }
    if sum > 0.0 {
        v.iter_mut().for_each(|w| *w /= sum);
    } else {
        *v = [1.0 / NUM_JOINTS as f32; NUM_JOINTS];
    }
}

/// Anything that gives skinning weights and their spatial gradient at a canonical point: the field, or
/// a garment's own rule built on it (a skirt's hanging tube).
pub trait WeightSource: Sync {
    fn weights_and_gradient(&self, p: [f32; 3]) -> (W, [[f32; 3]; NUM_JOINTS]);
    fn weights_at(&self, p: [f32; 3]) -> W {
        self.weights_and_gradient(p).0
    }
}

impl WeightSource for SkinningField {
    fn weights_and_gradient(&self, p: [f32; 3]) -> (W, [[f32; 3]; NUM_JOINTS]) {
        SkinningField::weights_and_gradient(self, p)
    }
    fn weights_at(&self, p: [f32; 3]) -> W {
        SkinningField::weights_at(self, p)
    }
}
