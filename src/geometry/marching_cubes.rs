//! Isosurface extraction from a regular grid of f32 SDF samples (negative inside), coarse to fine, keeping
//! for every vertex its grid edge and interpolation parameter so the vertex is differentiable in the samples.
//!
//! Method: marching tetrahedra on a fixed 6-tetrahedra split of every cube (all six share the main diagonal
//! from corner (0,0,0) to (1,1,1)). We chose it over the 256-case Lorensen table because the split induces
//! the same diagonal on the face two neighbouring cubes share, so the piecewise-linear surface is watertight
//! and manifold by construction, with no ambiguous cases to resolve and no table to get wrong. A crossing
//! lies on a cube edge, a face diagonal or the cube diagonal; either way on the segment between two grid
//! points `a < b`, and every crossed segment carries exactly one vertex shared by all its triangles.
//!
//! Samples are classified inside when `s < 0`; zero counts as outside (a consistent tie-break, so a vertex
//! may sit exactly on a grid point, giving zero-area but still manifold faces). NaN counts as outside too:
//! it is read as the largest finite f32, so a crossing to a NaN sample puts the vertex at the inside end.

use rayon::prelude::*;

use super::mesh::{Mesh, lerp};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MarchingCubesError {
    #[error("the grid needs at least one cell along every axis, got {0:?}")]
    EmptyGrid([usize; 3]),
    #[error("cell size must be finite and positive, got {0}")]
    BadCellSize(f32),
    #[error("grid origin must be finite, got {0:?}")]
    BadOrigin([f32; 3]),
    #[error("the grid has {0} points; at most u32::MAX are supported")]
    TooLarge(usize),
    #[error("expected {expected} samples (one per grid point), got {got}")]
    SampleCount { expected: usize, got: usize },
    #[error("refinement factor {factor} must be at least 2 and divide every cell count {cells:?}")]
    BadFactor { factor: usize, cells: [usize; 3] },
}

/// A regular grid of `cells[0] x cells[1] x cells[2]` cubes of side `cell`; its points are numbered
/// x fastest: `i + (nx + 1) * (j + (ny + 1) * k)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    origin: [f32; 3],
    cell: f32,
    cells: [usize; 3],
}

impl Grid {
    pub fn new(origin: [f32; 3], cell: f32, cells: [usize; 3]) -> Result<Self, MarchingCubesError> {
        if cells.contains(&0) {
            return Err(MarchingCubesError::EmptyGrid(cells));
        }
        if !(cell.is_finite() && cell > 0.0) {
            return Err(MarchingCubesError::BadCellSize(cell));
        }
        if !origin.iter().all(|o| o.is_finite()) {
            return Err(MarchingCubesError::BadOrigin(origin));
        }
        let points = cells.iter().try_fold(1usize, |n, &c| n.checked_mul(c + 1));
        match points {
            Some(n) if n <= u32::MAX as usize => Ok(Self { origin, cell, cells }),
            _ => Err(MarchingCubesError::TooLarge(points.unwrap_or(usize::MAX))),
        }
    }

