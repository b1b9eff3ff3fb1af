//! The capture check on synthetic captures: correct ones pass with every frame's IoU over a measured floor,
//! and each mistake made on purpose (OpenGL extrinsics, an upside-down root, another video's poses,
//! absurd numbers) is refused with the right field and diagnosis. The contact sheet shows labels and outline.

use nalgebra::{UnitQuaternion, Vector3};
use recmv::body::BodyModel;
use recmv::capture::Capture;
use recmv::check::{self, CheckError, CheckOptions, CheckReport, Diagnosis, SheetOptions};
use recmv::garment::GarmentType;
use recmv::synth::{Motion, SynthOptions, generate};

/// The floor every frame of a correct capture stays above. Measured at 8 frames of 128 px, the lowest
/// frame of the three outfits below is 0.695 (the dress, dancing, with noise 1); the floor keeps a margin
/// under that and stays above the 0.6 at which the check calls a frame disagreeing.
const CORRECT_MIN_IOU: f64 = 0.65;

fn synth(garments: &[GarmentType], motion: Motion, seed: u64, noise: u8) -> Capture {
    let body = BodyModel::embedded().unwrap();
    let opts = SynthOptions {
        garments: garments.to_vec(),
        motion,
        frames: 8,
        size: 128,
        seed,
        noise,
    };
    generate(&body, &opts).unwrap().capture
}

fn run(capture: &Capture) -> Result<CheckReport, CheckError> {
    check::check(capture, &BodyModel::embedded().unwrap(), &CheckOptions::default())
}

