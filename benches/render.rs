//! Rasterizer timing: 50k-triangle meshes into 512x512 on one thread (and on two for comparison).
//! Prints the median over many runs; `cargo bench --bench render`.

use std::hint::black_box;
use std::time::Instant;

use recmv::render::{RasterOptions, rasterize};

const SIZE: usize = 512;
const F: f64 = 600.0;
const C: f64 = 256.0;

fn project(p: [f64; 3]) -> [f32; 3] {
    [
        (F * p[0] / p[2] + C) as f32,
        (F * p[1] / p[2] + C) as f32,
        p[2] as f32,
    ]
}

/// A UV sphere of 2 * seg * rings triangles, radius 1 at 3 m: a disc of about 212 px radius.
fn sphere(seg: usize, rings: usize) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    for j in 0..=rings {
        let th = std::f64::consts::PI * j as f64 / rings as f64;
        for i in 0..seg {
            let ph = std::f64::consts::TAU * i as f64 / seg as f64;
            v.push(project([
                th.sin() * ph.cos(),
                th.cos(),
                3.0 + th.sin() * ph.sin(),
            ]));
        }
    }
    let id = |i: usize, j: usize| (j * seg + i % seg) as u32;
    let mut f = Vec::new();
    for j in 0..rings {
        for i in 0..seg {
            f.push([id(i, j), id(i + 1, j + 1), id(i + 1, j)]);
            f.push([id(i, j), id(i, j + 1), id(i + 1, j + 1)]);
        }
    }
    (v, f)
}

/// The thin-triangle worst case: a fan of `n` slivers from the image centre to a 200 px circle, each
/// with a bounding box far larger than its area.
fn fan(n: usize) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let mut v = vec![[C as f32, C as f32, 2.0]];
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        v.push([(C + 200.0 * a.cos()) as f32, (C + 200.0 * a.sin()) as f32, 2.5]);
    }
    let f = (0..n as u32)
        .map(|i| [0, 1 + i, 1 + (i + 1) % n as u32])
        .collect();
    (v, f)
}

fn median_ms(threads: usize, runs: usize, verts: &[[f32; 3]], faces: &[[u32; 3]]) -> (f64, usize) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let opts = RasterOptions::default();
        let mut covered = 0;
        let mut times: Vec<f64> = (0..runs + 3)
            .map(|_| {
                let t = Instant::now();
                let r = rasterize(black_box(verts), black_box(faces), SIZE, SIZE, &opts).expect("valid mesh");
                let dt = t.elapsed().as_secs_f64() * 1e3;
                covered = r.covered_count();
                black_box(r);
                dt
            })
            .collect();
        // The first runs warm caches and the allocator.
        times.drain(..3);
        times.sort_by(f64::total_cmp);
        (times[times.len() / 2], covered)
    })
}

fn main() {
    let cases = [
        ("sphere 250x100", sphere(250, 100)),
        ("fan of slivers", fan(50_000)),
    ];
    for (name, (v, f)) in &cases {
        for threads in [1, 2] {
            let (ms, covered) = median_ms(threads, 60, v, f);
            println!(
                "{name:<16} {} tris {SIZE}x{SIZE} {threads} thread(s): median {ms:7.3} ms, {covered} px covered",
                f.len()
            );
        }
    }
}
