//! Metric timings on this machine: Chamfer distance of two 10k-vertex meshes with 10k samples each, and
//! CCV/accel of a 10k-vertex, 100-frame sequence, in 2- and 1-thread pools. `cargo bench --bench metrics`.

#[path = "common/timing.rs"]
mod timing;

use timing::median_ms;

use recmv::geometry::Mesh;
use recmv::metrics::{
    ChamferOptions, PreparedSurface, accel_per_triple, ccv_per_pair, chamfer, chamfer_prepared,
};

/// A closed UV sphere of `seg * (rings - 1) + 2` vertices; `bump` adds a wave of that amplitude (metres)
/// so the two surfaces are not simply concentric.
fn sphere(r: f64, seg: usize, rings: usize, bump: f64) -> Mesh {
    let center = [0.0, 0.0, 2.5];
    let mut m = recmv::geometry::shapes::uv_sphere(r, center, seg, rings);
    for p in &mut m.vertices {
        let d = [0, 1, 2].map(|k| p[k] as f64 - center[k]);
        let th = (-d[1] / r).clamp(-1.0, 1.0).acos();
        let ph = d[2].atan2(d[0]);
        let scale = (r + bump * (3.0 * ph).sin() * (4.0 * th).cos()) / r;
        *p = [0, 1, 2].map(|k| (center[k] + d[k] * scale) as f32);
    }
    m
}

fn main() {
    // 10 002 vertices and 20 000 triangles each; the second is 1 cm larger with a 2 cm wave on it.
    let a = sphere(0.3, 125, 81, 0.0);
    let b = sphere(0.31, 125, 81, 0.02);
    let opts = ChamferOptions::default();
    let frames: Vec<Vec<[f32; 3]>> = (0..100)
        .map(|k| {
            a.vertices
                .iter()
                .map(|p| [p[0] + 0.001 * k as f32, p[1], p[2]])
                .collect()
        })
        .collect();
    for threads in [2, 1] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let cd = chamfer(&a, &b, &opts).expect("valid meshes");
            let total = median_ms(2, 15, || chamfer(&a, &b, &opts).expect("valid meshes"));
            let prepare = median_ms(2, 15, || {
                PreparedSurface::new(&a.vertices, &a.faces, opts.samples, 1)
            });
            let (pa, pb) = (
                PreparedSurface::new(&a.vertices, &a.faces, opts.samples, 1).expect("valid"),
                PreparedSurface::new(&b.vertices, &b.faces, opts.samples, 2).expect("valid"),
            );
            let query = median_ms(2, 15, || chamfer_prepared(&pa, &pb));
            println!(
                "chamfer {}+{} verts, {} samples each, {threads} thread(s): median {total:7.2} ms \
                 (prepare one surface {prepare:6.2} ms, queries both ways {query:6.2} ms), CD {:.4} cm",
                a.vertices.len(),
                b.vertices.len(),
                opts.samples,
                cd.cd_cm
            );
            let ccv = median_ms(2, 15, || ccv_per_pair(&frames).expect("one topology"));
            let accel = median_ms(2, 15, || accel_per_triple(&frames).expect("one topology"));
            println!(
                "ccv / accel {} verts x {} frames, {threads} thread(s): median {ccv:6.2} / {accel:6.2} ms",
                a.vertices.len(),
                frames.len()
            );
        });
    }
}
