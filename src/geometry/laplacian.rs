//! Laplacian (handle) deformation: move chosen vertices to targets and let the rest follow while keeping
//! the mesh's local shape (its uniform Laplacian coordinates), solved by conjugate gradients in f64.
//!
//! Minimises `|L x - L x0|^2 + w * sum_h |x_h - t_h|^2` per coordinate, with `L` the uniform graph
//! Laplacian (`x_i - mean of neighbours`). The normal matrix `L^T L + w C^T C` is symmetric positive
//! definite once a handle fixes each connected piece, so CG converges; it is applied matrix-free.

use rayon::prelude::*;

use super::Mesh;
use super::sums::ordered_sum;

/// Options for a handle deformation.
#[derive(Debug, Clone, Copy)]
pub struct HandleOptions {
    /// Weight of the handle constraints against the shape term; large holds handles nearly exactly.
    pub handle_weight: f64,
    pub max_iterations: usize,
    /// Stop when the residual norm falls below this fraction of the right-hand side's.
    pub tolerance: f64,
}

impl Default for HandleOptions {
    fn default() -> Self {
        Self {
            handle_weight: 100.0,
            max_iterations: 2000,
            tolerance: 1e-9,
        }
    }
}

/// Result of a deformation, with how the solve went.
#[derive(Debug, Clone)]
pub struct Deformed {
    pub vertices: Vec<[f32; 3]>,
    pub solve: Solve,
}

/// How a handle solve went: callers report one that stopped short of its tolerance.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Solve {
    /// Conjugate-gradient steps taken.
    pub iterations: usize,
    /// The residual fell below the tolerance within `max_iterations` steps.
    pub converged: bool,
    /// Largest distance between a handle and its target after the solve, metres (handles are soft, so
    /// not zero even when converged).
    pub max_handle_error: f64,
}

/// Vertex neighbour lists (sorted, unique) from the faces.
pub fn neighbours(mesh: &Mesh) -> Vec<Vec<u32>> {
    let mut n: Vec<Vec<u32>> = vec![Vec::new(); mesh.vertices.len()];
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            n[a as usize].push(b);
            n[b as usize].push(a);
        }
    }
    for l in &mut n {
        l.sort_unstable();
        l.dedup();
    }
    n
}

fn laplacian(nbrs: &[Vec<u32>], x: &[[f64; 3]]) -> Vec<[f64; 3]> {
    nbrs.par_iter()
        .enumerate()
        .map(|(i, nb)| {
            if nb.is_empty() {
                return [0.0; 3];
            }
            let inv = 1.0 / nb.len() as f64;
            let mut m = [0.0; 3];
            for &j in nb {
                for k in 0..3 {
                    m[k] += x[j as usize][k] * inv;
                }
            }
            [x[i][0] - m[0], x[i][1] - m[1], x[i][2] - m[2]]
        })
        .collect()
}

/// `L^T y` for the uniform Laplacian (row i: +1 at i, -1/deg(i) at each neighbour).
fn laplacian_transpose(nbrs: &[Vec<u32>], y: &[[f64; 3]]) -> Vec<[f64; 3]> {
    nbrs.par_iter()
        .enumerate()
        .map(|(j, nb)| {
            let mut out = y[j];
            // Column j of L has -1/deg(i) at every neighbour i of j (the graph is symmetric).
            for &i in nb {
                let inv = 1.0 / nbrs[i as usize].len() as f64;
                for k in 0..3 {
                    out[k] -= y[i as usize][k] * inv;
                }
            }
            out
        })
        .collect()
}