fn refused(capture: &Capture) -> CheckReport {
    match run(capture) {
        Err(CheckError::Refused(report)) => *report,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

fn fields(report: &CheckReport) -> Vec<String> {
    report
        .problems
        .iter()
        .map(|p| format!("{}: {}", p.file, p.field.clone().unwrap_or_default()))
        .collect()
}

#[test]
fn correct_captures_pass_with_high_iou() {
    use GarmentType::*;
    let outfits: [(&[GarmentType], Motion, u64, u8); 3] = [
        (&[LongSleeveUpper, LongPants], Motion::Rotate, 1, 0),
        (&[ShortSleeveUpper, Skirt], Motion::Walk, 2, 1),
        (&[Dress], Motion::Dance, 3, 1),
    ];
    for (garments, motion, seed, noise) in outfits {
        let capture = synth(garments, motion, seed, noise);
        let report = run(&capture).unwrap_or_else(|e| panic!("{garments:?}: {e}"));
        let a = report.body_agreement.expect("agreement is measured");
        let ious: Vec<f64> = a.frames.iter().map(|f| f.iou).collect();
        let min = ious.iter().copied().fold(f64::INFINITY, f64::min);
        let worst_offset = a.frames.iter().filter_map(|f| f.offset_px).fold(0.0, f64::max);
        eprintln!(
            "{garments:?} {motion:?} noise {noise}: IoU min {min:.3} mean {:.3}, worst offset {worst_offset:.2} px",
            a.mean_iou
        );
        assert_eq!(a.frames.len(), 8);
        assert!(min >= CORRECT_MIN_IOU, "{garments:?}: {ious:?}");
        assert!(a.disagreeing_frames.is_empty());
        assert_eq!(a.diagnosis, None);
        // The body sits inside the clothes: centroids within a few pixels of 128 (6.2 for the dancing dress).
        assert!(worst_offset < 8.0, "{garments:?}: offset {worst_offset}");
        assert!(report.problems.is_empty());
    }
}

#[test]
fn opengl_extrinsics_are_a_flipped_camera_convention() {
    let mut capture = synth(
        &[GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Rotate,
        1,
        0,
    );
    // The synthetic world is the camera frame; an OpenGL camera looking at the same body is diag(1, -1, -1).
    capture.camera.rotation = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    let report = refused(&capture);
    let a = report.body_agreement.as_ref().unwrap();
    match &a.diagnosis {
        Some(Diagnosis::FlippedCameraConvention {
            frames_behind_camera,
            mean_iou_if_flipped,
        }) => {
            assert_eq!(*frames_behind_camera, 8);
            assert!(*mean_iou_if_flipped >= CORRECT_MIN_IOU, "{mean_iou_if_flipped}");
        }
        other => panic!("diagnosis {other:?}"),
    }
    assert_eq!(a.disagreeing_frames, (0..8).collect::<Vec<_>>());
    let f = fields(&report);
    assert_eq!(f[0], "capture.json: camera.world_to_camera");
    assert!(report.problems[0].message.contains("flipped camera convention"));
    // Then every frame's body is named behind the camera.
    assert_eq!(
        f[1..],
        (0..8)
            .map(|i| format!("capture.json: frames[{i}].trans"))
            .collect::<Vec<_>>()
    );
    assert!(report.problems[1].message.contains("behind the camera"));
}

#[test]
fn a_y_up_root_orientation_is_diagnosed_upside_down() {
    let mut capture = synth(
        &[GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Walk,
        2,
        0,
    );
    // A half turn about the camera's x axis composed onto each root orientation: the body stands on its head.
    let half_turn = UnitQuaternion::from_scaled_axis(Vector3::new(std::f32::consts::PI, 0.0, 0.0));
    for f in &mut capture.frames {
        let root = UnitQuaternion::from_scaled_axis(Vector3::new(f.pose[0], f.pose[1], f.pose[2]));
        let flipped = (half_turn * root).scaled_axis();
        f.pose[..3].copy_from_slice(flipped.as_slice());
    }
    let report = refused(&capture);
    let a = report.body_agreement.as_ref().unwrap();
    eprintln!(
        "upside down: IoU {:?}, diagnosis {:?}",
        a.frames
            .iter()
            .map(|f| (f.iou * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>(),
        a.diagnosis
    );
    match &a.diagnosis {
        Some(Diagnosis::UpsideDown { mean_iou_if_flipped }) => {
            assert!(*mean_iou_if_flipped >= CORRECT_MIN_IOU, "{mean_iou_if_flipped}")
        }
        other => panic!("diagnosis {other:?}"),
    }
    assert_eq!(fields(&report), vec!["capture.json: frames[*].pose"]);
    assert!(report.problems[0].message.contains("y-down/y-up"));
}

#[test]
fn poses_of_another_video_are_named() {
    let mut capture = synth(
        &[GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Rotate,
        1,
        0,
    );
    let other = synth(&[GarmentType::Dress], Motion::Dance, 9, 0);
    for (f, o) in capture.frames.iter_mut().zip(&other.frames) {
        f.pose = o.pose;
        f.trans = o.trans;
    }
    capture.body.betas = other.body.betas;
    let report = refused(&capture);
    let a = report.body_agreement.as_ref().unwrap();
    eprintln!(
        "another video: IoU {:?}, diagnosis {:?}",
        a.frames
            .iter()
            .map(|f| (f.iou * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>(),
        a.diagnosis
    );
    assert!(
        matches!(a.diagnosis, Some(Diagnosis::OtherPoses { .. })),
        "{:?}",
        a.diagnosis
    );
    assert!(a.disagreeing_frames.len() > 4);
    assert_eq!(fields(&report)[0], "capture.json: frames[*].pose");
    assert!(
        report.problems[0]
            .message
            .contains("another person or another video")
    );
}

#[test]
fn absurd_numbers_are_refused_by_field() {
    let good = synth(
        &[GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Rotate,
        1,
        0,
    );
    let mut c = good.clone();
    c.body.betas[3] = 1e9;
    let r = refused(&c);
    assert_eq!(fields(&r), vec!["capture.json: body.betas[3]"]);
    assert_eq!(r.body_agreement, None);

    let mut c = good.clone();
    c.camera.fx = 1e300;
    assert_eq!(fields(&refused(&c)), vec!["capture.json: camera.fx"]);

    let mut c = good.clone();
    c.frames[4].pose[3] = 45.0; // degrees
    assert_eq!(fields(&refused(&c)), vec!["capture.json: frames[4].pose[3]"]);

    // One frame's body 3 m behind the camera, another's 10 m to the side: both named, the rest agree.
    let mut c = good.clone();
    c.frames[2].trans[2] -= 3.0 + 2.0 * good.frames[2].trans[2];
    c.frames[5].trans[0] += 10.0;
    let r = refused(&c);
    assert_eq!(
        fields(&r),
        vec!["capture.json: frames[2].trans", "capture.json: frames[5].trans"]
    );
    assert!(
        r.problems[0].message.contains("behind the camera"),
        "{}",
        r.problems[0]
    );
    assert!(
        r.problems[1].message.contains("entirely outside"),
        "{}",
        r.problems[1]
    );
    let a = r.body_agreement.unwrap();
    assert_eq!(a.disagreeing_frames, vec![2, 5]);
    assert_eq!(a.diagnosis, None);
}

#[test]
fn contact_sheet_shows_labels_and_the_outline() {
    let capture = synth(
        &[GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Rotate,
        1,
        0,
    );
    let body = BodyModel::embedded().unwrap();
    let options = SheetOptions {
        frames: 4,
        tile: 64,
        columns: 2,
    };
    let sheet = check::contact_sheet(&capture, &body, &options).unwrap();
    // Two by two tiles of 64 px with 4 px gaps.
    assert_eq!(sheet.dimensions(), (4 + 2 * 68, 4 + 2 * 68));
    let white = sheet.pixels().filter(|p| p.0 == [255, 255, 255]).count();
    assert!(white > 4 * 100, "outline pixels: {white}");
    let png = check::png_bytes(&sheet).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let back = image::load_from_memory(&png).unwrap().to_rgb8();
    assert_eq!(back, sheet);
}