    /// The grid of `cells` cubes per axis covering the box `[lo, hi]` (cube side from the longest axis),
    /// grown by `margin` on every side.
    pub fn covering(
        lo: [f32; 3],
        hi: [f32; 3],
        margin: f32,
        cells: usize,
    ) -> Result<Self, MarchingCubesError> {
        let origin = lo.map(|v| v - margin);
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max) + 2.0 * margin;
        Self::new(origin, extent / cells.max(1) as f32, [cells; 3])
    }

    pub fn cells(&self) -> [usize; 3] {
        self.cells
    }
    pub fn cell_size(&self) -> f32 {
        self.cell
    }
    pub fn origin(&self) -> [f32; 3] {
        self.origin
    }

    pub fn point_dims(&self) -> [usize; 3] {
        self.cells.map(|c| c + 1)
    }
    pub fn point_count(&self) -> usize {
        self.point_dims().iter().product()
    }
    pub fn point_index(&self, [i, j, k]: [usize; 3]) -> usize {
        let [px, py, _] = self.point_dims();
        i + px * (j + py * k)
    }
    pub fn point_coords(&self, index: usize) -> [usize; 3] {
        let [px, py, _] = self.point_dims();
        [index % px, (index / px) % py, index / (px * py)]
    }
    /// Position of a grid point; the one formula both full and coarse-to-fine sampling use.
    pub fn point(&self, index: usize) -> [f32; 3] {
        let c = self.point_coords(index);
        [0, 1, 2].map(|a| self.origin[a] + self.cell * c[a] as f32)
    }

    /// Samples `sdf` at every grid point, in parallel on the caller's rayon pool.
    pub fn sample<F: Fn([f32; 3]) -> f32 + Sync>(&self, sdf: &F) -> Vec<f32> {
        (0..self.point_count())
            .into_par_iter()
            .map(|p| sdf(self.point(p)))
            .collect()
    }

    fn cell_count(&self) -> usize {
        self.cells.iter().product()
    }
    fn cell_origin(&self, cell: usize) -> [usize; 3] {
        let [nx, ny, _] = self.cells;
        [cell % nx, (cell / nx) % ny, cell / (nx * ny)]
    }
}

/// The grid segment a vertex lies on: `vertex = p_a + t (p_b - p_a)` with `t = s_a / (s_a - s_b)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeVertex {
    pub a: u32,
    pub b: u32,
    pub t: f32,
}

impl EdgeVertex {
    /// `(dt/ds_a, dt/ds_b)` of `t = s_a / (s_a - s_b)`; the vertex moves by `(p_b - p_a)` times these.
    pub fn dt_ds(s_a: f32, s_b: f32) -> (f32, f32) {
        let d = s_a - s_b;
        let d2 = d * d;
        (-s_b / d2, s_a / d2)
    }
}

/// A triangle mesh with outward faces (normals towards positive SDF) and, per vertex, its grid segment.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Isosurface {
    pub mesh: Mesh,
    pub edges: Vec<EdgeVertex>,
}

/// Result of [`extract_coarse_to_fine`]: the surface and how many SDF evaluations it took.
#[derive(Debug, Clone, PartialEq)]
pub struct CoarseToFine {
    pub surface: Isosurface,
    pub samples_evaluated: usize,
}

/// Extracts the zero set of `samples` (one per grid point, see [`Grid::point_index`]).
pub fn extract(grid: &Grid, samples: &[f32]) -> Result<Isosurface, MarchingCubesError> {
    check_samples(grid, samples)?;
    Ok(extract_cells(
        grid,
        samples,
        (0..grid.cell_count()).into_par_iter(),
    ))
}

/// Samples `sdf` on the whole grid and extracts its zero set.
pub fn extract_fn<F: Fn([f32; 3]) -> f32 + Sync>(
    grid: &Grid,
    sdf: &F,
) -> Result<Isosurface, MarchingCubesError> {
    extract(grid, &grid.sample(sdf))
}

/// Extracts the zero set of `sdf` on `fine`, evaluating it first on the grid `factor` times coarser (its
/// points are fine points) and then only inside the coarse cells that can hold surface: those whose
/// corners change sign or all lie within `lipschitz` times the coarse cell diagonal of zero. For an SDF
/// whose gradient norm is at most `lipschitz` (1 for an exact distance) the result equals [`extract_fn`]
/// on `fine`, vertex for vertex and face for face, since a skipped coarse cell has no zero in it.
pub fn extract_coarse_to_fine<F: Fn([f32; 3]) -> f32 + Sync>(
    fine: &Grid,
    factor: usize,
    lipschitz: f32,
    sdf: &F,
) -> Result<CoarseToFine, MarchingCubesError> {
    let batch = |points: &[[f32; 3]]| points.par_iter().map(|&p| sdf(p)).collect::<Vec<f32>>();
    extract_coarse_to_fine_batched(fine, factor, lipschitz, &batch)
}

