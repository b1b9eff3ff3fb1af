//! Non-rigid ICP (Amberg et al. 2007, "Optimal Step Nonrigid ICP"): one affine map per source vertex fitted
//! to a target surface under a falling stiffness schedule, with the source's boundary held at given positions.
//!
//! For each stiffness α, each iteration matches every interior source vertex to a target point `p_i` with
//! normal `n_i` and then solves exactly for the affines `X_i` (4x3, acting on homogeneous positions `v_i`)
//! that minimise
//!
//! `Σ_i (x_i − p_i)ᵀ W_i (x_i − p_i) + α s κ Σ_(i,j) |G (X_i − X_j)|² + β Σ_fixed |x_i − f_i|²`,
//!
//! `x_i = v_iᵀ X_i`, `W_i = n_i n_iᵀ + η (I − n_i n_iᵀ)` (η = 0 point to plane, 1 point to point),
//! `G = diag(1, 1, 1, γ)`. Positions are centred on the source's centroid and divided by its RMS radius,
//! and `κ = 1 / h²` with `h` the mean source edge length in those units: the edge sum is a discrete
//! Dirichlet energy, which does not grow with subdivision while the data sum does, so `α s` is a squared
//! smoothing length in RMS radii, about the same for any garment size and density (`s` = `stiffness_scale`). `β =
//! fixed_weight · κ`. Matches are the nearest target point, kept only if it is usable, within
//! `max_distance` and its normal is compatible (cos ≥ `min_normal_cos`); boundary vertices get no data
//! term and follow stiffness and `fixed`.
//!
//! Solver: the normal equations are sparse SPD in 12V unknowns; a vertex's diagonal block is a row scaling
//! plus `v vᵀ ⊗ M` (M = W + β I, 3x3), the off-diagonal blocks the diagonal `−ακs G²` per edge. Our own
//! conjugate gradients in f64, matrix-free, preconditioned by the exact inverse of each diagonal block
//! (closed form) and warm-started from the previous affines, solve them to `solver_tolerance`. Chosen by
//! measurement on the 12,320-vertex benchmark tube (release, a busy 2-core machine): the whole registration
//! takes 19 solves and about 2,100 CG steps, 6.5 s on 2 threads (the first, cold solve 489 steps, about
//! 1.2 s; warm ones 0-330). faer 0.24.4's sparse Cholesky (`std`, `sparse-linalg`, no `rayon`) took
//! 0.17 s symbolic once, then 0.66-0.88 s per numeric factorisation plus 0.14-0.26 s per solve on one
//! thread, for the smaller point-to-point system (4V unknowns, three right-hand sides; point to plane couples
//! the coordinates and triples the dimension): 19 of those would be 15-20 s, and faer with the crates it
//! pulls in (nano-gemm, private-gemm-x86, syn 1) took about 790 s of compile time on that machine.

use std::time::Instant;

use nalgebra::Matrix3;
use rayon::prelude::*;

use super::laplacian::neighbours;
use super::mesh::{dot, norm, normalize, sub, vertex_normals};
use super::sums::ordered_sum;
use super::{Mesh, MeshError, PointGrid};

/// Points of the surface to register onto, with outward normals and whether each may be matched (only
/// surface the views could see is a target). A vertex whose nearest point is unusable gets no data term:
/// searching the usable points only would pull vertices over hidden surface across to the nearest seen one.
#[derive(Debug, Clone, Default)]
pub struct Target {
    pub points: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub usable: Vec<bool>,
}

impl Target {
    /// A mesh's vertices with their area-weighted normals, all usable.
    /// Every vertex with its normal, usable unless its normal is zero (its faces cancel).
    pub fn from_mesh(mesh: &Mesh) -> Self {
        let normals = mesh.vertex_normals();
        Self {
            points: mesh.vertices.clone(),
            usable: normals.iter().map(|n| norm(*n) > 0.0).collect(),
            normals,
        }
    }
}

/// How a registration runs.
#[derive(Debug, Clone, PartialEq)]
pub struct NricpOptions {
    /// Stiffness α per step, from stiff (nearly one global affine) to loose.
    pub stiffness: Vec<f64>,
    /// Multiplies every α: `α · stiffness_scale` is the squared smoothing length in source RMS radii.
    pub stiffness_scale: f64,
    /// Match-and-solve iterations per stiffness at most.
    pub iterations_per_step: usize,
    /// A step ends early once no vertex moved more than this in an iteration, metres.
    pub converged_movement: f32,
    /// Matches whose target normal makes a cosine below this with the vertex normal are dropped.
    pub min_normal_cos: f32,
    /// Matches farther than this are dropped, metres.
    pub max_distance: f32,
    /// η: weight of a vertex's offset from its match along the target's tangent plane, against the offset
    /// along its normal. 0 is point to plane (vertices slide freely along the surface, held only by
    /// stiffness and `fixed`), 1 point to point (snapped towards the samples).
    pub tangential_weight: f32,
    /// Weight holding `fixed` vertices, in units of one edge's stiffness at α = 1.
    pub fixed_weight: f64,
    /// γ: weight of the affines' translation part in the stiffness, against their linear part.
    pub translation_weight: f64,
    /// Each linear solve stops when its residual, measured through the block-Jacobi preconditioner
    /// (`√(rᵀ P r)`, which weighs every vertex by its own stiffness and holding weight), falls below this
    /// fraction of the right-hand side's (`√(bᵀ P b)`).
    pub solver_tolerance: f64,
    pub max_solver_iterations: usize,
}

impl Default for NricpOptions {
    fn default() -> Self {
        Self {
            // REC-MV's schedule (registration, notes section 9), scaled so that it runs from one global
            // affine (smoothing over 0.7 RMS radii) to about 3% of the radius, a centimetre on a garment.
            stiffness: vec![50.0, 20.0, 5.0, 2.0, 0.8, 0.5, 0.35, 0.2, 0.1],
            stiffness_scale: 0.01,
            iterations_per_step: 3,
            converged_movement: 1e-4,
            min_normal_cos: 0.3,
            max_distance: 0.1,
            tangential_weight: 0.0,
            fixed_weight: 1e3,
            translation_weight: 1.0,
            solver_tolerance: 1e-8,
            max_solver_iterations: 4000,
        }
    }
}

