//! The full pipeline on small synthetic captures: curves are extracted and fitted, templates aligned, a
//! re-run resumes from the curve stage's checkpoint, a wrong curve is held by the job's mask check, and
//! the curves written are the meshes' boundaries in every frame, however the garments were listed.

use recmv::body::BodyModel;
use recmv::garment::{CurveName, GarmentType};
use recmv::geometry::Mesh;
use recmv::metrics::curves::{mean_distance_to_loop, read_curves};
use recmv::recon::curves2d::truth_curves;
use recmv::recon::{
    self, CancelToken, CheckpointStore, CollectProgress, MemoryCheckpoints, Preset, ProgressEvent,
    ReconOptions,
};
use recmv::synth::{Motion, Synth, SynthOptions, generate};

/// Six rotate frames at 192x192 of a long-sleeved top and long pants, and the preview options for them.
fn small_capture() -> (BodyModel, Synth, ReconOptions) {
    capture_of(
        vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Rotate,
        6,
    )
}

/// `frames` frames at 192x192 of `garments` in `motion`, and the preview options for them.
fn capture_of(garments: Vec<GarmentType>, motion: Motion, frames: usize) -> (BodyModel, Synth, ReconOptions) {
    let body = BodyModel::embedded().unwrap();
    let synth = generate(
        &body,
        &SynthOptions {
            garments: garments.clone(),
            motion,
            frames,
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
        sizes: None,
        dynamics_sizes: None,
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
    // A checkpoint of another layout version is not restored: the stage fits again.
    let mut saved: serde_json::Value = serde_json::from_slice(&checkpoints.load("curves").unwrap()).unwrap();
    saved["version"] = 1.into();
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
    // Nothing shows the pants' waist under the shirt, and the template has it more than the cover above
    // the shirt's hem: it stays where the template has it.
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

/// Largest distance (metres) from a point of `points` to the closed polyline `curve`.
fn farthest_from(points: &[[f32; 3]], curve: &[[f32; 3]]) -> f64 {
    points
        .iter()
        .map(|p| mean_distance_to_loop(std::slice::from_ref(p), curve).unwrap())
        .fold(0.0, f64::max)
}

/// One run of the pipeline without checkpoints to resume from.
fn run_afresh(body: &BodyModel, synth: &Synth, options: &ReconOptions) -> recon::ReconResult {
    recon::run(
        &synth.capture,
        body,
        options,
        &CollectProgress::default(),
        &CancelToken::new(),
        &MemoryCheckpoints::default(),
    )
    .unwrap()
}

/// Runs the pipeline on `garments` in `motion`, writes its artifacts and checks that every boundary loop
/// of every garment mesh, canonical and in each frame, lies on one curve of that garment in curves.json
/// (within 1 mm), and that each written curve is one of those loops.
fn written_curves_lie_on_the_mesh_boundaries(garments: Vec<GarmentType>, motion: Motion) {
    let (body, synth, options) = capture_of(garments, motion, 8);
    let result = run_afresh(&body, &synth, &options);
    assert!(!result.curves.is_empty());
    // Every alignment solve converged (the report says how each went).
    for g in &result.report.garments {
        assert!(
            g.alignment.is_none_or(|s| s.converged),
            "{}: {:?}",
            g.name,
            g.alignment
        );
    }
    let dir = tempfile::tempdir().unwrap();
    recon::write_artifacts(&result, dir.path()).unwrap();
    let written = read_curves(&dir.path().join("curves.json")).unwrap();
    let frames = synth.capture.frames.len();
    for (track, template) in result.sequence.garments.iter().zip(&result.templates) {
        let curves = &written.garments[&track.name];
        let loops = Mesh::new(track.canonical.clone(), track.faces.clone())
            .boundary_loops()
            .unwrap();
        assert_eq!(
            loops.len(),
            curves.len(),
            "{}: loops vs written curves",
            track.name
        );
        assert_eq!(track.canonical, template.mesh.vertices);
        for (name, curve) in curves {
            assert_eq!(curve.frames.len(), frames, "{} {name}", track.name);
        }
        // Frame index None is the canonical mesh.
        for f in std::iter::once(None).chain((0..frames).map(Some)) {
            let vertices = f.map_or(&track.canonical, |f| &track.frames[f]);
            for lp in &loops {
                let points: Vec<[f32; 3]> = lp.iter().map(|&v| vertices[v as usize]).collect();
                let (name, off) = curves
                    .iter()
                    .map(|(name, c)| {
                        let curve = f.map_or(&c.canonical, |f| &c.frames[f]);
                        (
                            name,
                            farthest_from(&points, curve).max(farthest_from(curve, &points)),
                        )
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap();
                assert!(
                    off <= 1e-3,
                    "{} {name}, frame {f:?}: {:.1} mm off",
                    track.name,
                    off * 1e3
                );
            }
        }
    }
}

#[test]
fn a_skirt_hem_is_written_where_the_hanging_mesh_ends() {
    written_curves_lie_on_the_mesh_boundaries(
        vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt],
        Motion::Walk,
    );
}

#[test]
fn pant_hems_are_written_where_the_pants_end() {
    written_curves_lie_on_the_mesh_boundaries(
        vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Walk,
    );
}

/// However the garments are listed, the stages get them upper before bottom (their results depend on
/// the order on some captures), so the same capture and outfit give the same result.
#[test]
fn garments_listed_in_any_order_give_the_same_result() {
    let (body, synth, options) = small_capture();
    let run = |garments: Vec<GarmentType>| {
        let options = ReconOptions {
            garments,
            ..options.clone()
        };
        run_afresh(&body, &synth, &options)
    };
    let listed = run(vec![GarmentType::LongSleeveUpper, GarmentType::LongPants]);
    let reversed = run(vec![GarmentType::LongPants, GarmentType::LongSleeveUpper]);
    let order: Vec<GarmentType> = reversed
        .sequence
        .garments
        .iter()
        .map(|g| g.garment_type)
        .collect();
    assert_eq!(order, [GarmentType::LongSleeveUpper, GarmentType::LongPants]);
    assert!(
        listed.templates == reversed.templates,
        "the aligned templates differ"
    );
    assert!(listed.sequence == reversed.sequence, "the posed meshes differ");
    assert!(listed.curves == reversed.curves, "the curves differ");
}