/// [`extract_coarse_to_fine`] for an SDF that is cheapest evaluated on many points at once (a network):
/// `sdf` gets every point of one refinement level in one call and returns one value per point, in order.
pub fn extract_coarse_to_fine_batched<F: Fn(&[[f32; 3]]) -> Vec<f32>>(
    fine: &Grid,
    factor: usize,
    lipschitz: f32,
    sdf: &F,
) -> Result<CoarseToFine, MarchingCubesError> {
    let cells = fine.cells;
    if factor < 2 || cells.iter().any(|c| c % factor != 0) {
        return Err(MarchingCubesError::BadFactor { factor, cells });
    }
    let coarse = Grid::new(fine.origin, fine.cell * factor as f32, cells.map(|c| c / factor))?;
    let to_fine =
        |coarse_point: usize| fine.point_index(coarse.point_coords(coarse_point).map(|c| c * factor));
    let mut samples = vec![f32::INFINITY; fine.point_count()];
    let coarse_points: Vec<usize> = (0..coarse.point_count()).map(to_fine).collect();
    evaluate_into(fine, &coarse_points, sdf, &mut samples);

    // Slack for f32 rounding in the SDF and in the grid positions.
    let band = lipschitz * coarse.cell * 3f32.sqrt() * 1.001;
    let active: Vec<usize> = (0..coarse.cell_count())
        .into_par_iter()
        .filter(|&c| {
            let corners =
                cube_corners(&coarse, coarse.cell_origin(c)).map(|p| clean(samples[to_fine(p as usize)]));
            let inside = corners.iter().filter(|&&s| s < 0.0).count();
            (inside > 0 && inside < 8) || corners.iter().all(|s| s.abs() <= band)
        })
        .collect();

    let (fine_points, fine_cells) = refine_blocks(fine, &coarse, factor, &active);
    evaluate_into(fine, &fine_points, sdf, &mut samples);
    let surface = extract_cells(fine, &samples, fine_cells.into_par_iter());
    Ok(CoarseToFine {
        surface,
        samples_evaluated: coarse_points.len() + fine_points.len(),
    })
}

/// The fine points not yet sampled and the fine cells (sorted, so faces come in the full grid's order)
/// inside the `active` coarse cells.
fn refine_blocks(fine: &Grid, coarse: &Grid, factor: usize, active: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let mut needed = vec![false; fine.point_count()];
    let mut cells = Vec::with_capacity(active.len() * factor.pow(3));
    let [nx, ny, _] = fine.cells;
    for &c in active {
        let base = coarse.cell_origin(c).map(|v| v * factor);
        for k in 0..=factor {
            for j in 0..=factor {
                for i in 0..=factor {
                    let (x, y, z) = (base[0] + i, base[1] + j, base[2] + k);
                    needed[fine.point_index([x, y, z])] = true;
                    if i < factor && j < factor && k < factor {
                        cells.push(x + nx * (y + ny * z));
                    }
                }
            }
        }
    }
    let is_coarse = |p: usize| fine.point_coords(p).iter().all(|c| c % factor == 0);
    let points = (0..needed.len())
        .filter(|&p| needed[p] && !is_coarse(p))
        .collect();
    cells.sort_unstable();
    (points, cells)
}

/// Writes `sdf` at `points` into `samples`; a value the batch left out reads as NaN (outside).
fn evaluate_into<F: Fn(&[[f32; 3]]) -> Vec<f32>>(
    grid: &Grid,
    points: &[usize],
    sdf: &F,
    samples: &mut [f32],
) {
    let positions: Vec<[f32; 3]> = points.par_iter().map(|&p| grid.point(p)).collect();
    let mut values = sdf(&positions).into_iter();
    for &p in points {
        samples[p] = values.next().unwrap_or(f32::NAN);
    }
}

fn check_samples(grid: &Grid, samples: &[f32]) -> Result<(), MarchingCubesError> {
    let expected = grid.point_count();
    if samples.len() != expected {
        return Err(MarchingCubesError::SampleCount {
            expected,
            got: samples.len(),
        });
    }
    Ok(())
}