/// The fitted source and how each iteration went.
#[derive(Debug, Clone)]
pub struct Registered {
    pub vertices: Vec<[f32; 3]>,
    pub iterations: Vec<Iteration>,
}

/// One match-and-solve iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iteration {
    /// Index into the stiffness schedule.
    pub step: usize,
    pub stiffness: f64,
    /// Source vertices with a data term this iteration.
    pub matches: usize,
    /// Mean data residual `√((x − p)ᵀ W (x − p))` of the matched vertices after the solve, metres: the
    /// distance to the match's tangent plane (point to plane) or to the match (point to point).
    pub mean_distance: f64,
    /// Largest vertex movement in this iteration, metres.
    pub max_movement: f64,
    pub solver_iterations: usize,
    pub solver_converged: bool,
    pub seconds: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NricpError {
    #[error("the source mesh has no faces")]
    EmptySource,
    #[error("source mesh: {0}")]
    Source(#[from] MeshError),
    #[error("the target has no points")]
    EmptyTarget,
    #[error("the target has {points} points but {normals} normals and {usable} usable flags")]
    TargetLengths {
        points: usize,
        normals: usize,
        usable: usize,
    },
    #[error("no target point is marked usable")]
    NoUsablePoints,
    #[error("{what} {index} is not finite")]
    NonFinite { what: &'static str, index: usize },
    #[error("target normal {index} has zero length")]
    ZeroNormal { index: usize },
    #[error("fixed vertex {vertex} does not exist: the source has {count} vertices")]
    FixedOutOfRange { vertex: u32, count: usize },
    #[error("option {name} = {value} is invalid: {why}")]
    InvalidOption {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
}

/// Registers `source` onto `target`, holding each `fixed` vertex at its position.
pub fn register(
    source: &Mesh,
    target: &Target,
    fixed: &[(u32, [f32; 3])],
    options: &NricpOptions,
) -> Result<Registered, NricpError> {
    check_source(source)?;
    check_target(target)?;
    check_fixed(fixed, source.vertices.len())?;
    check_options(options)?;
    let problem = Problem::new(source, fixed, options);
    let matcher = Matcher::new(target, options);
    let mut x = vec![IDENTITY; source.vertices.len()];
    let mut positions = source.vertices.clone();
    let mut iterations = Vec::new();
    for (step, &alpha) in options.stiffness.iter().enumerate() {
        for _ in 0..options.iterations_per_step {
            let (next, it) = problem.iterate(&matcher, &positions, &mut x, step, alpha);
            positions = next;
            iterations.push(it);
            if it.max_movement <= options.converged_movement as f64 {
                break;
            }
        }
    }
    Ok(Registered {
        vertices: positions,
        iterations,
    })
}

fn finite(points: &[[f32; 3]], what: &'static str) -> Result<(), NricpError> {
    match points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        Some(index) => Err(NricpError::NonFinite { what, index }),
        None => Ok(()),
    }
}

fn check_source(source: &Mesh) -> Result<(), NricpError> {
    if source.faces.is_empty() {
        return Err(NricpError::EmptySource);
    }
    source.validate_indices()?;
    finite(&source.vertices, "source vertex")
}

fn check_target(target: &Target) -> Result<(), NricpError> {
    let (points, normals, usable) = (target.points.len(), target.normals.len(), target.usable.len());
    if points == 0 {
        return Err(NricpError::EmptyTarget);
    }
    if normals != points || usable != points {
        return Err(NricpError::TargetLengths {
            points,
            normals,
            usable,
        });
    }
    finite(&target.points, "target point")?;
    finite(&target.normals, "target normal")?;
    // A degenerate vertex of a marching-cubes surface (its faces cancel) has no normal; unusable, it is
    // never matched, so only usable points need one.
    let unusable_or_oriented = |(n, u): (&[f32; 3], &bool)| !*u || norm(*n) > 0.0;
    if let Some(index) = target
        .normals
        .iter()
        .zip(&target.usable)
        .position(|p| !unusable_or_oriented(p))
    {
        return Err(NricpError::ZeroNormal { index });
    }
    if !target.usable.iter().any(|&u| u) {
        return Err(NricpError::NoUsablePoints);
    }
    Ok(())
}

fn check_fixed(fixed: &[(u32, [f32; 3])], count: usize) -> Result<(), NricpError> {
    if let Some(&(vertex, _)) = fixed.iter().find(|(v, _)| *v as usize >= count) {
        return Err(NricpError::FixedOutOfRange { vertex, count });
    }
    let positions: Vec<[f32; 3]> = fixed.iter().map(|f| f.1).collect();
    finite(&positions, "fixed position")
}

fn check_options(o: &NricpOptions) -> Result<(), NricpError> {
    let bad = |name, value: f64, why| Err(NricpError::InvalidOption { name, value, why });
    if o.stiffness.is_empty() {
        return bad("stiffness", 0.0, "the schedule needs at least one step");
    }
    if let Some(&a) = o.stiffness.iter().find(|a| !(a.is_finite() && **a > 0.0)) {
        return bad("stiffness", a, "every step must be positive and finite");
    }
    let positive = [
        ("max_distance", o.max_distance as f64),
        ("stiffness_scale", o.stiffness_scale),
        ("fixed_weight", o.fixed_weight),
        ("translation_weight", o.translation_weight),
        ("solver_tolerance", o.solver_tolerance),
    ];
    if let Some(&(name, v)) = positive
        .iter()
        .find(|(_, v)| v.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater))
    {
        return bad(name, v, "must be positive");
    }
    if !(0.0..=1.0).contains(&o.tangential_weight) {
        return bad(
            "tangential_weight",
            o.tangential_weight as f64,
            "must be in [0, 1]",
        );
    }
    if o.min_normal_cos.is_nan() || o.min_normal_cos.abs() > 1.0 {
        return bad("min_normal_cos", o.min_normal_cos as f64, "must be in [-1, 1]");
    }
    let counts = [
        ("iterations_per_step", o.iterations_per_step),
        ("max_solver_iterations", o.max_solver_iterations),
    ];
    if let Some(&(name, _)) = counts.iter().find(|(_, c)| *c == 0) {
        return bad(name, 0.0, "must be at least 1");
    }
    Ok(())
}

/// Row-major 4x3 affine `X_i` (rows x, y, z, 1), applied as `v_iᵀ X_i`.
type Affine = [f64; 12];
const IDENTITY: Affine = [1., 0., 0., 0., 1., 0., 0., 0., 1., 0., 0., 0.];

/// Tikhonov pull towards the previous affines: negligible, but keeps the system definite when a piece of
/// the mesh has neither matches nor fixed vertices.
const REGULARIZATION: f64 = 1e-8;

/// The source in the normalised frame, with everything that does not change between iterations.
struct Problem<'a> {
    faces: &'a [[u32; 3]],
    nbrs: Vec<Vec<u32>>,
    /// Homogeneous normalised source positions.
    homog: Vec<[f64; 4]>,
    centre: [f64; 3],
    radius: f64,
    kappa: f64,
    interior: Vec<bool>,
    /// Normalised held position per vertex.
    fixed: Vec<Option<[f64; 3]>>,
    options: &'a NricpOptions,
}

