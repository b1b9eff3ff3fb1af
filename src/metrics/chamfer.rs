//! Chamfer distance between two triangle surfaces: area-uniform samples of each measured with the exact
//! point-to-surface distance to the other, both directions, in centimetres.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::sample::{check_mesh, derive_seed, double_area, sample_surface};
use super::{CM_PER_M, MetricsError};
use crate::geometry::mesh::{norm, sub};
use crate::geometry::{Mesh, PointGrid};

/// Samples summed per parallel task. Fixed, so the order of the f64 sum, and the result, does not depend
/// on the pool's size or on work stealing.
const CHUNK: usize = 512;

/// Relative slack on f32 search radii: centroids and radii are rounded, the exact test is not.
const SLACK: f32 = 1e-5;

/// Exact distance queries to a triangle surface.
///
/// Candidates come from point grids over triangle centroids: a triangle within distance `d` of a query has
/// its centroid within `d + r` (`r`: centroid to farthest vertex). Triangles are grouped into levels by `r`
/// (powers of two of the median), so one large triangle does not widen every search; per level the search
/// radius is the best distance so far plus the level's largest `r`.
pub struct SurfaceDistance {
    triangles: Vec<[[f32; 3]; 3]>,
    /// Centroid to farthest vertex, per triangle.
    radius: Vec<f32>,
    levels: Vec<Level>,
}

struct Level {
    grid: PointGrid,
    /// The triangle of each grid point.
    triangles: Vec<u32>,
    /// The largest `radius` in the level.
    reach: f32,
}

#[derive(Default)]
struct LevelParts {
    centroids: Vec<[f32; 3]>,
    triangles: Vec<u32>,
    reach: f32,
}

