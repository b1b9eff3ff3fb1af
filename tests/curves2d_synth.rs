//! 2D curve extraction against the true visible curves of small synthetic captures: every visible
//! curve is found, hems and pant hems are accurate, the template prior finds the silhouette stretches
//! of necklines and cuffs and drops the outlines of what hides them, and cuffs keep their sides when
//! the subject turns.

use recmv::body::BodyModel;
use recmv::garment::{CurveName, GarmentType};
use recmv::recon::curves2d::{
    CurveScore, ExtractOptions, TemplateGuide, evaluate, extract_frame, project_joints, truth_curves,
};
use recmv::synth::{Motion, Synth, SynthOptions, generate};

/// Recall/precision tolerance at noise 0: half a pixel of quantization on each side plus the truth's
/// chords between boundary vertices, with margin.
const TOLERANCE: f32 = 3.0;

fn capture(garments: &[GarmentType], motion: Motion, frames: usize) -> (BodyModel, Synth) {
    let body = BodyModel::embedded().unwrap();
    let s = generate(
        &body,
        &SynthOptions {
            garments: garments.to_vec(),
            motion,
            frames,
            size: 256,
            seed: 3,
            noise: 0,
        },
    )
    .unwrap();
    (body, s)
}

/// How a capture's curves are extracted: as the pipeline does (guided by the projected templates,
/// which know where they are hidden), guided by templates that ignore occlusion, or from labels and
/// joints alone.
#[derive(Clone, Copy, PartialEq)]
enum Guide {
    Full,
    SeeThrough,
    Bare,
}

/// Per-frame scores of every frame of a capture.
fn scores_with(body: &BodyModel, s: &Synth, guide_kind: Guide) -> Vec<CurveScore> {
    let garments = &s.options.garments;
    let shaped = body.shaped(&s.capture.body.betas).unwrap();
    let guide = TemplateGuide::new(body, &shaped, garments).unwrap();
    s.capture
        .frames
        .iter()
        .zip(&s.frames)
        .map(|(f, t)| {
            let joints = project_joints(body, &shaped, &s.capture.camera, f);
            let options = ExtractOptions::default();
            let prior = match guide_kind {
                Guide::Bare => Vec::new(),
                Guide::Full => guide.prior(body, &shaped, &s.capture.camera, f),
                Guide::SeeThrough => guide
                    .prior(body, &shaped, &s.capture.camera, f)
                    .into_iter()
                    .map(|c| {
                        let all = vec![true; c.points.len()];
                        c.with_visibility(all)
                    })
                    .collect(),
            };
            let ex = extract_frame(f, s.capture.scheme, garments, &joints, &prior, &options);
            evaluate(&ex, &truth_curves(&t.curves2d, garments), TOLERANCE)
        })
        .collect()
}

fn scores(body: &BodyModel, s: &Synth) -> Vec<CurveScore> {
    scores_with(body, s, Guide::Full)
}

#[test]
fn stretches_the_templates_hide_are_not_taken_for_the_curve() {
    // A turn with side views, where a shoulder seen from below hides the near side of the neckline and
    // its outline against the neck looks like one.
    let outfit = [GarmentType::LongSleeveUpper, GarmentType::LongPants];
    let (body, s) = capture(&outfit, Motion::Rotate, 12);
    let full = CurveScore::combine(&scores_with(&body, &s, Guide::Full));
    let see_through = CurveScore::combine(&scores_with(&body, &s, Guide::SeeThrough));
    for name in [CurveName::Neck, CurveName::LeftCuff, CurveName::RightCuff] {
        let (f, t) = (*full.curve(name).unwrap(), *see_through.curve(name).unwrap());
        eprintln!(
            "{name}: recall {:.3} -> {:.3}, precision {:.3} -> {:.3}",
            t.recall(),
            f.recall(),
            t.precision(),
            f.precision()
        );
        assert!(f.recall() >= t.recall() - 0.01, "{name}: {t:?} -> {f:?}");
        assert!(f.precision() >= t.precision() - 0.005, "{name}: {t:?} -> {f:?}");
    }
    let neck = |sc: &CurveScore| *sc.curve(CurveName::Neck).unwrap();
    assert!(
        neck(&full).precision() >= neck(&see_through).precision() + 0.03,
        "{:?} -> {:?}",
        neck(&see_through),
        neck(&full)
    );
}

#[test]
fn the_template_prior_finds_necklines_and_cuffs_along_the_silhouette() {
    let outfit = [GarmentType::LongSleeveUpper, GarmentType::LongPants];
    let (body, s) = capture(&outfit, Motion::Rotate, 6);
    let guided = CurveScore::combine(&scores_with(&body, &s, Guide::Full));
    let bare = CurveScore::combine(&scores_with(&body, &s, Guide::Bare));
    let neck = |sc: &CurveScore| *sc.curve(CurveName::Neck).unwrap();
    let (g, b) = (neck(&guided), neck(&bare));
    eprintln!(
        "neck recall {:.3} -> {:.3}, precision {:.3} -> {:.3}",
        b.recall(),
        g.recall(),
        b.precision(),
        g.precision()
    );
    assert!(g.recall() >= b.recall() + 0.1, "{b:?} -> {g:?}");
    assert!(g.precision() >= 0.85, "{g:?}");
    // Hems are left to their rules.
    for name in [CurveName::UpperBottom, CurveName::BottomCurve] {
        assert_eq!(guided.curve(name), bare.curve(name), "{name}");
    }
}