impl<'a> Problem<'a> {
    fn new(source: &'a Mesh, fixed: &[(u32, [f32; 3])], options: &'a NricpOptions) -> Self {
        let (centre, radius) = centre_and_radius(&source.vertices);
        let mut problem = Self {
            faces: &source.faces,
            nbrs: neighbours(source),
            homog: Vec::new(),
            centre,
            radius,
            kappa: 1.0,
            interior: interior_vertices(source),
            fixed: vec![None; source.vertices.len()],
            options,
        };
        problem.homog = source
            .vertices
            .iter()
            .map(|&p| problem.local(p))
            .map(|p| [p[0], p[1], p[2], 1.0])
            .collect();
        for &(v, p) in fixed {
            problem.fixed[v as usize] = Some(problem.local(p));
        }
        problem.kappa = edge_density(&problem.nbrs, &problem.homog);
        problem
    }

    /// One match-and-solve at stiffness `alpha`: returns the new positions and the iteration's report.
    fn iterate(
        &self,
        matcher: &Matcher,
        positions: &[[f32; 3]],
        x: &mut [Affine],
        step: usize,
        alpha: f64,
    ) -> (Vec<[f32; 3]>, Iteration) {
        let start = Instant::now();
        let normals = vertex_normals(positions, self.faces);
        let matches: Vec<Option<Match>> = positions
            .par_iter()
            .zip(&normals)
            .zip(&self.interior)
            .map(|((p, n), &inside)| if inside { matcher.find(*p, *n) } else { None })
            .collect();
        let system = self.assemble(&matches, x, alpha);
        let (solver_iterations, solver_converged) = solve_pcg(&system, &self.nbrs, x, self.options);
        let next = self.deformed(x);
        let max_movement = next
            .par_iter()
            .zip(positions)
            .map(|(a, b)| norm(sub(*a, *b)) as f64)
            .reduce(|| 0.0, f64::max);
        let (count, mean_distance) = mean_residual(&next, &matches, self.options.tangential_weight);
        let it = Iteration {
            step,
            stiffness: alpha,
            matches: count,
            mean_distance,
            max_movement,
            solver_iterations,
            solver_converged,
            seconds: start.elapsed().as_secs_f64(),
        };
        (next, it)
    }

    fn local(&self, p: [f32; 3]) -> [f64; 3] {
        [0, 1, 2].map(|k| (p[k] as f64 - self.centre[k]) / self.radius)
    }

    fn deformed(&self, x: &[Affine]) -> Vec<[f32; 3]> {
        self.homog
            .par_iter()
            .zip(x)
            .map(|(v, xi)| {
                let q = apply_affine(xi, v);
                [0, 1, 2].map(|k| (self.centre[k] + self.radius * q[k]) as f32)
            })
            .collect()
    }

    /// The normal equations' diagonal blocks and right-hand sides for these matches.
    fn assemble(&self, matches: &[Option<Match>], x: &[Affine], alpha: f64) -> System {
        let edge = alpha * self.options.stiffness_scale * self.kappa;
        let beta = self.options.fixed_weight * self.kappa;
        let eta = self.options.tangential_weight as f64;
        let g2 = [1.0, 1.0, 1.0, self.options.translation_weight.powi(2)];
        let blocks: Vec<(Block, Affine)> = (0..self.homog.len())
            .into_par_iter()
            .map(|i| {
                let v = self.homog[i];
                let deg = self.nbrs[i].len() as f64;
                let rows = g2.map(|g| edge * deg * g + REGULARIZATION);
                let mut m = [0.0; 9];
                let mut target = [0.0; 3];
                if let Some(mt) = matches[i] {
                    let (w, p) = (mt.weight(eta), self.local(mt.point));
                    (0..9).for_each(|k| m[k] += w[k]);
                    (0..3).for_each(|c| target[c] += (0..3).map(|d| w[c * 3 + d] * p[d]).sum::<f64>());
                }
                if let Some(f) = self.fixed[i] {
                    (0..3).for_each(|c| m[c * 4] += beta);
                    (0..3).for_each(|c| target[c] += beta * f[c]);
                }
                let rhs = std::array::from_fn(|k| v[k / 3] * target[k % 3] + REGULARIZATION * x[i][k]);
                (Block::new(rows, v, m), rhs)
            })
            .collect();
        let (blocks, rhs) = blocks.into_iter().unzip();
        System {
            blocks,
            rhs,
            edge,
            g2,
        }
    }
}

/// A vertex's match: the target point and its unit normal.
#[derive(Debug, Clone, Copy)]
struct Match {
    point: [f32; 3],
    normal: [f32; 3],
}

impl Match {
    /// `W = n nᵀ + η (I − n nᵀ)`, row-major.
    fn weight(&self, eta: f64) -> [f64; 9] {
        let n = to64(self.normal);
        std::array::from_fn(|k| {
            let (a, b) = (k / 3, k % 3);
            let id = if a == b { 1.0 } else { 0.0 };
            n[a] * n[b] + eta * (id - n[a] * n[b])
        })
    }

