//! Marching-cubes timings on this machine: a sphere SDF on 128 cells a side, full grid vs coarse to fine
//! (64 then 128), in 2- and 1-thread pools. `cargo bench --bench marching_cubes`.

#[path = "common/timing.rs"]
mod timing;

use timing::median_ms;

use recmv::geometry::marching_cubes::{Grid, extract_coarse_to_fine, extract_fn};

fn main() {
    let sdf = |p: [f32; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.7;
    let grid = Grid::new([-1.0; 3], 2.0 / 128.0, [128; 3]).expect("valid grid");
    for threads in [2, 1] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let full = extract_fn(&grid, &sdf).expect("valid grid");
            let c2f = extract_coarse_to_fine(&grid, 2, 1.0, &sdf).expect("valid grid");
            assert_eq!(full, c2f.surface);
            let t_full = median_ms(1, 7, || extract_fn(&grid, &sdf));
            let t_c2f = median_ms(1, 7, || extract_coarse_to_fine(&grid, 2, 1.0, &sdf));
            println!(
                "{threads} threads, 128^3 sphere ({} vertices, {} faces): full {t_full:.1} ms \
                 ({} samples), coarse to fine {t_c2f:.1} ms ({} samples)",
                full.mesh.vertices.len(),
                full.mesh.faces.len(),
                grid.point_count(),
                c2f.samples_evaluated,
            );
        });
    }
}
