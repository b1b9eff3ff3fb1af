//! The full pipeline on a small synthetic capture: curves are extracted and fitted, templates aligned, and
//! a re-run resumes from the curve stage's checkpoint instead of fitting again.

use recmv::body::BodyModel;
use recmv::garment::GarmentType;
use recmv::recon::{
    self, CancelToken, CheckpointStore, CollectProgress, MemoryCheckpoints, Preset, ProgressEvent,
    ReconOptions,
};
use recmv::synth::{Motion, SynthOptions, generate};

#[test]
fn curve_stages_run_align_the_templates_and_resume_from_their_checkpoint() {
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
    };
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
    // the template (its masks got worse).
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
                warnings
                    .iter()
                    .any(|w| w.starts_with(t.garment_type.as_str()) && w.contains("keeping the template")),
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
}