    fn residual(&self, x: [f32; 3], eta: f32) -> f64 {
        let off = sub(x, self.point);
        let along = dot(off, self.normal);
        let across = dot(off, off) - along * along;
        ((along * along + eta * across.max(0.0)) as f64).sqrt()
    }
}

/// How many vertices are matched, and their mean residual after the solve.
fn mean_residual(positions: &[[f32; 3]], matches: &[Option<Match>], eta: f32) -> (usize, f64) {
    let (count, total) = ordered_sum(
        positions.len(),
        (0usize, 0.0),
        |r| {
            positions[r.clone()]
                .iter()
                .zip(&matches[r])
                .filter_map(|(p, m)| m.map(|m| m.residual(*p, eta)))
                .fold((0usize, 0.0), |(c, s), d| (c + 1, s + d))
        },
        |a, b| (a.0 + b.0, a.1 + b.1),
    );
    (count, if count > 0 { total / count as f64 } else { 0.0 })
}

/// The centroid and RMS distance to it: the frame the solve works in.
fn centre_and_radius(points: &[[f32; 3]]) -> ([f64; 3], f64) {
    let n = points.len().max(1) as f64;
    let mut centre = [0.0f64; 3];
    for p in points {
        (0..3).for_each(|k| centre[k] += p[k] as f64 / n);
    }
    let sq: f64 = points.iter().map(|p| dist2(to64(*p), centre)).sum();
    (centre, (sq / n).sqrt().max(1e-9))
}

/// False on the mesh's boundary: those vertices get no data term.
fn interior_vertices(mesh: &Mesh) -> Vec<bool> {
    let mut interior = vec![true; mesh.vertices.len()];
    for (&(a, b), &count) in &mesh.edge_face_counts() {
        if count == 1 {
            interior[a as usize] = false;
            interior[b as usize] = false;
        }
    }
    interior
}

fn apply_affine(x: &Affine, v: &[f64; 4]) -> [f64; 3] {
    [0, 1, 2].map(|c| (0..4).map(|r| v[r] * x[r * 3 + c]).sum())
}

fn to64(p: [f32; 3]) -> [f64; 3] {
    p.map(|v| v as f64)
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

/// `1 / h²` for the mean edge length `h` of the normalised source.
fn edge_density(nbrs: &[Vec<u32>], homog: &[[f64; 4]]) -> f64 {
    let (count, total) = nbrs
        .iter()
        .enumerate()
        .flat_map(|(i, nb)| {
            nb.iter()
                .filter(move |&&j| j as usize > i)
                .map(move |&j| (i, j as usize))
        })
        .fold((0usize, 0.0f64), |(c, s), (i, j)| {
            let (a, b) = (homog[i], homog[j]);
            (c + 1, s + dist2([a[0], a[1], a[2]], [b[0], b[1], b[2]]).sqrt())
        });
    let h = if count > 0 { total / count as f64 } else { 1.0 };
    1.0 / h.max(1e-9).powi(2)
}

/// A vertex's 12x12 diagonal block `B = diag(rows) ⊗ I₃ + v vᵀ ⊗ M` with its exact inverse in closed form
/// (Woodbury): `B⁻¹ = D⁻¹ ⊗ I₃ − (D⁻¹v ⊗ I₃) K (vᵀD⁻¹ ⊗ I₃)` with `K = M (I + (vᵀD⁻¹v) M)⁻¹`.
#[derive(Debug, Clone, Copy)]
struct Block {
    rows: [f64; 4],
    v: [f64; 4],
    m: [f64; 9],
    k: [f64; 9],
}

impl Block {
    fn new(rows: [f64; 4], v: [f64; 4], m: [f64; 9]) -> Self {
        let s: f64 = (0..4).map(|r| v[r] * v[r] / rows[r]).sum();
        let mm = Matrix3::from_row_slice(&m);
        // I + s M is SPD (M is PSD), so its inverse exists; the fallback is unreachable.
        let inv = (Matrix3::identity() + mm * s)
            .try_inverse()
            .unwrap_or_else(Matrix3::zeros);
        let k = mm * inv;
        Self {
            rows,
            v,
            m,
            k: std::array::from_fn(|i| k[(i / 3, i % 3)]),
        }
    }

    fn times(&self, x: &Affine) -> Affine {
        let q = apply_affine(x, &self.v);
        let mq = mat3(&self.m, q);
        std::array::from_fn(|i| self.rows[i / 3] * x[i] + self.v[i / 3] * mq[i % 3])
    }

    fn solve(&self, r: &Affine) -> Affine {
        let a: Affine = std::array::from_fn(|i| r[i] / self.rows[i / 3]);
        let t = mat3(&self.k, apply_affine(&a, &self.v));
        std::array::from_fn(|i| a[i] - self.v[i / 3] / self.rows[i / 3] * t[i % 3])
    }
}

fn mat3(m: &[f64; 9], q: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|c| (0..3).map(|d| m[c * 3 + d] * q[d]).sum())
}

/// The normal equations `A X = R`: `A` has the SPD diagonal blocks `blocks` and the off-diagonal blocks
/// `−edge · diag(g2) ⊗ I₃` at every mesh edge.
struct System {
    blocks: Vec<Block>,
    rhs: Vec<Affine>,
    edge: f64,
    g2: [f64; 4],
}

impl System {
    fn apply(&self, nbrs: &[Vec<u32>], x: &[Affine], y: &mut [Affine]) {
        y.par_iter_mut().enumerate().for_each(|(i, yi)| {
            let mut s = [0.0; 12];
            for &j in &nbrs[i] {
                let xj = &x[j as usize];
                (0..12).for_each(|k| s[k] += xj[k]);
            }
            let d = self.blocks[i].times(&x[i]);
            for k in 0..12 {
                yi[k] = d[k] - self.edge * self.g2[k / 3] * s[k];
            }
        });
    }
}

/// In fixed chunks and order (`sums`), so one capture registers the same way every run.
fn dot_all(a: &[Affine], b: &[Affine]) -> f64 {
    ordered_sum(
        a.len(),
        0.0,
        |r| {
            a[r.clone()]
                .iter()
                .zip(&b[r])
                .map(|(x, y)| (0..12).map(|k| x[k] * y[k]).sum::<f64>())
                .sum::<f64>()
        },
        |s, d| s + d,
    )
}

