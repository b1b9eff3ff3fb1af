//! The full pipeline on small synthetic captures: curves are extracted and fitted, templates aligned, a
//! re-run resumes from the curve stage's checkpoint, and a wrong curve is held by the job's mask check.

use recmv::body::BodyModel;
use recmv::garment::{CurveName, GarmentType};
use recmv::recon::curves2d::truth_curves;
use recmv::recon::{
    self, CancelToken, CheckpointStore, CollectProgress, MemoryCheckpoints, Preset, ProgressEvent,
    ReconOptions,
};
use recmv::synth::{Motion, Synth, SynthOptions, generate};

/// Six rotate frames at 192x192 of a long-sleeved top and long pants, and the preview options for them.
fn small_capture() -> (BodyModel, Synth, ReconOptions) {
    let body = BodyModel::embedded().unwrap();
    let garments = vec![GarmentType::LongSleeveUpper, GarmentType::LongPants];
    let synth = generate(
        &body,
        &SynthOptions {
            garments: garments.clone(),
            motion: Motion::Rotate,
            frames: 6,
            size: 192,
            seed: 3,
            noise: 0,
        },
    )
    .unwrap();
    let options = ReconOptions {
        garments,
        preset: Preset::Preview,
        template_only: false,
    };
    (body, synth, options)
}

#[test]
fn curve_stages_run_align_the_templates_and_resume_from_their_checkpoint() {
    let (body, synth, options) = small_capture();
    let checkpoints = MemoryCheckpoints::default();
    let progress = CollectProgress::default();
    let first = recon::run(
        &synth.capture,
        &body,
        &options,
        &progress,
        &CancelToken::new(),
        &checkpoints,
    )
    .unwrap();
    assert!(!first.curves.is_empty());
    assert_eq!(first.curve_tracks.len(), first.curves.len());
    assert!(first.report.method.contains("curve"));
    // Aligned templates keep their topology and curve loops; each one moved, or the run said why it kept
    // the template (its masks got worse, with all its curves or with each).
    let shaped = body.shaped(&synth.capture.body.betas).unwrap();
    let warnings: Vec<String> = progress
        .0
        .lock()
        .unwrap()
        .iter()
        .filter_map(|e| {
            if let ProgressEvent::Warning { message } = e {
                Some(message.clone())
            } else {
                None
            }
        })
        .collect();
    let mut moved = 0;
    for t in &first.templates {
        t.check().unwrap();
        let plain = recmv::garment::make_template(&body, &shaped, t.garment_type).unwrap();
        assert!(plain.mesh.faces == t.mesh.faces, "topology changed");
        if plain.mesh.vertices != t.mesh.vertices {
            moved += 1;
        } else {
            assert!(
                warnings.iter().any(|w| w.starts_with(t.garment_type.as_str())
                    && (w.contains("keeping the template") || w.contains("held at the template"))),
                "{} kept its template without saying why",
                t.garment_type
            );
        }
    }
    assert!(moved > 0, "no garment was aligned");
    assert!(checkpoints.load("curves").is_some());
    let fitted = |p: &CollectProgress| {
        p.0.lock()
            .unwrap()
            .iter()
            .filter(|e| matches!(e, ProgressEvent::Progress { stage, .. } if stage == "curves"))
            .count()
    };
    assert!(fitted(&progress) > 0);
    let again = CollectProgress::default();
    let second = recon::run(
        &synth.capture,
        &body,
        &options,
        &again,
        &CancelToken::new(),
        &checkpoints,
    )
    .unwrap();
    assert_eq!(fitted(&again), 0, "the second run restored the fit");
    assert!(second.templates == first.templates, "restored templates differ");
    assert!(second.curves == first.curves, "restored curves differ");
    // A checkpoint another version wrote is not restored: the stage fits again.
    let mut saved: serde_json::Value = serde_json::from_slice(&checkpoints.load("curves").unwrap()).unwrap();
    saved["written_by"] = "0.0.0/stages-1".into();
    checkpoints
        .save("curves", &serde_json::to_vec(&saved).unwrap())
        .unwrap();
    let third = CollectProgress::default();
    recon::run(
        &synth.capture,
        &body,
        &options,
        &third,
        &CancelToken::new(),
        &checkpoints,
    )
    .unwrap();
    assert!(fitted(&third) > 0, "an old version's checkpoint was restored");
}

#[test]
fn a_wrong_curve_is_held_at_the_template_outline() {
    let (body, mut synth, options) = small_capture();
    let garments = options.garments.clone();
    // Hand labels in every frame: the true visible curves, except the left pant hem drawn 20 px below
    // where it is (over the shoe and the floor).
    let shift = 20.0f32;
    for (frame, truth) in synth.capture.frames.iter_mut().zip(&synth.frames) {
        frame.curve_labels = truth_curves(&truth.curves2d, &garments)
            .into_iter()
            .flat_map(|(name, runs)| {
                runs.into_iter()
                    .filter(|r| r.len() > 8)
                    .map(move |r| recmv::capture::CurveLabel {
                        label: name.as_str().to_string(),
                        points: if name == CurveName::LeftPant {
                            r.iter().map(|p| [p[0], p[1] + shift]).collect()
                        } else {
                            r
                        },
                    })
            })
            .collect();
    }
    let progress = CollectProgress::default();
    let result = recon::run(
        &synth.capture,
        &body,
        &options,
        &progress,
        &CancelToken::new(),
        &MemoryCheckpoints::default(),
    )
    .unwrap();
    let held = |g: GarmentType, c: CurveName| {
        result
            .report
            .curves
            .iter()
            .find(|r| r.garment == g && r.curve == c)
            .map(|r| r.held)
    };
    assert_eq!(held(GarmentType::LongPants, CurveName::LeftPant), Some(true));
    // Curves with right labels may be held too when the template matched the masks as well (a few
    // pixels at this size); the neckline moves the most from its template and stays.
    assert_eq!(held(GarmentType::LongSleeveUpper, CurveName::Neck), Some(false));
    // Nothing shows the pants' waist under the shirt: it stays where the template has it.
    assert_eq!(held(GarmentType::LongPants, CurveName::UpperBottom), Some(true));
    let said = progress.0.lock().unwrap().iter().any(|e| {
        matches!(e, ProgressEvent::Warning { message } if message.starts_with("long_pants left_pant: held"))
    });
    assert!(said, "the held curve was not reported");
    // The held curve is the template's loop.
    let shaped = body.shaped(&synth.capture.body.betas).unwrap();
    let plain = recmv::garment::make_template(&body, &shaped, GarmentType::LongPants).unwrap();
    let template_curve = recmv::recon::curves::stage::curves_from_templates(std::slice::from_ref(&plain))
        .into_iter()
        .find(|c| c.name == CurveName::LeftPant)
        .unwrap();
    let out = result
        .curves
        .iter()
        .find(|c| c.garment == GarmentType::LongPants && c.name == CurveName::LeftPant)
        .unwrap();
    assert!(*out == template_curve);
}
