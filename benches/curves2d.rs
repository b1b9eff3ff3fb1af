//! 2D visible-curve extraction against synthetic truth: rotate and walk captures of three outfits at
//! noise 0 and 1 (30 frames, 512x512), mean distance, recall and precision by length, time per frame.

// Tolerances: 3 px at noise 0 (half a pixel of label quantization, the truth's straight chords between
// boundary vertices, and the rasterizer's coverage rule at thin parts), 4 px at noise 1, whose parsing
// boundaries wander by 1-2 px per region on top of that. Extraction runs on one thread, guided by the
// projected templates as in the pipeline; the time per frame includes posing and projecting them.

use std::time::Instant;

use recmv::body::BodyModel;
use recmv::garment::GarmentType;
use recmv::recon::curves2d::{
    CurveScore, ExtractOptions, TemplateGuide, evaluate, extract_frame, project_joints, truth_curves,
};
use recmv::synth::{Motion, SynthOptions, generate};

const FRAMES: usize = 30;
const SIZE: u32 = 512;

fn main() {
    let body = BodyModel::embedded().expect("the embedded body model loads");
    let options = ExtractOptions::default();
    let outfits = [
        vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        vec![GarmentType::Dress],
        vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt],
    ];
    println!(
        "{:<40} {:>7} {:>7} {:>7} {:>9}  worst curve (mean px / recall / precision)",
        "configuration", "mean px", "recall", "prec.", "ms/frame"
    );
    for noise in [0u8, 1] {
        let tolerance = if noise == 0 { 3.0 } else { 4.0 };
        let mut all: Vec<CurveScore> = Vec::new();
        let mut total_ms = 0.0;
        let mut total_frames = 0usize;
        for garments in &outfits {
            for motion in [Motion::Rotate, Motion::Walk] {
                let synth = generate(
                    &body,
                    &SynthOptions {
                        garments: garments.clone(),
                        motion,
                        frames: FRAMES,
                        size: SIZE,
                        seed: 1,
                        noise,
                    },
                )
                .expect("generate");
                let capture = &synth.capture;
                let shaped = body.shaped(&capture.body.betas).expect("betas");
                let guide = TemplateGuide::new(&body, &shaped, garments).expect("templates");
                let mut scores = Vec::with_capacity(FRAMES);
                let mut ms = 0.0;
                for (frame, truth) in capture.frames.iter().zip(&synth.frames) {
                    let joints = project_joints(&body, &shaped, &capture.camera, frame);
                    let t = Instant::now();
                    let prior = guide.prior(&body, &shaped, &capture.camera, frame);
                    let extracted = extract_frame(frame, capture.scheme, garments, &joints, &prior, &options);
                    ms += t.elapsed().as_secs_f64() * 1e3;
                    scores.push(evaluate(
                        &extracted,
                        &truth_curves(&truth.curves2d, garments),
                        tolerance,
                    ));
                }
                let score = CurveScore::combine(&scores);
                let worst = score
                    .per_curve
                    .iter()
                    .filter(|c| c.true_length > 0.0)
                    .min_by(|a, b| {
                        a.recall()
                            .min(a.precision())
                            .total_cmp(&b.recall().min(b.precision()))
                    });
                let names: Vec<&str> = garments.iter().map(|g| g.as_str()).collect();
                let label = format!("{} {} n{noise}", names.join("+"), motion.as_str());
                println!(
                    "{label:<40} {:>7.2} {:>7.3} {:>7.3} {:>9.2}  {}",
                    score.mean_distance_px,
                    score.recall_by_length,
                    score.precision_by_length,
                    ms / FRAMES as f64,
                    worst.map_or(String::new(), |c| format!(
                        "{} {:.2} / {:.3} / {:.3}",
                        c.curve,
                        c.mean_distance_px(),
                        c.recall(),
                        c.precision()
                    )),
                );
                total_ms += ms;
                total_frames += FRAMES;
                all.push(score);
            }
        }
        let sum = CurveScore::combine(&all);
        println!(
            "{:<40} {:>7.2} {:>7.3} {:>7.3} {:>9.2}  (tolerance {tolerance} px)",
            format!("all, noise {noise}"),
            sum.mean_distance_px,
            sum.recall_by_length,
            sum.precision_by_length,
            total_ms / total_frames as f64
        );
        for c in &sum.per_curve {
            println!(
                "    {:<14} mean {:>5.2} px  recall {:.3}  precision {:.3}  true {:>7.0} px  extracted {:>7.0} px",
                c.curve.as_str(),
                c.mean_distance_px(),
                c.recall(),
                c.precision(),
                c.true_length,
                c.extracted_length
            );
        }
    }
}