/// Block-Jacobi preconditioned conjugate gradients from the caller's `x` (the previous affines).
/// Returns the iterations taken and whether the tolerance was met.
fn solve_pcg(sys: &System, nbrs: &[Vec<u32>], x: &mut [Affine], options: &NricpOptions) -> (usize, bool) {
    let n = x.len();
    let mut r = vec![[0.0; 12]; n];
    sys.apply(nbrs, x, &mut r);
    r.par_iter_mut()
        .zip(&sys.rhs)
        .for_each(|(r, b)| (0..12).for_each(|k| r[k] = b[k] - r[k]));
    let precondition = |r: &[Affine], z: &mut [Affine]| {
        z.par_iter_mut()
            .enumerate()
            .for_each(|(i, z)| *z = sys.blocks[i].solve(&r[i]));
    };
    let mut z = vec![[0.0; 12]; n];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut rz = dot_all(&r, &z);
    let mut pb = vec![[0.0; 12]; n];
    precondition(&sys.rhs, &mut pb);
    let stop = options.solver_tolerance.powi(2) * dot_all(&sys.rhs, &pb).max(1e-300);
    let mut ap = vec![[0.0; 12]; n];
    let mut iterations = 0;
    while iterations < options.max_solver_iterations && rz > stop {
        iterations += 1;
        sys.apply(nbrs, &p, &mut ap);
        let pap = dot_all(&p, &ap);
        // Zero or NaN curvature: the residual is already at round-off.
        if pap.is_nan() || pap <= 0.0 {
            break;
        }
        let step = rz / pap;
        x.par_iter_mut()
            .zip(&p)
            .for_each(|(x, p)| (0..12).for_each(|k| x[k] += step * p[k]));
        r.par_iter_mut()
            .zip(&ap)
            .for_each(|(r, a)| (0..12).for_each(|k| r[k] -= step * a[k]));
        precondition(&r, &mut z);
        let rz_new = dot_all(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        p.par_iter_mut()
            .zip(&z)
            .for_each(|(p, z)| (0..12).for_each(|k| p[k] = z[k] + beta * p[k]));
    }
    (iterations, rz <= stop)
}

/// Nearest usable, compatible target point for a deformed source vertex.
struct Matcher<'a> {
    grid: PointGrid,
    target: &'a Target,
    normals: Vec<[f32; 3]>,
    options: &'a NricpOptions,
}

impl<'a> Matcher<'a> {
    fn new(target: &'a Target, options: &'a NricpOptions) -> Self {
        Self {
            grid: PointGrid::new(&target.points, None),
            target,
            normals: target.normals.iter().map(|n| normalize(*n)).collect(),
            options,
        }
    }