/// NaN reads as outside (the largest finite value); infinities are clamped so `t` stays finite.
fn clean(s: f32) -> f32 {
    if s.is_nan() {
        f32::MAX
    } else {
        s.clamp(-f32::MAX, f32::MAX)
    }
}

/// The six tetrahedra of a cube, as corner numbers (bit 0 = +x, bit 1 = +y, bit 2 = +z), each walking
/// 0 -> one axis -> two axes -> 7 and ordered to have positive volume.
const TETS: [[usize; 4]; 6] = [
    [0, 1, 3, 7],
    [0, 1, 7, 5],
    [0, 2, 7, 3],
    [0, 2, 6, 7],
    [0, 4, 5, 7],
    [0, 4, 7, 6],
];

fn cube_corners(grid: &Grid, [i, j, k]: [usize; 3]) -> [u32; 8] {
    std::array::from_fn(|c| grid.point_index([i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1)]) as u32)
}

/// Key of the segment between grid points `a` and `b`, order-independent.
fn edge_key(a: u32, b: u32) -> u64 {
    ((a.min(b) as u64) << 32) | a.max(b) as u64
}

/// Triangles of the given cells as triples of segment keys, in cell order; then one vertex per key.
fn extract_cells<I>(grid: &Grid, samples: &[f32], cells: I) -> Isosurface
where
    I: IndexedParallelIterator<Item = usize>,
{
    let chunks: Vec<Vec<[u64; 3]>> = cells
        .fold_chunks(2048, Vec::new, |mut out, c| {
            cell_triangles(grid, samples, grid.cell_origin(c), &mut out);
            out
        })
        .collect();
    let triangles = chunks.concat();
    let mut keys: Vec<u64> = triangles.iter().flatten().copied().collect();
    keys.par_sort_unstable();
    keys.dedup();
    let id = |k: &u64| keys.binary_search(k).map_or(0, |i| i as u32);
    let faces = triangles.par_iter().map(|t| t.each_ref().map(id)).collect();
    let (vertices, edges) = keys.par_iter().map(|&k| edge_vertex(grid, samples, k)).unzip();
    Isosurface {
        mesh: Mesh::new(vertices, faces),
        edges,
    }
}

fn edge_vertex(grid: &Grid, samples: &[f32], key: u64) -> ([f32; 3], EdgeVertex) {
    let (a, b) = ((key >> 32) as u32, key as u32);
    let (sa, sb) = (clean(samples[a as usize]), clean(samples[b as usize]));
    // One sample is negative and the other is not, so the denominator is nonzero (possibly infinite).
    let t = (sa / (sa - sb)).clamp(0.0, 1.0);
    let v = lerp(grid.point(a as usize), grid.point(b as usize), t);
    (v, EdgeVertex { a, b, t })
}

fn cell_triangles(grid: &Grid, samples: &[f32], origin: [usize; 3], out: &mut Vec<[u64; 3]>) {
    let corners = cube_corners(grid, origin);
    let inside = corners.map(|p| clean(samples[p as usize]) < 0.0);
    if inside.iter().all(|&x| x) || !inside.iter().any(|&x| x) {
        return;
    }
    for tet in TETS {
        tet_triangles(tet.map(|c| corners[c]), tet.map(|c| inside[c]), out);
    }
}

