//! Pipeline benchmark: the standard preset on 60 synthetic frames at 512x512 in a 2-thread pool, with the
//! time of its curve stages (2D curves, 3D fits, alignment, the mask check), of its surface stages
//! (implicit surfaces, registration), of the per-frame dynamics and of the whole run, whose target is at most 10 minutes.

use recmv::body::BodyModel;
use recmv::garment::GarmentType;
use recmv::recon::{CancelToken, MemoryCheckpoints, NoProgress, Preset, ReconOptions, run};
use recmv::synth::{Motion, SynthOptions, generate};

fn main() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a 2-thread pool");
    pool.install(|| {
        let body = BodyModel::embedded().expect("the embedded body");
        for (garments, motion) in [
            (
                vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
                Motion::Rotate,
            ),
            (
                vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt],
                Motion::Walk,
            ),
            (vec![GarmentType::Dress], Motion::Walk),
        ] {
            let opts = SynthOptions {
                garments: garments.clone(),
                motion,
                frames: 60,
                size: 512,
                seed: 7,
                noise: 0,
            };
            let synth = generate(&body, &opts).expect("a synthetic capture");
            let options = ReconOptions {
                garments: garments.clone(),
                preset: Preset::Standard,
                template_only: false,
                sizes: None,
                dynamics_sizes: None,
            };
            let result = run(
                &synth.capture,
                &body,
                &options,
                &NoProgress,
                &CancelToken::new(),
                &MemoryCheckpoints::default(),
            )
            .expect("a reconstruction");
            let seconds = |name: &str| {
                result
                    .report
                    .stages
                    .iter()
                    .filter(|s| s.stage == name)
                    .map(|s| s.seconds)
                    .sum::<f64>()
            };
            let (extract, fit) = (seconds("curves2d"), seconds("curves"));
            let (surface, register) = (seconds("surface"), seconds("register"));
            let dynamics = seconds("dynamics");
            println!(
                "{} {motion:?}: 60 frames 512x512, {} keyframes, 2 threads: 2D curves {extract:.3} s, \
                 fit + align + mask check {fit:.2} s, curve stages total {:.2} s ({} curves); implicit \
                 surfaces {surface:.1} s, registration {register:.1} s, dynamics {dynamics:.1} s; whole run {:.1} s (target <= 600 s)",
                garments.iter().map(|g| g.as_str()).collect::<Vec<_>>().join("+"),
                Preset::Standard.curve_keyframes(),
                extract + fit,
                result.curves.len(),
                result.report.stages.iter().map(|s| s.seconds).sum::<f64>(),
            );
        }
    });
}