/// Moves `handles` (vertex, target) and deforms the rest of `mesh` to follow.
pub fn deform_with_handles(mesh: &Mesh, handles: &[(u32, [f32; 3])], options: &HandleOptions) -> Deformed {
    let nbrs = neighbours(mesh);
    let n = mesh.vertices.len();
    let x0: Vec<[f64; 3]> = mesh.vertices.iter().map(|p| p.map(|v| v as f64)).collect();
    let w = options.handle_weight;
    let mut is_handle = vec![false; n];
    let mut target = vec![[0.0f64; 3]; n];
    for &(i, t) in handles {
        if (i as usize) < n {
            is_handle[i as usize] = true;
            target[i as usize] = t.map(|v| v as f64);
        }
    }
    let apply = |x: &[[f64; 3]]| -> Vec<[f64; 3]> {
        let lx = laplacian(&nbrs, x);
        let mut out = laplacian_transpose(&nbrs, &lx);
        out.par_iter_mut().enumerate().for_each(|(i, o)| {
            if is_handle[i] {
                for k in 0..3 {
                    o[k] += w * x[i][k];
                }
            }
        });
        out
    };
    let delta = laplacian(&nbrs, &x0);
    let mut rhs = laplacian_transpose(&nbrs, &delta);
    for i in 0..n {
        if is_handle[i] {
            for k in 0..3 {
                rhs[i][k] += w * target[i][k];
            }
        }
    }
    // Start from the undeformed mesh with the handles already in place.
    let mut x: Vec<[f64; 3]> = (0..n)
        .map(|i| if is_handle[i] { target[i] } else { x0[i] })
        .collect();
    let ax = apply(&x);
    let mut r: Vec<[f64; 3]> = rhs
        .iter()
        .zip(&ax)
        .map(|(b, a)| [b[0] - a[0], b[1] - a[1], b[2] - a[2]])
        .collect();
    let mut p = r.clone();
    // In fixed chunks and order (`sums`): a reduction tree that followed work stealing moved the aligned
    // templates, and all later stages, run to run.
    let dot3 = |a: &[[f64; 3]], b: &[[f64; 3]]| -> [f64; 3] {
        let add = |s: [f64; 3], d: [f64; 3]| [s[0] + d[0], s[1] + d[1], s[2] + d[2]];
        ordered_sum(
            a.len(),
            [0.0; 3],
            |r| {
                a[r.clone()].iter().zip(&b[r]).fold([0.0; 3], |s, (x, y)| {
                    add(s, [x[0] * y[0], x[1] * y[1], x[2] * y[2]])
                })
            },
            add,
        )
    };
    let rhs_norm = dot3(&rhs, &rhs).map(|v| v.sqrt().max(1e-300));
    let small = |rr: &[f64; 3]| (0..3).all(|k| rr[k].sqrt() <= options.tolerance * rhs_norm[k]);
    let mut rr = dot3(&r, &r);
    let mut iterations = 0;
    while iterations < options.max_iterations && !small(&rr) {
        iterations += 1;
        let ap = apply(&p);
        let pap = dot3(&p, &ap);
        let alpha = [0, 1, 2].map(|k| if pap[k] > 0.0 { rr[k] / pap[k] } else { 0.0 });
        x.par_iter_mut().zip(&p).for_each(|(x, p)| {
            for k in 0..3 {
                x[k] += alpha[k] * p[k];
            }
        });
        r.par_iter_mut().zip(&ap).for_each(|(r, ap)| {
            for k in 0..3 {
                r[k] -= alpha[k] * ap[k];
            }
        });
        let rr_new = dot3(&r, &r);
        let beta = [0, 1, 2].map(|k| if rr[k] > 0.0 { rr_new[k] / rr[k] } else { 0.0 });
        p.par_iter_mut().zip(&r).for_each(|(p, r)| {
            for k in 0..3 {
                p[k] = r[k] + beta[k] * p[k];
            }
        });
        rr = rr_new;
    }
    let max_handle_error = handles
        .iter()
        .filter(|(i, _)| (*i as usize) < n)
        .map(|&(i, t)| {
            let d: f64 = (0..3).map(|k| (x[i as usize][k] - t[k] as f64).powi(2)).sum();
            d.sqrt()
        })
        .fold(0.0, f64::max);
    Deformed {
        vertices: x.into_iter().map(|p| p.map(|v| v as f32)).collect(),
        solve: Solve {
            iterations,
            converged: small(&rr),
            max_handle_error,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Mesh {
        crate::geometry::mesh::unit_grid(n)
    }

    /// A solve over several thousand vertices (several dot-product chunks) gives the same bits on one
    /// thread and on three: the pipeline's later stages amplify any difference.
    #[test]
    fn the_solve_is_bit_identical_on_any_number_of_threads() {
        let m = grid(70);
        let handles: Vec<(u32, [f32; 3])> = m
            .vertices
            .iter()
            .enumerate()
            .filter(|(_, p)| p[0] == 0.0 || p[0] == 1.0)
            .map(|(i, p)| {
                (
                    i as u32,
                    [p[0], p[1], if p[0] == 1.0 { 0.3 + 0.1 * p[1] } else { 0.0 }],
                )
            })
            .collect();
        let solve = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| deform_with_handles(&m, &handles, &HandleOptions::default()))
        };
        let (one, three) = (solve(1), solve(3));
        assert!(m.vertices.len() > 4 * super::super::sums::CHUNK);
        assert_eq!(one.solve.iterations, three.solve.iterations);
        assert!(one.vertices == three.vertices, "the solves differ");
    }

    #[test]
    fn translating_every_boundary_vertex_translates_the_whole_mesh() {
        let m = grid(12);
        let offset = [0.3f32, -0.2, 0.5];
        let loops = m.boundary_loops().unwrap();
        let handles: Vec<(u32, [f32; 3])> = loops[0]
            .iter()
            .map(|&i| {
                let p = m.vertices[i as usize];
                (i, [p[0] + offset[0], p[1] + offset[1], p[2] + offset[2]])
            })
            .collect();
        let d = deform_with_handles(&m, &handles, &HandleOptions::default());
        for (a, b) in d.vertices.iter().zip(&m.vertices) {
            for k in 0..3 {
                assert!((a[k] - b[k] - offset[k]).abs() < 1e-4, "{a:?} {b:?}");
            }
        }
        assert!(
            d.solve.converged && d.solve.max_handle_error < 1e-4,
            "{:?}",
            d.solve
        );
    }

    #[test]
    fn lifting_one_edge_bends_the_sheet_smoothly_and_keeps_the_other_edge() {
        let m = grid(10);
        let handles: Vec<(u32, [f32; 3])> = m
            .vertices
            .iter()
            .enumerate()
            .filter(|(_, p)| p[0] == 0.0 || p[0] == 1.0)
            .map(|(i, p)| (i as u32, if p[0] == 1.0 { [p[0], p[1], 0.5] } else { *p }))
            .collect();
        let d = deform_with_handles(
            &m,
            &handles,
            &HandleOptions {
                handle_weight: 1e4,
                ..Default::default()
            },
        );
        // Heights increase monotonically from the fixed edge to the lifted one.
        for j in 0..=10 {
            let row: Vec<f32> = (0..=10).map(|i| d.vertices[j * 11 + i][2]).collect();
            assert!(row.windows(2).all(|w| w[1] >= w[0] - 1e-5), "{row:?}");
            assert!(row[0].abs() < 1e-3 && (row[10] - 0.5).abs() < 1e-3);
        }
        assert!(d.solve.converged && d.solve.iterations > 1, "{:?}", d.solve);
        // The same solve cut to three steps stops short, and says so.
        let short = deform_with_handles(
            &m,
            &handles,
            &HandleOptions {
                handle_weight: 1e4,
                max_iterations: 3,
                ..Default::default()
            },
        );
        assert_eq!(short.solve.iterations, 3);
        assert!(!short.solve.converged);
    }
}