/// Triangles of one positively oriented tetrahedron, facing from its inside corners to its outside ones.
fn tet_triangles(g: [u32; 4], inside: [bool; 4], out: &mut Vec<[u64; 3]>) {
    let count = inside.iter().filter(|&&x| x).count();
    if count == 0 || count == 4 {
        return;
    }
    // Order the corners as an even permutation (i, j, k, l): the inside ones first, or for three inside
    // the outside one first. Even permutations keep the tetrahedron's orientation, which fixes the
    // winding below (checked on the unit tetrahedron in the tests).
    let lone_outside = count == 3;
    let mut p: [usize; 4] = [0, 1, 2, 3];
    p.sort_by_key(|&c| inside[c] == lone_outside);
    if !is_even(p) {
        p.swap(2, 3);
    }
    let e = |x: usize, y: usize| edge_key(g[p[x]], g[p[y]]);
    match count {
        1 => out.push([e(0, 1), e(0, 2), e(0, 3)]),
        3 => out.push([e(0, 1), e(0, 3), e(0, 2)]),
        _ => {
            out.push([e(0, 2), e(0, 3), e(1, 3)]);
            out.push([e(0, 2), e(1, 3), e(1, 2)]);
        }
    }
}

fn is_even(p: [usize; 4]) -> bool {
    let inversions = (0..4)
        .flat_map(|i| (i + 1..4).map(move |j| (i, j)))
        .filter(|&(i, j)| p[i] > p[j])
        .count();
    inversions % 2 == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::{cross, dot, sub};

    fn sphere(r: f32) -> impl Fn([f32; 3]) -> f32 + Sync {
        move |p: [f32; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - r
    }

    fn torus(big: f32, small: f32) -> impl Fn([f32; 3]) -> f32 + Sync {
        move |p: [f32; 3]| {
            let q = (p[0] * p[0] + p[1] * p[1]).sqrt() - big;
            (q * q + p[2] * p[2]).sqrt() - small
        }
    }

    /// The cube [-1, 1]^3 in `n` cells a side.
    fn unit_grid(n: usize) -> Grid {
        Grid::new([-1.0; 3], 2.0 / n as f32, [n; 3]).unwrap()
    }

    /// Signed enclosed volume by the divergence theorem, in f64.
    fn volume(m: &Mesh) -> f64 {
        let v = |i: u32| m.vertices[i as usize].map(f64::from);
        m.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(v);
                let bxc = [
                    b[1] * c[2] - b[2] * c[1],
                    b[2] * c[0] - b[0] * c[2],
                    b[0] * c[1] - b[1] * c[0],
                ];
                (a[0] * bxc[0] + a[1] * bxc[1] + a[2] * bxc[2]) / 6.0
            })
            .sum()
    }

    fn assert_closed_manifold(m: &Mesh) {
        m.check_manifold().unwrap();
        assert!(m.edge_face_counts().values().all(|&c| c == 2));
    }

    #[test]
    fn tets_are_positive_and_tile_the_cube() {
        let corner = |c: usize| [c & 1, (c >> 1) & 1, (c >> 2) & 1].map(|v| v as f32);
        let mut total = 0.0;
        for t in TETS {
            let [a, b, c, d] = t.map(corner);
            let det = dot(cross(sub(b, a), sub(c, a)), sub(d, a));
            assert!(det > 0.0, "{t:?} has volume {det}");
            total += det / 6.0;
        }
        assert!((total - 1.0).abs() < 1e-6);
    }

    #[test]
    fn lone_inside_corner_faces_away_from_it() {
        // Corner 0 of the unit tetrahedron inside: the triangle's normal must point away from it, +(1,1,1).
        let mut out = Vec::new();
        tet_triangles([0, 1, 2, 3], [true, false, false, false], &mut out);
        assert_eq!(out, vec![[edge_key(0, 1), edge_key(0, 2), edge_key(0, 3)]]);
        let mut out3 = Vec::new();
        tet_triangles([0, 1, 2, 3], [false, true, true, true], &mut out3);
        assert_eq!(out3, vec![[edge_key(0, 1), edge_key(0, 3), edge_key(0, 2)]]);
    }

    #[test]
    fn sphere_is_closed_round_and_outward() {
        let (n, r) = (64, 0.7f32);
        let grid = unit_grid(n);
        let s = extract_fn(&grid, &sphere(r)).unwrap();
        let m = &s.mesh;
        assert_closed_manifold(m);
        assert_eq!(m.euler_characteristic(), 2);
        assert_eq!(m.component_count(), 1);
        // On a segment of length L <= sqrt(3) h the chord of the convex |x| - r lies above it, so a
        // vertex is never outside r; it is inside by at most L^2 / (8 (r - L)) (curvature of |x| is
        // at most 1 / |x|), plus f32 rounding.
        let h = grid.cell_size() as f64;
        let l = 3f64.sqrt() * h;
        let inner = l * l / (8.0 * (r as f64 - l));
        let radii: Vec<f64> = m
            .vertices
            .iter()
            .map(|v| v.map(f64::from))
            .map(|v| dot3(v, v).sqrt())
            .collect();
        let worst_in = radii.iter().map(|&q| r as f64 - q).fold(f64::MIN, f64::max);
        let worst_out = radii.iter().map(|&q| q - r as f64).fold(f64::MIN, f64::max);
        eprintln!(
            "sphere n={n}: {} vertices, inside by <= {worst_in:.2e} (bound {inner:.2e}), outside by <= {worst_out:.2e}",
            radii.len()
        );
        assert!(worst_in <= inner + 1e-6);
        assert!(worst_out <= 1e-6);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * (r as f64).powi(3);
        let vol = volume(m);
        eprintln!(
            "sphere volume {vol:.6} vs {exact:.6}: rel error {:.3e}",
            (vol - exact) / exact
        );
        assert!(vol > 0.0, "outward faces give positive volume");
        assert!(((vol - exact) / exact).abs() < 0.01);
    }

    fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    #[test]
    fn torus_has_euler_characteristic_zero() {
        let s = extract_fn(&unit_grid(48), &torus(0.6, 0.25)).unwrap();
        assert_closed_manifold(&s.mesh);
        assert_eq!(s.mesh.euler_characteristic(), 0);
        assert_eq!(s.mesh.component_count(), 1);
        let exact = 2.0 * std::f64::consts::PI.powi(2) * 0.6 * 0.25f64.powi(2);
        let vol = volume(&s.mesh);
        assert!(((vol - exact) / exact).abs() < 0.02, "{vol} vs {exact}");
    }

    #[test]
    fn vertices_lie_on_their_recorded_edges() {
        let grid = unit_grid(24);
        let samples = grid.sample(&torus(0.6, 0.25));
        let s = extract(&grid, &samples).unwrap();
        assert_eq!(s.edges.len(), s.mesh.vertices.len());
        for (v, e) in s.mesh.vertices.iter().zip(&s.edges) {
            assert!(e.a < e.b && (0.0..=1.0).contains(&e.t));
            let (sa, sb) = (samples[e.a as usize], samples[e.b as usize]);
            assert!((sa < 0.0) != (sb < 0.0), "edge must cross the surface");
            assert_eq!(e.t, sa / (sa - sb));
            let (pa, pb) = (grid.point(e.a as usize), grid.point(e.b as usize));
            assert_eq!(*v, lerp(pa, pb, e.t));
            // The segment is a cube edge, face diagonal or cube diagonal.
            let d = grid
                .point_coords(e.b as usize)
                .iter()
                .zip(grid.point_coords(e.a as usize))
                .map(|(b, a)| b.abs_diff(a))
                .collect::<Vec<_>>();
            assert!(d.iter().all(|&x| x <= 1));
        }
    }

    #[test]
    fn dt_ds_matches_finite_differences() {
        let (sa, sb) = (-0.3f32, 0.5f32);
        let (da, db) = EdgeVertex::dt_ds(sa, sb);
        let t = |a: f64, b: f64| a / (a - b);
        let h = 1e-6;
        let fa = (t(sa as f64 + h, sb as f64) - t(sa as f64 - h, sb as f64)) / (2.0 * h);
        let fb = (t(sa as f64, sb as f64 + h) - t(sa as f64, sb as f64 - h)) / (2.0 * h);
        assert!(
            (da as f64 - fa).abs() < 1e-4 && (db as f64 - fb).abs() < 1e-4,
            "{da} {fa} {db} {fb}"
        );
        assert!((da as f64 - (-0.5 / 0.64)).abs() < 1e-6);
    }

    #[test]
    fn plane_gives_open_sheet_of_the_box_area_facing_up() {
        let grid = unit_grid(16);
        let s = extract_fn(&grid, &|p: [f32; 3]| p[2] - 0.1234).unwrap();
        let m = &s.mesh;
        m.check_manifold().unwrap();
        assert_eq!(m.boundary_loops().unwrap().len(), 1);
        assert_eq!(m.euler_characteristic(), 1, "a disc");
        assert!((m.area() - 4.0).abs() < 1e-4, "area {}", m.area());
        for n in m.face_area_normals() {
            assert!(n[2] > 0.0 && n[0].abs() < 1e-5 && n[1].abs() < 1e-5, "{n:?}");
        }
        assert!(m.vertices.iter().all(|v| (v[2] - 0.1234).abs() < 1e-6));
    }

    #[test]
    fn all_outside_or_all_inside_gives_empty_mesh() {
        let grid = unit_grid(4);
        let s = extract(&grid, &vec![1.0; grid.point_count()]).unwrap();
        assert!(s.mesh.vertices.is_empty() && s.mesh.faces.is_empty() && s.edges.is_empty());
        let s = extract(&grid, &vec![-1.0; grid.point_count()]).unwrap();
        assert!(s.mesh.faces.is_empty());
    }

    #[test]
    fn nan_and_infinite_samples_count_as_outside() {
        let grid = unit_grid(8);
        let mut samples = grid.sample(&sphere(0.6));
        let nans = [grid.point_index([4, 4, 1]), grid.point_index([4, 4, 4])];
        for &p in &nans {
            samples[p] = f32::NAN;
        }
        samples[grid.point_index([1, 4, 4])] = f32::NEG_INFINITY;
        samples[grid.point_index([7, 4, 4])] = f32::INFINITY;
        let s = extract(&grid, &samples).unwrap();
        assert!(s.mesh.vertices.iter().flatten().all(|c| c.is_finite()));
        assert!(s.edges.iter().all(|e| (0.0..=1.0).contains(&e.t)));
        // The NaN at the centre is an outside bubble: a second closed component.
        s.mesh.check_manifold().unwrap();
        assert_eq!(s.mesh.component_count(), 2);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert_eq!(
            Grid::new([0.0; 3], 1.0, [0, 2, 2]),
            Err(MarchingCubesError::EmptyGrid([0, 2, 2]))
        );
        assert!(Grid::new([0.0; 3], f32::NAN, [2; 3]).is_err());
        assert!(Grid::new([0.0; 3], 1.0, [5000; 3]).is_err());
        let grid = unit_grid(4);
        assert_eq!(
            extract(&grid, &[0.0; 3]),
            Err(MarchingCubesError::SampleCount {
                expected: 125,
                got: 3
            })
        );
        assert!(extract_coarse_to_fine(&grid, 3, 1.0, &sphere(0.5)).is_err());
    }

    fn assert_coarse_to_fine_matches(sdf: &(impl Fn([f32; 3]) -> f32 + Sync), name: &str) {
        let fine = unit_grid(128);
        let full = extract_fn(&fine, sdf).unwrap();
        let c2f = extract_coarse_to_fine(&fine, 2, 1.0, sdf).unwrap();
        eprintln!(
            "{name}: {} vertices; coarse-to-fine evaluated {} samples, full {}",
            full.mesh.vertices.len(),
            c2f.samples_evaluated,
            fine.point_count()
        );
        assert!(!full.mesh.faces.is_empty());
        assert_eq!(c2f.surface, full);
        assert!(c2f.samples_evaluated * 4 < fine.point_count());
    }

    #[test]
    fn coarse_to_fine_equals_full_on_sphere() {
        assert_coarse_to_fine_matches(&sphere(0.7), "sphere");
    }

    #[test]
    fn coarse_to_fine_equals_full_on_torus() {
        assert_coarse_to_fine_matches(&torus(0.6, 0.25), "torus");
    }
}