    fn find(&self, x: [f32; 3], normal: [f32; 3]) -> Option<Match> {
        let (j, d2) = self.grid.nearest(x)?;
        let j = j as usize;
        let limit = self.options.max_distance;
        let compatible = dot(normal, self.normals[j]) >= self.options.min_normal_cos;
        (self.target.usable[j] && d2 <= limit * limit && compatible).then(|| Match {
            point: self.target.points[j],
            normal: self.normals[j],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::{cross, scale, unit_grid};
    use crate::geometry::subdivide::{densify_to, tube};

    /// A bulged elliptic tube: `(a(y) cos θ, y, c(y) sin θ)` with `a, c = R (e + b sin(π y / H))`.
    struct Bulged {
        r: f64,
        height: f64,
        ex: f64,
        ez: f64,
        bulge: f64,
    }

    impl Bulged {
        fn radii(&self, y: f64) -> ([f64; 2], [f64; 2]) {
            let w = std::f64::consts::PI / self.height;
            let s = self.bulge * (w * y).sin();
            let ds = self.bulge * w * (w * y).cos();
            (
                [self.r * (self.ex + s), self.r * (self.ez + s)],
                [self.r * ds, self.r * ds],
            )
        }
        fn at(&self, t: f64, y: f64) -> [f64; 3] {
            let ([a, c], _) = self.radii(y);
            [a * t.cos(), y, c * t.sin()]
        }
        /// Partial derivatives along θ and y.
        fn tangents(&self, t: f64, y: f64) -> ([f64; 3], [f64; 3]) {
            let ([a, c], [da, dc]) = self.radii(y);
            (
                [-a * t.sin(), 0.0, c * t.cos()],
                [da * t.cos(), 1.0, dc * t.sin()],
            )
        }
        fn normal(&self, t: f64, y: f64) -> [f32; 3] {
            let (dt, dy) = self.tangents(t, y);
            normalize(cross(to32(dy), to32(dt)))
        }
        /// Target points on a `nt x ny` parameter grid, usable where `usable(θ)`.
        fn target(&self, nt: usize, ny: usize, usable: impl Fn(f64) -> bool) -> Target {
            let mut target = Target::default();
            for j in 0..=ny {
                let y = self.height * j as f64 / ny as f64;
                for i in 0..nt {
                    let t = std::f64::consts::TAU * i as f64 / nt as f64;
                    target.points.push(to32(self.at(t, y)));
                    target.normals.push(self.normal(t, y));
                    target.usable.push(usable(t));
                }
            }
            target
        }
        /// Distance from `p` to the surface, by Gauss-Newton over (θ, y) from the radial guess.
        fn distance(&self, p: [f32; 3]) -> f64 {
            let p = to64(p);
            let ([a, c], _) = self.radii(p[1]);
            let (mut t, mut y) = ((p[2] / c).atan2(p[0] / a), p[1]);
            for _ in 0..20 {
                let r = sub64(self.at(t, y), p);
                let (dt, dy) = self.tangents(t, y);
                let (aa, ab, bb) = (dot64(dt, dt), dot64(dt, dy), dot64(dy, dy));
                let (ga, gb) = (dot64(dt, r), dot64(dy, r));
                let det = aa * bb - ab * ab;
                t -= (bb * ga - ab * gb) / det;
                y -= (aa * gb - ab * ga) / det;
            }
            dist2(self.at(t, y), p).sqrt()
        }
    }

    fn to32(p: [f64; 3]) -> [f32; 3] {
        p.map(|v| v as f32)
    }
    fn sub64(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }
    fn dot64(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    const SURFACE: Bulged = Bulged {
        r: 0.2,
        height: 0.6,
        ex: 1.1,
        ez: 0.9,
        bulge: 0.2,
    };

    /// A 0.2 m by 0.6 m tube densified to 12,320 vertices (or fewer with a coarser base), its boundary held
    /// on the surface's end ellipses at each vertex's own angle.
    fn tube_case(seg: usize, rings: usize, target: usize) -> (Mesh, Vec<(u32, [f32; 3])>) {
        let base = tube(seg, rings, 0.2, 0.6);
        let d = densify_to(&base, &base.boundary_loops().unwrap(), target).unwrap();
        let fixed = d
            .loops
            .iter()
            .flatten()
            .map(|&v| {
                let p = to64(d.mesh.vertices[v as usize]);
                (v, to32(SURFACE.at(p[2].atan2(p[0]), p[1])))
            })
            .collect();
        (d.mesh, fixed)
    }

    fn face_normals_keep_sign(before: &Mesh, after: &[[f32; 3]]) -> bool {
        let moved = Mesh::new(after.to_vec(), before.faces.clone());
        before
            .face_area_normals()
            .iter()
            .zip(moved.face_area_normals())
            .all(|(a, b)| dot(*a, b) > 0.0)
    }

    /// The patch test: an affine map costs no stiffness, so with the boundary held at its image and the
    /// target the mapped plane, every vertex must land on its image. (A plane's motion within itself is
    /// invisible to closest points, so the held boundary is what pins it, as the curves pin garments.)
    #[test]
    fn recovers_an_affine_map_of_a_plane_patch() {
        let mut source = unit_grid(20);
        source
            .vertices
            .iter_mut()
            .for_each(|p| *p = [0.5 * p[0] - 0.25, 0.5 * p[1] - 0.25, 0.0]);
        // Rotation by 0.3 rad about z, anisotropic scale and shear, a tilt out of the plane, a translation.
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let a = [
            [1.1 * c, -0.9 * s, 0.05],
            [1.1 * s, 0.9 * c, 0.0],
            [0.2, -0.3, 1.0],
        ];
        let t = [0.03, -0.02, 0.04];
        let map = |p: [f32; 3]| -> [f32; 3] {
            let p = to64(p);
            to32([0, 1, 2].map(|r| t[r] + (0..3).map(|k| a[r][k] * p[k]).sum::<f64>()))
        };
        let origin = map([0.0; 3]);
        let normal = normalize(cross(
            sub(map([1.0, 0.0, 0.0]), origin),
            sub(map([0.0, 1.0, 0.0]), origin),
        ));
        // The target samples the mapped patch on a grid twice as fine, offset from the source's images.
        let fine = unit_grid(40);
        let points: Vec<[f32; 3]> = fine
            .vertices
            .iter()
            .map(|p| map([0.5 * p[0] - 0.24, 0.5 * p[1] - 0.26, 0.0]))
            .collect();
        let target = Target {
            normals: vec![normal; points.len()],
            usable: vec![true; points.len()],
            points,
        };
        let boundary = &source.boundary_loops().unwrap()[0];
        let fixed: Vec<(u32, [f32; 3])> = boundary
            .iter()
            .map(|&v| (v, map(source.vertices[v as usize])))
            .collect();
        let out = register(&source, &target, &fixed, &NricpOptions::default()).unwrap();
        let error = |p: &[f32; 3], q: &[f32; 3]| norm(sub(*p, map(*q))) as f64;
        let worst = out
            .vertices
            .iter()
            .zip(&source.vertices)
            .map(|(p, q)| error(p, q))
            .fold(0.0, f64::max);
        let moved = out
            .vertices
            .iter()
            .zip(&source.vertices)
            .map(|(p, q)| norm(sub(*p, *q)))
            .fold(0.0, f32::max);
        println!("plane: worst vertex error {worst:.2e} m after moving up to {moved:.3} m");
        out.iterations.iter().for_each(|i| println!("  {i:?}"));
        assert!(moved > 0.1);
        assert!(worst < 1e-4, "{worst}");
        assert!(
            out.iterations
                .iter()
                .all(|i| i.solver_converged && i.matches > 300)
        );
    }

    fn distances(out: &[[f32; 3]]) -> (f64, f64) {
        let d: Vec<f64> = out.iter().map(|p| SURFACE.distance(*p)).collect();
        (
            d.iter().sum::<f64>() / d.len() as f64,
            d.iter().copied().fold(0.0, f64::max),
        )
    }

    fn worst_fixed(out: &[[f32; 3]], fixed: &[(u32, [f32; 3])]) -> f64 {
        fixed
            .iter()
            .map(|(v, f)| norm(sub(out[*v as usize], *f)) as f64)
            .fold(0.0, f64::max)
    }

    #[test]
    fn fits_a_bulged_elliptic_tube_with_the_boundary_held() {
        let (source, fixed) = tube_case(40, 19, 12_000);
        assert_eq!(source.vertices.len(), 12_320);
        let target = SURFACE.target(360, 120, |_| true);
        let (mean0, max0) = distances(&source.vertices);
        let out = register(&source, &target, &fixed, &NricpOptions::default()).unwrap();
        let (mean, max) = distances(&out.vertices);
        let held = worst_fixed(&out.vertices, &fixed);
        let solves: usize = out.iterations.iter().map(|i| i.solver_iterations).sum();
        let seconds: f64 = out.iterations.iter().map(|i| i.seconds).sum();
        println!(
            "tube: distance to the surface mean {mean0:.2e} max {max0:.2e} before, mean {mean:.2e} max {max:.2e} \
             after; boundary off by {held:.2e}; {} iterations, {solves} CG steps, {seconds:.1} s",
            out.iterations.len()
        );
        for it in &out.iterations {
            println!("  {it:?}");
        }
        assert!(mean0 > 0.01, "the source starts off the surface ({mean0})");
        assert!(mean < 3e-4 && max < 1e-3, "mean {mean} max {max}");
        assert!(held < 1e-3, "{held}");
        assert!(face_normals_keep_sign(&source, &out.vertices));
        // Residuals fall over the schedule.
        let first = out.iterations.first().unwrap().mean_distance;
        assert!(out.iterations.last().unwrap().mean_distance < 0.1 * first);
    }

    /// Largest uniform-Laplacian length `|x_i - mean of neighbours|` over the chosen vertices.
    fn roughness(mesh: &Mesh, positions: &[[f32; 3]], pick: impl Fn(usize) -> bool) -> f64 {
        neighbours(mesh)
            .iter()
            .enumerate()
            .filter(|(i, nb)| pick(*i) && nb.len() > 2)
            .map(|(i, nb)| {
                let mut m = [0.0f64; 3];
                for &j in nb {
                    (0..3).for_each(|k| m[k] += positions[j as usize][k] as f64 / nb.len() as f64);
                }
                dist2(to64(positions[i]), m).sqrt()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn vertices_over_unseen_surface_stay_smooth_and_whole() {
        let (source, fixed) = tube_case(20, 9, 3000);
        // Only the x > 0 half of the surface was seen.
        let target = SURFACE.target(240, 80, |t| t.cos() > 0.0);
        let out = register(&source, &target, &fixed, &NricpOptions::default()).unwrap();
        // Away from the seam and the held ends.
        let inside = |i: usize| (0.05..0.55).contains(&source.vertices[i][1]);
        let hidden = |i: usize| source.vertices[i][0] < -0.05 && inside(i);
        let seen = |i: usize| source.vertices[i][0] > 0.05 && inside(i);
        let worst = |pick: &dyn Fn(usize) -> bool| {
            (0..source.vertices.len())
                .filter(|&i| pick(i))
                .map(|i| SURFACE.distance(out.vertices[i]))
                .fold(0.0, f64::max)
        };
        let (seen_off, hidden_off) = (worst(&seen), worst(&hidden));
        let hidden_start = (0..source.vertices.len())
            .filter(|&i| hidden(i))
            .map(|i| SURFACE.distance(source.vertices[i]))
            .fold(0.0, f64::max);
        let rough = roughness(&source, &out.vertices, hidden);
        let rough0 = roughness(&source, &source.vertices, hidden);
        // Area of the faces over the hidden half, against the analytic half's area scale.
        let faces: Vec<[u32; 3]> = source
            .faces
            .iter()
            .filter(|f| f.iter().all(|&v| hidden(v as usize)))
            .copied()
            .collect();
        let area = |v: &[[f32; 3]]| Mesh::new(v.to_vec(), faces.clone()).area();
        let (area0, area1) = (area(&source.vertices), area(&out.vertices));
        println!(
            "half seen: worst distance seen {seen_off:.2e}, hidden {hidden_start:.2e} -> {hidden_off:.2e}; roughness {rough0:.2e} -> \
             {rough:.2e}; hidden area {area0:.4} -> {area1:.4}"
        );
        assert!(seen_off < 2e-3, "{seen_off}");
        // Unseen, the half follows the affines of the seen half and the held ends: nearer than it started.
        assert!(hidden_off < 0.75 * hidden_start, "{hidden_start} {hidden_off}");
        assert!(rough < 1.5 * rough0, "{rough0} {rough}");
        assert!(area1 > 0.8 * area0, "{area0} {area1}");
        assert!(face_normals_keep_sign(&source, &out.vertices));
        assert!(worst_fixed(&out.vertices, &fixed) < 1e-3);
    }

    #[test]
    fn a_scaled_problem_has_the_scaled_answer() {
        let (source, fixed) = tube_case(20, 9, 800);
        let target = SURFACE.target(120, 40, |_| true);
        let k = 3.0f32;
        let grow = |p: &[f32; 3]| scale(*p, k);
        let big_source = Mesh::new(source.vertices.iter().map(grow).collect(), source.faces.clone());
        let big_target = Target {
            points: target.points.iter().map(grow).collect(),
            ..target.clone()
        };
        let big_fixed: Vec<(u32, [f32; 3])> = fixed.iter().map(|(v, p)| (*v, grow(p))).collect();
        let o = NricpOptions::default();
        let big_o = NricpOptions {
            max_distance: k * o.max_distance,
            converged_movement: k * o.converged_movement,
            ..o.clone()
        };
        let small = register(&source, &target, &fixed, &o).unwrap();
        let big = register(&big_source, &big_target, &big_fixed, &big_o).unwrap();
        let worst = small
            .vertices
            .iter()
            .zip(&big.vertices)
            .map(|(a, b)| norm(sub(grow(a), *b)))
            .fold(0.0, f32::max);
        println!("scaled by {k}: worst difference {worst:.2e} m");
        assert!(worst < 1e-5 * k, "{worst}");
        assert_eq!(small.iterations.len(), big.iterations.len());
    }

    #[test]
    fn each_solve_matches_a_dense_least_squares_reference() {
        let mut mesh = unit_grid(3);
        // Curved, so that every row of every affine is seen by some data term.
        mesh.vertices
            .iter_mut()
            .for_each(|p| p[2] = 0.3 * (p[0] * 2.0).sin() * (p[1] + 0.5));
        let fixed = [(0u32, [0.1f32, -0.05, 0.2]), (15, [1.2, 1.1, -0.1])];
        let options = NricpOptions {
            solver_tolerance: 1e-12,
            tangential_weight: 0.3,
            ..Default::default()
        };
        let problem = Problem::new(&mesh, &fixed, &options);
        let n = mesh.vertices.len();
        let matches: Vec<Option<Match>> = (0..n)
            .map(|i| {
                (i % 3 != 0).then(|| Match {
                    point: [i as f32 * 0.07, 0.3 - i as f32 * 0.02, (i as f32).sin() * 0.1],
                    normal: normalize([(i as f32).cos(), 0.5, 1.0]),
                })
            })
            .collect();
        let prev: Vec<Affine> = (0..n)
            .map(|i| std::array::from_fn(|k| IDENTITY[k] + 0.01 * ((i * 12 + k) as f64).cos()))
            .collect();
        let alpha = 0.7;
        let system = problem.assemble(&matches, &prev, alpha);
        let mut x = prev.clone();
        let (_, converged) = solve_pcg(&system, &problem.nbrs, &mut x, &options);
        assert!(converged);
        // The same energy as stacked least-squares rows over the 12n unknowns (vertex i, row r, column c).
        let col = |i: usize, r: usize, c: usize| i * 12 + r * 3 + c;
        let mut rows: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
        let edge = (alpha * options.stiffness_scale * problem.kappa).sqrt();
        for i in 0..n {
            for &j in problem.nbrs[i].iter().filter(|&&j| j as usize > i) {
                for r in 0..4 {
                    let g = if r == 3 { options.translation_weight } else { 1.0 };
                    for c in 0..3 {
                        rows.push((
                            vec![(col(i, r, c), edge * g), (col(j as usize, r, c), -edge * g)],
                            0.0,
                        ));
                    }
                }
            }
            let v = problem.homog[i];
            // Each term as weighted squared offsets along orthonormal directions e: w (e · (x - u))².
            let mut terms: Vec<(f64, [f64; 3], [f64; 3])> = Vec::new();
            if let Some(m) = matches[i] {
                let n = m.normal;
                let t1 = normalize(cross(n, [1.0, 0.0, 0.0]));
                let t2 = cross(n, t1);
                let eta = options.tangential_weight as f64;
                for (w, e) in [(1.0, n), (eta, t1), (eta, t2)] {
                    terms.push((w, to64(e), problem.local(m.point)));
                }
            }
            if let Some(f) = problem.fixed[i] {
                for c in 0..3 {
                    let e = std::array::from_fn(|d| if d == c { 1.0 } else { 0.0 });
                    terms.push((options.fixed_weight * problem.kappa, e, f));
                }
            }
            for (w, e, u) in terms {
                let entries =
                    (0..4).flat_map(|r| (0..3).map(move |c| (col(i, r, c), w.sqrt() * v[r] * e[c])));
                rows.push((entries.collect(), w.sqrt() * dot64(e, u)));
            }
            for (k, &p) in prev[i].iter().enumerate() {
                rows.push((
                    vec![(i * 12 + k, REGULARIZATION.sqrt())],
                    REGULARIZATION.sqrt() * p,
                ));
            }
        }
        let mut a = nalgebra::DMatrix::<f64>::zeros(rows.len(), 12 * n);
        let mut b = nalgebra::DVector::<f64>::zeros(rows.len());
        for (k, (entries, rhs)) in rows.iter().enumerate() {
            entries.iter().for_each(|&(c, v)| a[(k, c)] = v);
            b[k] = *rhs;
        }
        let reference = (a.transpose() * &a)
            .cholesky()
            .unwrap()
            .solve(&(a.transpose() * b));
        let ours = nalgebra::DVector::from_iterator(12 * n, x.iter().flatten().copied());
        let err = (ours - &reference).norm() / reference.norm();
        assert!(err < 1e-8, "{err}");
    }

    #[test]
    fn degenerate_input_is_named() {
        let source = unit_grid(2);
        let good = Target::from_mesh(&unit_grid(4));
        let o = NricpOptions::default();
        let run = |s: &Mesh, t: &Target, f: &[(u32, [f32; 3])], o: &NricpOptions| {
            register(s, t, f, o).map(|_| ()).unwrap_err()
        };
        assert_eq!(run(&source, &Target::default(), &[], &o), NricpError::EmptyTarget);
        let blind = Target {
            usable: vec![false; good.points.len()],
            ..good.clone()
        };
        assert_eq!(run(&source, &blind, &[], &o), NricpError::NoUsablePoints);
        let short = Target {
            normals: vec![[0.0, 0.0, 1.0]],
            ..good.clone()
        };
        assert!(matches!(
            run(&source, &short, &[], &o),
            NricpError::TargetLengths { normals: 1, .. }
        ));
        let mut nan = good.clone();
        nan.points[3][1] = f32::NAN;
        assert_eq!(
            run(&source, &nan, &[], &o),
            NricpError::NonFinite {
                what: "target point",
                index: 3
            }
        );
        let mut flat = good.clone();
        flat.normals[5] = [0.0; 3];
        assert_eq!(run(&source, &flat, &[], &o), NricpError::ZeroNormal { index: 5 });
        // Unusable, a point needs no normal: a degenerate marching-cubes vertex is left out, not fatal.
        flat.usable[5] = false;
        assert!(register(&source, &flat, &[], &o).is_ok());
        let mut bad_source = source.clone();
        bad_source.vertices[2][0] = f32::INFINITY;
        assert_eq!(
            run(&bad_source, &good, &[], &o),
            NricpError::NonFinite {
                what: "source vertex",
                index: 2
            }
        );
        assert_eq!(run(&Mesh::default(), &good, &[], &o), NricpError::EmptySource);
        let broken = Mesh::new(source.vertices.clone(), vec![[0, 1, 99]]);
        assert!(matches!(
            run(&broken, &good, &[], &o),
            NricpError::Source(MeshError::IndexOutOfRange { .. })
        ));
        assert_eq!(
            run(&source, &good, &[(9, [0.0; 3])], &o),
            NricpError::FixedOutOfRange { vertex: 9, count: 9 }
        );
        assert_eq!(
            run(&source, &good, &[(1, [0.0, f32::NAN, 0.0])], &o),
            NricpError::NonFinite {
                what: "fixed position",
                index: 0
            }
        );
        let negative = NricpOptions {
            stiffness: vec![1.0, -2.0],
            ..o.clone()
        };
        assert!(matches!(
            run(&source, &good, &[], &negative),
            NricpError::InvalidOption {
                name: "stiffness",
                ..
            }
        ));
        let slide = NricpOptions {
            tangential_weight: 1.5,
            ..o.clone()
        };
        assert!(matches!(
            run(&source, &good, &[], &slide),
            NricpError::InvalidOption {
                name: "tangential_weight",
                ..
            }
        ));
        // The good case runs.
        assert!(register(&source, &good, &[], &o).is_ok());
    }
}
