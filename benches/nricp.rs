//! Non-rigid ICP timings on this machine: a tube densified to 12,320 vertices registered onto a bulged
//! elliptic tube (43k target points) with its boundary held, in 1- and 2-thread pools. `cargo bench --bench nricp`.

#[path = "common/timing.rs"]
mod timing;

use std::f64::consts::{PI, TAU};

use timing::median_ms;

use recmv::geometry::nricp::{NricpOptions, Registered, Target, register};
use recmv::geometry::subdivide::{densify_to, tube};

const R: f64 = 0.2;
const H: f64 = 0.6;

/// The bulged surface `(a(y) cos t, y, c(y) sin t)` and its outward normal.
fn surface(t: f64, y: f64) -> ([f32; 3], [f32; 3]) {
    let w = PI / H;
    let (s, ds) = (0.2 * (w * y).sin(), 0.2 * w * (w * y).cos());
    let (a, c) = (R * (1.1 + s), R * (0.9 + s));
    let (dt, dy) = (
        [-a * t.sin(), 0.0, c * t.cos()],
        [R * ds * t.cos(), 1.0, R * ds * t.sin()],
    );
    let n = [
        dy[1] * dt[2] - dy[2] * dt[1],
        dy[2] * dt[0] - dy[0] * dt[2],
        dy[0] * dt[1] - dy[1] * dt[0],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    (
        [a * t.cos(), y, c * t.sin()].map(|v| v as f32),
        n.map(|v| (v / len) as f32),
    )
}

fn main() {
    let base = tube(40, 19, R as f32, H as f32);
    let dense =
        densify_to(&base, &base.boundary_loops().expect("tube boundary"), 12_000).expect("valid tube");
    let fixed: Vec<(u32, [f32; 3])> = dense
        .loops
        .iter()
        .flatten()
        .map(|&v| {
            let p = dense.mesh.vertices[v as usize];
            (v, surface((p[2] as f64).atan2(p[0] as f64), p[1] as f64).0)
        })
        .collect();
    let mut target = Target::default();
    for j in 0..=120 {
        for i in 0..360 {
            let (p, n) = surface(TAU * i as f64 / 360.0, H * j as f64 / 120.0);
            target.points.push(p);
            target.normals.push(n);
            target.usable.push(true);
        }
    }
    let options = NricpOptions::default();
    let run = || register(&dense.mesh, &target, &fixed, &options).expect("valid registration");
    for threads in [2, 1] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let once = run();
            report(
                threads,
                dense.mesh.vertices.len(),
                target.points.len(),
                &once,
                &options,
            );
            let total = median_ms(0, 3, run);
            println!("{threads} threads: register median {total:.0} ms over 3 runs");
        });
    }
}

fn report(threads: usize, vertices: usize, points: usize, out: &Registered, options: &NricpOptions) {
    println!("{threads} threads, {vertices} source vertices, {points} target points:");
    for (step, alpha) in options.stiffness.iter().enumerate() {
        let its: Vec<_> = out.iterations.iter().filter(|i| i.step == step).collect();
        let ms: f64 = its.iter().map(|i| i.seconds * 1e3).sum();
        let cg: Vec<usize> = its.iter().map(|i| i.solver_iterations).collect();
        let residual = its.last().map_or(0.0, |i| i.mean_distance);
        println!(
            "  stiffness {alpha:>5}: {ms:>7.0} ms, {} iterations, CG steps {cg:?}, mean match distance {residual:.2e} m",
            its.len()
        );
    }
    let total: f64 = out.iterations.iter().map(|i| i.seconds * 1e3).sum();
    println!("  total {total:.0} ms");
}