impl SurfaceDistance {
    pub fn new(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Result<Self, MetricsError> {
        check_mesh(vertices, faces)?;
        let triangles: Vec<[[f32; 3]; 3]> = faces.iter().map(|f| f.map(|i| vertices[i as usize])).collect();
        if !triangles.iter().any(|&t| double_area(t) > 0.0) {
            return Err(MetricsError::EmptySurface);
        }
        let centroids: Vec<[f32; 3]> = triangles
            .iter()
            .map(|t| [0, 1, 2].map(|k| (t[0][k] + t[1][k] + t[2][k]) / 3.0))
            .collect();
        let radius: Vec<f32> = triangles
            .iter()
            .zip(&centroids)
            .map(|(t, &c)| t.iter().map(|&v| norm(sub(v, c))).fold(0.0, f32::max))
            .collect();
        let mut sorted = radius.clone();
        let mid = sorted.len() / 2;
        let median = *sorted.select_nth_unstable_by(mid, f32::total_cmp).1;
        let largest = radius.iter().copied().fold(0.0, f32::max);
        let base = median.max(largest * 1e-6).max(f32::MIN_POSITIVE);
        // Per level: centroids, their triangles, the largest radius.
        let mut groups: BTreeMap<u32, LevelParts> = BTreeMap::new();
        for (i, (&c, &r)) in centroids.iter().zip(&radius).enumerate() {
            let level = (r / base).max(1.0).log2().floor() as u32;
            let g = groups.entry(level).or_default();
            g.centroids.push(c);
            g.triangles.push(i as u32);
            g.reach = g.reach.max(r);
        }
        let levels = groups
            .into_values()
            .map(|g| Level {
                // Searches span about 2 * reach each side; cells of that order keep them to a few cells.
                grid: PointGrid::new(&g.centroids, Some((3.0 * g.reach).max(1e-6))),
                triangles: g.triangles,
                reach: g.reach,
            })
            .collect();
        Ok(Self {
            triangles,
            radius,
            levels,
        })
    }

    fn exact(&self, q: [f64; 3], t: u32) -> f64 {
        point_triangle_distance_sq(q, self.triangles[t as usize].map(|v| v.map(f64::from)))
    }

    /// Squared distance (m²) from `p` to the nearest point of the surface.
    pub fn distance_sq(&self, p: [f32; 3]) -> f64 {
        let q = p.map(f64::from);
        // An upper bound first: the exact distance to each level's nearest-centroid triangle.
        let mut best = f64::INFINITY;
        for level in &self.levels {
            if let Some((i, _)) = level.grid.nearest(p) {
                best = best.min(self.exact(q, level.triangles[i as usize]));
            }
        }
        let mut best_d = best.sqrt();
        for level in &self.levels {
            let radius = (best_d as f32 + level.reach) * (1.0 + SLACK) + 1e-6;
            for (i, c2) in level.grid.within(p, radius) {
                let t = level.triangles[i as usize];
                // |p - T| >= |p - centroid| - r: skip triangles that cannot beat the best.
                let lower = c2.sqrt() - self.radius[t as usize];
                if lower > (best_d as f32) * (1.0 + SLACK) + 1e-6 {
                    continue;
                }
                let d2 = self.exact(q, t);
                if d2 < best {
                    best = d2;
                    best_d = d2.sqrt();
                }
            }
        }
        best
    }

    pub fn distance(&self, p: [f32; 3]) -> f64 {
        self.distance_sq(p).sqrt()
    }
}

/// Squared distance from `p` to the closest point of triangle `t` (interior, edges or corners), in f64.
/// Degenerate triangles (segments, points) are handled as their edges.
pub fn point_triangle_distance_sq(p: [f64; 3], t: [[f64; 3]; 3]) -> f64 {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let [a, b, c] = t;
    let closest = |x: [f64; 3]| {
        let d = sub(p, x);
        dot(d, d)
    };
    let along = |o: [f64; 3], e: [f64; 3], s: f64| [o[0] + e[0] * s, o[1] + e[1] * s, o[2] + e[2] * s];
    // Voronoi regions of the corners, then the edges, then the face (Ericson, Real-Time Collision
    // Detection, 5.1.5), each decided from the same six dot products.
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return closest(a);
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return closest(b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return closest(along(a, ab, d1 / (d1 - d3)));
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return closest(c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return closest(along(a, ac, d2 / (d2 - d6)));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return closest(along(b, sub(c, b), (d4 - d3) / ((d4 - d3) + (d5 - d6))));
    }
    let sum = va + vb + vc;
    if sum > 0.0 && sum.is_finite() {
        let (v, w) = (vb / sum, vc / sum);
        return closest([0, 1, 2].map(|k| a[k] + ab[k] * v + ac[k] * w));
    }
    // Collinear corners leave no face region: the nearest point is on one of the edges.
    let segment = |o: [f64; 3], e: [f64; 3]| {
        let len2 = dot(e, e);
        let s = if len2 > 0.0 {
            (dot(sub(p, o), e) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        closest(along(o, e, s))
    };
    segment(a, ab).min(segment(a, ac)).min(segment(b, sub(c, b)))
}

/// How many samples per surface and from which seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChamferOptions {
    pub samples: usize,
    pub seed: u64,
}

impl Default for ChamferOptions {
    fn default() -> Self {
        Self {
            samples: 10_000,
            seed: 0x5EED_C0DE,
        }
    }
}

/// One frame's Chamfer distance between surfaces A and B, in cm (see the module doc of `metrics`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Chamfer {
    /// Mean distance from samples of A to the surface B.
    pub a_to_b_cm: f64,
    /// Mean distance from samples of B to the surface A.
    pub b_to_a_cm: f64,
    /// The mean of the two directions.
    pub cd_cm: f64,
}

/// A surface ready for Chamfer distances: its samples and its distance structure.
pub struct PreparedSurface {
    samples: Vec<[f32; 3]>,
    distance: SurfaceDistance,
}

impl PreparedSurface {
    pub fn new(
        vertices: &[[f32; 3]],
        faces: &[[u32; 3]],
        samples: usize,
        seed: u64,
    ) -> Result<Self, MetricsError> {
        if samples == 0 {
            return Err(MetricsError::Options(
                "a Chamfer distance needs at least one sample".into(),
            ));
        }
        let (s, d) = rayon::join(
            || sample_surface(vertices, faces, samples, seed),
            || SurfaceDistance::new(vertices, faces),
        );
        Ok(Self {
            samples: s?,
            distance: d?,
        })
    }

    pub fn samples(&self) -> &[[f32; 3]] {
        &self.samples
    }

    pub fn distance(&self) -> &SurfaceDistance {
        &self.distance
    }
}

/// Mean distance in cm from `points` to `surface`; NaN for no points.
pub fn mean_distance_cm(points: &[[f32; 3]], surface: &SurfaceDistance) -> f64 {
    let sums: Vec<f64> = points
        .par_chunks(CHUNK)
        .map(|chunk| chunk.iter().map(|&p| surface.distance(p)).sum())
        .collect();
    CM_PER_M * sums.iter().sum::<f64>() / points.len() as f64
}

/// Chamfer distance between two prepared surfaces.
pub fn chamfer_prepared(a: &PreparedSurface, b: &PreparedSurface) -> Chamfer {
    let (a_to_b_cm, b_to_a_cm) = rayon::join(
        || mean_distance_cm(&a.samples, &b.distance),
        || mean_distance_cm(&b.samples, &a.distance),
    );
    Chamfer {
        a_to_b_cm,
        b_to_a_cm,
        cd_cm: 0.5 * (a_to_b_cm + b_to_a_cm),
    }
}

/// Chamfer distance between meshes `a` and `b` (metres in, cm out), each sampled `options.samples` times.
pub fn chamfer(a: &Mesh, b: &Mesh, options: &ChamferOptions) -> Result<Chamfer, MetricsError> {
    let (pa, pb) = rayon::join(
        || {
            PreparedSurface::new(
                &a.vertices,
                &a.faces,
                options.samples,
                derive_seed(options.seed, &[0]),
            )
        },
        || {
            PreparedSurface::new(
                &b.vertices,
                &b.faces,
                options.samples,
                derive_seed(options.seed, &[1]),
            )
        },
    );
    Ok(chamfer_prepared(&pa?, &pb?))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::metrics::SplitMix64;

    use crate::geometry::shapes::uv_sphere;

    fn brute_force(p: [f32; 3], mesh: &Mesh) -> f64 {
        let q = p.map(f64::from);
        mesh.faces
            .iter()
            .map(|f| point_triangle_distance_sq(q, f.map(|i| mesh.vertices[i as usize].map(f64::from))))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn point_triangle_distance_in_every_region() {
        let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let cases = [
            ([0.25, 0.25, 2.0], 4.0), // above the face
            ([-1.0, -1.0, 0.0], 2.0), // corner a
            ([3.0, 0.0, 1.0], 5.0),   // corner b
            ([0.0, 2.0, 0.0], 1.0),   // corner c
            ([0.5, -2.0, 0.0], 4.0),  // edge ab
            ([-3.0, 0.5, 4.0], 25.0), // edge ac
            ([1.0, 1.0, 0.0], 0.5),   // edge bc
            ([0.2, 0.2, 0.0], 0.0),   // inside
        ];
        for (p, want) in cases {
            let got = point_triangle_distance_sq(p, t);
            assert!((got - want).abs() < 1e-12, "{p:?}: {got} vs {want}");
        }
        // Collinear corners act as the segment from 0 to 2 on x.
        let line = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        assert!((point_triangle_distance_sq([1.5, 3.0, 4.0], line) - 25.0).abs() < 1e-12);
        assert!((point_triangle_distance_sq([3.0, 0.0, 0.0], line) - 1.0).abs() < 1e-12);
        let point = [[1.0, 1.0, 1.0]; 3];
        assert!((point_triangle_distance_sq([1.0, 1.0, 3.0], point) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn surface_distance_matches_an_f64_brute_force() {
        // A bumpy sphere plus one large triangle far from the median size, queried inside, on and outside.
        let mut mesh = uv_sphere(0.5, [0.0, 0.0, 2.0], 24, 12);
        let mut rng = SplitMix64::new(11);
        for v in &mut mesh.vertices {
            for c in v.iter_mut() {
                *c += (rng.next_f64() as f32 - 0.5) * 0.02;
            }
        }
        let n = mesh.vertices.len() as u32;
        mesh.vertices
            .extend([[1.0, -1.0, 1.0], [3.0, -1.0, 1.0], [1.0, 1.0, 3.5]]);
        mesh.faces.push([n, n + 1, n + 2]);
        let surface = SurfaceDistance::new(&mesh.vertices, &mesh.faces).unwrap();
        assert!(surface.levels.len() >= 2, "the large triangle gets its own level");
        for _ in 0..2000 {
            let p = [0, 1, 2].map(|k| ((rng.next_f64() - 0.5) * 3.0 + if k == 2 { 2.0 } else { 0.0 }) as f32);
            let want = brute_force(p, &mesh);
            let got = surface.distance_sq(p);
            assert!(
                (got - want).abs() <= 1e-12 + 1e-9 * want,
                "{p:?}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn spheres_one_centimetre_apart() {
        // 9986 vertices each. The faces of a UV sphere sit inside its radius by the sagitta, which scales
        // with the radius too, so the surfaces are 1 cm apart up to about 0.1% of that (measured: 0.9996).
        // Tolerance: 0.005 cm.
        let inner = uv_sphere(1.0, [0.0, 0.0, 3.0], 128, 79);
        let outer = uv_sphere(1.01, [0.0, 0.0, 3.0], 128, 79);
        let cd = chamfer(&inner, &outer, &ChamferOptions::default()).unwrap();
        for d in [cd.a_to_b_cm, cd.b_to_a_cm, cd.cd_cm] {
            assert!((d - 1.0).abs() < 0.005, "{cd:?}");
        }
        let same = chamfer(&inner, &inner, &ChamferOptions::default()).unwrap();
        // Samples lie on the triangles; only their f32 rounding is left (measured: 3e-6 cm).
        assert!(same.cd_cm < 1e-4 && same.cd_cm >= 0.0, "{same:?}");
        // Same inputs, same seed: the same number on any pool.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let again = pool.install(|| chamfer(&inner, &outer, &ChamferOptions::default()).unwrap());
        assert_eq!(again, cd);
    }

    #[test]
    fn shifted_sphere_against_an_f64_reference() {
        // Directions are not symmetric in general; check both against brute force on the same samples.
        let a = uv_sphere(0.3, [0.0, 0.0, 2.0], 16, 8);
        let b = uv_sphere(0.25, [0.05, 0.0, 2.0], 20, 10);
        let pa = PreparedSurface::new(&a.vertices, &a.faces, 500, 1).unwrap();
        let pb = PreparedSurface::new(&b.vertices, &b.faces, 500, 2).unwrap();
        let cd = chamfer_prepared(&pa, &pb);
        let reference = |pts: &[[f32; 3]], m: &Mesh| {
            100.0 * pts.iter().map(|&p| brute_force(p, m).sqrt()).sum::<f64>() / pts.len() as f64
        };
        assert!((cd.a_to_b_cm - reference(pa.samples(), &b)).abs() < 1e-9);
        assert!((cd.b_to_a_cm - reference(pb.samples(), &a)).abs() < 1e-9);
        assert!(cd.a_to_b_cm > 0.5 && cd.b_to_a_cm > 0.5);
    }

    #[test]
    fn empty_surfaces_are_errors() {
        let flat = Mesh::new(vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], vec![[0, 1, 2]]);
        let sphere = uv_sphere(1.0, [0.0; 3], 8, 4);
        assert!(matches!(
            chamfer(&flat, &sphere, &ChamferOptions::default()),
            Err(MetricsError::EmptySurface)
        ));
        assert!(matches!(
            chamfer(&sphere, &sphere, &ChamferOptions { samples: 0, seed: 0 }),
            Err(MetricsError::Options(_))
        ));
    }
}
