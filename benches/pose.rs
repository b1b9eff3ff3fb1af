//! Posing benchmark: 10k template vertices skinned to 300 frames through the skinning field, in a 2-thread
//! pool, the way the baseline's pose stage does it (weights once, then per-frame blended transforms).

use std::time::Instant;

use rayon::prelude::*;
use recmv::body::{BodyModel, POSE_LEN, SkinningField, skinning};

fn main() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a 2-thread pool");
    pool.install(|| {
        let body = BodyModel::embedded().expect("the embedded body");
        let shaped = body.shaped(&[0.3, -0.2]).expect("betas");
        let t = Instant::now();
        let field = SkinningField::build(
            &shaped.vertices,
            &body.weights,
            skinning::DEFAULT_RESOLUTION,
            skinning::DEFAULT_MARGIN,
        );
        println!(
            "skinning field {:?} nodes: {:.3} s, {:.1} MB",
            field.dims(),
            t.elapsed().as_secs_f64(),
            field.memory_bytes() as f64 / 1e6
        );
        // 10k points: the body's vertices pushed 2 cm out along a fixed direction, as a garment would sit.
        let points: Vec<[f32; 3]> = shaped
            .vertices
            .iter()
            .take(10_000)
            .map(|p| [p[0], p[1], p[2] + 0.02])
            .collect();
        let poses: Vec<[f32; POSE_LEN]> = (0..300)
            .map(|f| {
                let mut p = [0.0f32; POSE_LEN];
                p[0] = std::f32::consts::PI;
                p[1] = f as f32 * 0.02;
                for j in 1..24 {
                    p[j * 3] = 0.3 * ((f + j) as f32 * 0.1).sin();
                }
                p
            })
            .collect();
        for run in 0..3 {
            let t = Instant::now();
            let weights: Vec<_> = points.par_iter().map(|p| field.weights_at(*p)).collect();
            let frames: Vec<Vec<[f32; 3]>> = poses
                .par_iter()
                .map(|pose| {
                    let (_, skin, _) = body.joint_transforms(&shaped.joints, pose, [0.0, 0.0, 3.0]);
                    points
                        .iter()
                        .zip(&weights)
                        .map(|(p, w)| skin.apply(w, *p))
                        .collect()
                })
                .collect();
            let checksum: f64 = frames.iter().map(|f| f[0][0] as f64).sum();
            println!(
                "run {run}: posed 10000 vertices x 300 frames in {:.3} s (2 threads, checksum {checksum:.3})",
                t.elapsed().as_secs_f64()
            );
        }
    });
}