#[test]
fn every_visible_curve_is_found_and_hems_are_accurate() {
    let outfit = [GarmentType::LongSleeveUpper, GarmentType::LongPants];
    let (body, s) = capture(&outfit, Motion::Rotate, 6);
    let per_frame = scores(&body, &s);
    for (f, sc) in per_frame.iter().enumerate() {
        for c in &sc.per_curve {
            if c.true_length > 6.0 {
                assert!(
                    c.extracted_length > 0.0,
                    "frame {f}: {} is visible but not found",
                    c.curve
                );
            }
        }
    }
    let all = CurveScore::combine(&per_frame);
    eprintln!(
        "mean {:.2} px, recall {:.3}, precision {:.3}",
        all.mean_distance_px, all.recall_by_length, all.precision_by_length
    );
    assert!(all.mean_distance_px <= 1.5, "{}", all.mean_distance_px);
    assert!(all.precision_by_length >= 0.9, "{}", all.precision_by_length);
    assert!(all.recall_by_length >= 0.9, "{}", all.recall_by_length);
    for name in [CurveName::UpperBottom, CurveName::LeftPant, CurveName::RightPant] {
        let c = all.curve(name).unwrap();
        eprintln!(
            "{name}: mean {:.2} recall {:.3} precision {:.3}",
            c.mean_distance_px(),
            c.recall(),
            c.precision()
        );
        assert!(c.mean_distance_px() <= 1.0, "{name}: {}", c.mean_distance_px());
        assert!(c.recall() >= 0.9 && c.precision() >= 0.9, "{name}: {c:?}");
    }
    // The neckline's and cuffs' truth includes their back halves seen over the garment's own inside,
    // which no label boundary shows; a cuff is a few pixels at this size (measured: recall 0.90,
    // precision 0.74-0.79; the 512-pixel benchmark is where the targets are measured).
    for name in [CurveName::Neck, CurveName::LeftCuff, CurveName::RightCuff] {
        let c = all.curve(name).unwrap();
        eprintln!(
            "{name}: mean {:.2} recall {:.3} precision {:.3}",
            c.mean_distance_px(),
            c.recall(),
            c.precision()
        );
        assert!(c.recall() >= 0.85 && c.precision() >= 0.7, "{name}: {c:?}");
    }
}

#[test]
fn a_skirt_and_a_dress_hem_are_found_against_legs_and_background() {
    for outfit in [
        vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt],
        vec![GarmentType::Dress],
    ] {
        let (body, s) = capture(&outfit, Motion::Walk, 4);
        let all = CurveScore::combine(&scores(&body, &s));
        let hem = all.curve(CurveName::BottomCurve).unwrap();
        eprintln!(
            "{outfit:?} hem: mean {:.2} recall {:.3} precision {:.3}",
            hem.mean_distance_px(),
            hem.recall(),
            hem.precision()
        );
        assert!(hem.mean_distance_px() <= 1.0);
        assert!(hem.recall() >= 0.9 && hem.precision() >= 0.95, "{hem:?}");
    }
}

#[test]
fn cuffs_keep_their_sides_when_the_subject_faces_away() {
    let outfit = [GarmentType::LongSleeveUpper, GarmentType::LongPants];
    // Seven frames of a full turn: frame 3 is half way, the subject's back to the camera.
    let (body, s) = capture(&outfit, Motion::Rotate, 7);
    let yaw = recmv::synth::root_yaw(s.truth.frames[3].pose[..3].try_into().unwrap());
    let turn = (yaw.rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI).abs();
    assert!(turn < 0.3, "frame 3 faces away: yaw {yaw}");
    let garments = &s.options.garments;
    let shaped = body.shaped(&s.capture.body.betas).unwrap();
    let frame = &s.capture.frames[3];
    let joints = project_joints(&body, &shaped, &s.capture.camera, frame);
    let prior =
        TemplateGuide::new(&body, &shaped, garments)
            .unwrap()
            .prior(&body, &shaped, &s.capture.camera, frame);
    let ex = extract_frame(
        frame,
        s.capture.scheme,
        garments,
        &joints,
        &prior,
        &ExtractOptions::default(),
    );
    let truth = truth_curves(&s.frames[3].curves2d, garments);
    let sc = evaluate(&ex, &truth, TOLERANCE);
    // The same extraction with the names swapped: what a left/right mix-up would score.
    let mut swapped = ex.clone();
    for (c, _) in &mut swapped.curves {
        *c = match *c {
            CurveName::LeftCuff => CurveName::RightCuff,
            CurveName::RightCuff => CurveName::LeftCuff,
            o => o,
        };
    }
    let wrong = evaluate(&swapped, &truth, TOLERANCE);
    for name in [CurveName::LeftCuff, CurveName::RightCuff] {
        let (c, w) = (sc.curve(name).unwrap(), wrong.curve(name).unwrap());
        assert!(c.true_length > 5.0 && c.extracted_length > 5.0, "{name}: {c:?}");
        assert!(
            c.precision() >= 0.9 && c.mean_distance_px() <= 1.5,
            "{name}: {c:?}"
        );
        assert!(w.precision() < 0.1, "{name} swapped: {w:?}");
    }
    // Facing away, the subject's left hand is on the image's left.
    let mean_x = |name: CurveName| {
        let pts: Vec<[f32; 2]> = ex.get(name).unwrap().iter().flatten().copied().collect();
        pts.iter().map(|p| p[0]).sum::<f32>() / pts.len() as f32
    };
    assert!(mean_x(CurveName::LeftCuff) < mean_x(CurveName::RightCuff));
}
