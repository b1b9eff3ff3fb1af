//! Soft silhouette timings: 5,000 points (one garment's marching-cubes vertices) splatted at r = 3 px,
//! scored by IoU and differentiated, at 256 and 512 px in 1- and 2-thread pools. `cargo bench --bench splat`.

#[path = "common/timing.rs"]
mod timing;

use timing::median_ms;

use recmv::camera::Camera;
use recmv::render::splat::{SoftSilhouette, SplatOptions, dilate, iou_loss, silhouette_loss};

/// A 0.3 m wide, 0.6 m tall tube of 50 x 100 points, its axis 2.5 m in front of the camera.
fn tube() -> Vec<[f32; 3]> {
    let mut points = Vec::with_capacity(5000);
    for j in 0..100 {
        for i in 0..50 {
            let a = std::f32::consts::TAU * (i as f32 + 0.5 * (j % 2) as f32) / 50.0;
            points.push([0.15 * a.cos(), -0.3 + 0.006 * j as f32, 2.5 + 0.15 * a.sin()]);
        }
    }
    points
}

fn main() {
    let points = tube();
    let options = SplatOptions::default();
    for size in [256usize, 512] {
        let f = 2.0 * size as f64;
        let half = size as f64 / 2.0;
        let camera = Camera::identity(f, f, half, half);
        // A body filling the tube up to its axis: the far half of the points is hidden.
        let occluder: Vec<f32> = (0..size * size)
            .map(|i| {
                let (x, y) = ((i % size) as f64 - half, (i / size) as f64 - half);
                if x.abs() < 0.15 * f / 2.5 && y.abs() < 0.3 * f / 2.5 {
                    2.5
                } else {
                    f32::INFINITY
                }
            })
            .collect();
        let label: Vec<bool> = occluder.iter().map(|d| d.is_finite()).collect();
        let target = dilate(&label, size, size, 2).expect("valid mask");
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool");
            pool.install(|| {
                let render = || SoftSilhouette::render(&camera, size, size, &points, &occluder, &options);
                let s = render().expect("valid splat");
                let (loss, grad) = iou_loss(&s.coverage, &target).expect("same size");
                let t_forward = median_ms(3, 21, render);
                let t_loss = median_ms(3, 21, || iou_loss(&s.coverage, &target));
                let t_backward = median_ms(3, 21, || s.backward(&grad));
                let t_all = median_ms(3, 21, || {
                    silhouette_loss(&camera, size, size, &points, &occluder, &target, &options)
                });
                println!(
                    "{size}x{size}, {} points, r = {}, {threads} thread(s): forward {t_forward:.2} ms, \
                     IoU loss {t_loss:.2} ms, backward {t_backward:.2} ms, all {t_all:.2} ms (loss {loss:.3})",
                    points.len(),
                    options.radius,
                );
            });
        }
    }
}
