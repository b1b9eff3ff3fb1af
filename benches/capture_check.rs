//! The capture check's speed: body agreement (posing, rasterizing the silhouette, IoU and offset against
//! the person's mask) for 300 frames at 512x512 in a 2-thread pool, the upload's budget. Target: under 1 s.

#[path = "common/timing.rs"]
mod timing;

use std::time::Instant;

use recmv::body::BodyModel;
use recmv::check::{CheckOptions, measure};
use recmv::synth::{Motion, SynthOptions, generate};

const FRAMES: usize = 300;
/// Distinct synthetic frames; the 300 repeat them, which costs the check the same as 300 distinct ones
/// (every frame is posed and rasterized on its own) and keeps the set-up to seconds.
const DISTINCT: usize = 30;

fn main() {
    let body = BodyModel::embedded().expect("the embedded body model loads");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a 2-thread pool");
    let t = Instant::now();
    let opts = SynthOptions {
        motion: Motion::Walk,
        frames: DISTINCT,
        size: 512,
        seed: 5,
        ..SynthOptions::default()
    };
    let mut capture = pool
        .install(|| generate(&body, &opts))
        .expect("the synthetic capture")
        .capture;
    let distinct = std::mem::take(&mut capture.frames);
    capture.frames = (0..FRAMES)
        .map(|i| {
            let mut f = distinct[i % DISTINCT].clone();
            f.index = i;
            f
        })
        .collect();
    println!(
        "set-up: {FRAMES} frames of 512x512 ({DISTINCT} distinct, walk) in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    let options = CheckOptions::default();
    let mut mean_iou = 0.0;
    let ms = timing::median_ms(1, 5, || {
        let report = pool
            .install(|| measure(&capture, &body, &options))
            .expect("the check runs");
        assert!(!report.refused(), "{}", report.describe());
        mean_iou = report.body_agreement.map_or(0.0, |a| a.mean_iou);
    });
    println!(
        "capture check, {FRAMES} frames at 512x512, 2 threads: {ms:.0} ms median of 5 ({:.2} ms/frame; \
         target < 1000 ms); mean IoU {mean_iou:.3}",
        ms / FRAMES as f64
    );
}
