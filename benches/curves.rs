//! Curve-stage benchmark: 2D visible curves on the keyframes, rigid and non-rigid 3D curve fits and the
//! template alignment, for 60 synthetic frames at 512x512, in a 2-thread pool (the standard preset).

use std::time::Instant;

use rayon::prelude::*;
use recmv::body::{BodyModel, SkinningField, skinning};
use recmv::garment::{GarmentType, make_template};
use recmv::recon::curves::stage::{CurveContext, FrameCurves, fit_curves};
use recmv::recon::curves2d::{ExtractOptions, frame_curves, project_joints, template_prior};
use recmv::recon::{Preset, keyframe_indices};
use recmv::synth::{Motion, SynthOptions, generate};

fn main() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a 2-thread pool");
    pool.install(|| {
        let body = BodyModel::embedded().expect("the embedded body");
        for (garments, motion) in [
            (vec![GarmentType::LongSleeveUpper, GarmentType::LongPants], Motion::Rotate),
            (vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt], Motion::Walk),
        ] {
            let opts = SynthOptions { garments: garments.clone(), motion, frames: 60, size: 512, seed: 7, noise: 0 };
            let synth = generate(&body, &opts).expect("a synthetic capture");
            let cap = &synth.capture;
            let t = Instant::now();
            let shaped = body.shaped(&cap.body.betas).expect("betas");
            let field = SkinningField::build(&shaped.vertices, &body.weights, skinning::DEFAULT_RESOLUTION, skinning::DEFAULT_MARGIN);
            let templates: Vec<_> = garments.iter().map(|&g| make_template(&body, &shaped, g).expect("a template")).collect();
            let setup = t.elapsed().as_secs_f64();
            let preset = Preset::Standard;
            let t = Instant::now();
            let keyframes = keyframe_indices(cap.frames.len(), preset.curve_keyframes());
            let observed: Vec<FrameCurves> = keyframes
                .par_iter()
                .map(|&i| {
                    let joints = project_joints(&body, &shaped, &cap.camera, &cap.frames[i]);
                    let prior = template_prior(&templates, &field, &body, &shaped, &cap.camera, &cap.frames[i]);
                    let mut fc = frame_curves(&cap.frames[i], cap.scheme, &garments, &joints, &prior, &ExtractOptions::default());
                    fc.frame = i;
                    fc
                })
                .collect();
            let extract = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let ctx = CurveContext {
                body: &body,
                shaped: &shaped,
                field: &field,
                camera: &cap.camera,
                image_size: cap.image_size,
                poses: cap.frames.iter().map(|f| (f.pose, f.trans)).collect(),
            };
            let fit = fit_curves(&ctx, &templates, &observed, &preset.curve_fit(), &|_, _| {}, &|| false);
            let fitting = t.elapsed().as_secs_f64();
            println!(
                "{} {motion:?}: 60 frames 512x512, {} keyframes, 2 threads: setup {setup:.2} s, 2D curves {extract:.3} s, \
                 fit + align {fitting:.2} s, curve stages total {:.2} s ({} curves)",
                garments.iter().map(|g| g.as_str()).collect::<Vec<_>>().join("+"),
                keyframes.len(),
                extract + fitting,
                fit.curves.len()
            );
        }
    });
}
