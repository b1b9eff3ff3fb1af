//! Nearest-neighbour queries over a fixed point set with a uniform hash grid.
//! Exact results; fast when queries lie near the points (surfaces, garment offsets), as they do here.

use std::collections::HashMap;

use super::mesh::{dot, points_bounds, sub};

/// A uniform grid over points answering exact nearest-point queries.
pub struct PointGrid {
    points: Vec<[f32; 3]>,
    cell: f32,
    origin: [f32; 3],
    cells: HashMap<[i32; 3], Vec<u32>>,
    /// Bounds of occupied cells, so a search knows when it has covered everything.
    lo: [i32; 3],
    hi: [i32; 3],
}

impl PointGrid {
    /// Builds the grid; `cell` is chosen from the point density when `None`.
    pub fn new(points: &[[f32; 3]], cell: Option<f32>) -> Self {
        let (lo, hi) = points_bounds(points);
        let extent = sub(hi, lo);
        let volume = (extent[0].max(1e-3) * extent[1].max(1e-3) * extent[2].max(1e-3)) as f64;
        let auto = ((volume / points.len().max(1) as f64).cbrt() * 2.0) as f32;
        let cell = cell.unwrap_or(auto).max(1e-6);
        let mut cells: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
        let key = |p: [f32; 3]| -> [i32; 3] { [0, 1, 2].map(|k| ((p[k] - lo[k]) / cell).floor() as i32) };
        let mut klo = [i32::MAX; 3];
        let mut khi = [i32::MIN; 3];
        for (i, p) in points.iter().enumerate() {
            let k = key(*p);
            for d in 0..3 {
                klo[d] = klo[d].min(k[d]);
                khi[d] = khi[d].max(k[d]);
            }
            cells.entry(k).or_default().push(i as u32);
        }
        Self {
            points: points.to_vec(),
            cell,
            origin: lo,
            cells,
            lo: klo,
            hi: khi,
        }
    }

    pub fn points(&self) -> &[[f32; 3]] {
        &self.points
    }

    /// The nearest point's index and squared distance; `None` for an empty set.
    pub fn nearest(&self, q: [f32; 3]) -> Option<(u32, f32)> {
        if self.points.is_empty() {
            return None;
        }
        let c = [0, 1, 2].map(|k| ((q[k] - self.origin[k]) / self.cell).floor() as i32);
        let mut best: Option<(u32, f32)> = None;
        let max_shell = (0..3)
            .map(|k| (c[k] - self.lo[k]).abs().max((self.hi[k] - c[k]).abs()))
            .max()
            .unwrap_or(0);
        for shell in 0..=max_shell {
            // Every point outside the searched cube is at least this far away.
            if let Some((_, d2)) = best {
                let reach = (shell - 1).max(0) as f32 * self.cell;
                if reach * reach > d2 {
                    break;
                }
            }
            for dx in -shell..=shell {
                for dy in -shell..=shell {
                    for dz in -shell..=shell {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != shell {
                            continue;
                        }
                        let Some(ids) = self.cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                            continue;
                        };
                        for &i in ids {
                            let d = sub(self.points[i as usize], q);
                            let d2 = dot(d, d);
                            if best.is_none_or(|(_, b)| d2 < b) {
                                best = Some((i, d2));
                            }
                        }
                    }
                }
            }
        }
        best
    }

    /// All points within `radius` of `q`, as (index, squared distance).
    pub fn within(&self, q: [f32; 3], radius: f32) -> Vec<(u32, f32)> {
        let r2 = radius * radius;
        let lo = [0, 1, 2].map(|k| ((q[k] - radius - self.origin[k]) / self.cell).floor() as i32);
        let hi = [0, 1, 2].map(|k| ((q[k] + radius - self.origin[k]) / self.cell).floor() as i32);
        let mut out = Vec::new();
        for x in lo[0].max(self.lo[0])..=hi[0].min(self.hi[0]) {
            for y in lo[1].max(self.lo[1])..=hi[1].min(self.hi[1]) {
                for z in lo[2].max(self.lo[2])..=hi[2].min(self.hi[2]) {
                    if let Some(ids) = self.cells.get(&[x, y, z]) {
                        for &i in ids {
                            let d = sub(self.points[i as usize], q);
                            let d2 = dot(d, d);
                            if d2 <= r2 {
                                out.push((i, d2));
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32) / (1u64 << 24) as f32
    }

    #[test]
    fn matches_brute_force() {
        let mut s = 7u64;
        let pts: Vec<[f32; 3]> = (0..2000)
            .map(|_| [lcg(&mut s), lcg(&mut s) * 2.0, lcg(&mut s) * 0.3])
            .collect();
        let grid = PointGrid::new(&pts, None);
        for _ in 0..500 {
            let q = [
                lcg(&mut s) * 3.0 - 1.0,
                lcg(&mut s) * 3.0 - 0.5,
                lcg(&mut s) * 2.0 - 1.0,
            ];
            let (i, d2) = grid.nearest(q).unwrap();
            let brute = pts
                .iter()
                .map(|p| dot(sub(*p, q), sub(*p, q)))
                .fold(f32::INFINITY, f32::min);
            assert!((d2 - brute).abs() <= 1e-6, "{d2} vs {brute}");
            assert!((dot(sub(pts[i as usize], q), sub(pts[i as usize], q)) - d2).abs() < 1e-6);
            let near = grid.within(q, 0.2);
            let count = pts
                .iter()
                .filter(|p| dot(sub(**p, q), sub(**p, q)) <= 0.04)
                .count();
            assert_eq!(near.len(), count);
        }
        assert!(PointGrid::new(&[], None).nearest([0.0; 3]).is_none());
    }
}
