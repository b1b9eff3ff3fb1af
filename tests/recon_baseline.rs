//! The template baseline end to end on a small capture built in the test: templates skinned to every
//! frame, exported, and read back.

use image::{GrayImage, RgbImage};
use recmv::body::{BodyModel, POSE_LEN, joint_index};
use recmv::camera::Camera;
use recmv::capture::{BodyModelId, BodySpec, Capture, CaptureFormat, Frame, LabelScheme};
use recmv::garment::{GarmentType, POSED_CLEARANCE};
use recmv::recon::{
    self, CancelToken, CollectProgress, MemoryCheckpoints, Preset, ProgressEvent, ReconOptions,
};

fn capture(frames: usize) -> Capture {
    let size = 96;
    let frames = (0..frames)
        .map(|i| {
            let mut pose = [0.0f32; POSE_LEN];
            // Upright in the camera frame (y down), facing the camera, turning a little every frame.
            pose[0] = std::f32::consts::PI;
            pose[joint_index("left_shoulder").unwrap() * 3 + 2] = -0.2 * i as f32;
            Frame {
                index: i,
                image: RgbImage::new(size, size),
                parsing: GrayImage::new(size, size),
                mask: None,
                pose,
                trans: [0.0, 0.0, 3.0 + 0.1 * i as f32],
                curve_labels: vec![],
            }
        })
        .collect();
    Capture {
        fps: 25.0,
        image_size: [size, size],
        camera: Camera::identity(80.0, 80.0, 48.0, 48.0),
        body: BodySpec {
            model: BodyModelId::OpenBodyV1,
            betas: [0.5, -0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        },
        scheme: LabelScheme::Atr,
        garments: vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        frames,
        format: CaptureFormat::Bundle,
    }
}

#[test]
fn baseline_poses_templates_with_the_body_and_exports_them() {
    let body = BodyModel::embedded().unwrap();
    let cap = capture(4);
    let progress = CollectProgress::default();
    let options = ReconOptions {
        garments: vec![],
        preset: Preset::Preview,
        template_only: false,
        sizes: None,
        dynamics_sizes: None,
    };
    let result = recon::run(
        &cap,
        &body,
        &options,
        &progress,
        &CancelToken::new(),
        &MemoryCheckpoints::default(),
    )
    .unwrap();
    assert_eq!(result.sequence.garments.len(), 2);
    let shaped = body.shaped(&cap.body.betas).unwrap();
    for (g, t) in result.sequence.garments.iter().zip(&result.templates) {
        assert_eq!(g.frames.len(), 4);
        assert_eq!(g.canonical, t.mesh.vertices);
        // The pants' waist does not move with the left shoulder: frame 0 and frame 3 differ only by the root
        // motion, a rigid transform, so pairwise distances of waist vertices are kept.
        if g.garment_type == GarmentType::LongPants {
            let posed0 = body.pose(&shaped, &cap.frames[0].pose, cap.frames[0].trans);
            let posed3 = body.pose(&shaped, &cap.frames[3].pose, cap.frames[3].trans);
            let waist = t.curve(recmv::garment::CurveName::UpperBottom).unwrap();
            let (a, b) = (waist[0] as usize, waist[waist.len() / 2] as usize);
            let d = |f: &Vec<[f32; 3]>| recmv::geometry::mesh::norm(recmv::geometry::mesh::sub(f[a], f[b]));
            assert!((d(&g.frames[0]) - d(&g.frames[3])).abs() < 1e-5);
            // And they move with the body: 10 cm further from the camera per frame.
            let z = |f: &Vec<[f32; 3]>| f.iter().map(|p| p[2]).sum::<f32>() / f.len() as f32;
            assert!((z(&g.frames[3]) - z(&g.frames[0]) - 0.3).abs() < 1e-3);
            let bz = |v: &Vec<[f32; 3]>| v.iter().map(|p| p[2]).sum::<f32>() / v.len() as f32;
            assert!((bz(&posed3.vertices) - bz(&posed0.vertices) - 0.3).abs() < 1e-3);
        }
    }
    let events = progress.0.lock().unwrap();
    let stages: Vec<&str> = events
        .iter()
        .filter_map(|e| {
            if let ProgressEvent::StageFinished { stage, .. } = e {
                Some(stage.as_str())
            } else {
                None
            }
        })
        .collect();
    // Blank parsing maps: no curves to fit, so the curve stage keeps the templates and says so.
    assert_eq!(stages, ["templates", "curves2d", "curves", "pose", "report"]);
    assert!(events.iter().any(|e| matches!(e, ProgressEvent::Warning { .. })));

    let dir = tempfile::tempdir().unwrap();
    let artifacts = recon::write_artifacts(&result, dir.path()).unwrap();
    let names: Vec<&str> = artifacts.iter().map(|a| a.name.as_str()).collect();
    for n in [
        "result.glb",
        "long_sleeve_upper.glb",
        "long_pants.glb",
        "canonical/long_sleeve_upper.obj",
        "meshes.zip",
        "report.json",
    ] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }
    let glb = recmv::export::read_glb(&std::fs::read(dir.path().join("result.glb")).unwrap()).unwrap();
    for (decoded, track) in glb.garments.iter().zip(&result.sequence.garments) {
        for (k, frame) in track.frames.iter().enumerate() {
            let worst = decoded.frames[k]
                .iter()
                .zip(frame)
                .map(|(a, b)| (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0f32, f32::max))
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-4, "frame {k} off by {worst}");
        }
    }
    // CI runs the Khronos validator on this real pipeline output.
    let artifacts_dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap()
        .join("test-artifacts");
    std::fs::create_dir_all(&artifacts_dir).unwrap();
    std::fs::copy(
        dir.path().join("result.glb"),
        artifacts_dir.join("baseline_result.glb"),
    )
    .unwrap();
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(report["frames"], 4);
}

#[test]
fn rest_pose_reproduces_the_template_and_checkpoints_resume() {
    let body = BodyModel::embedded().unwrap();
    let mut cap = capture(2);
    for f in &mut cap.frames {
        f.pose = [0.0; POSE_LEN];
        f.trans = [0.0; 3];
    }
    let checkpoints = MemoryCheckpoints::default();
    let options = ReconOptions {
        garments: vec![GarmentType::Skirt],
        preset: Preset::Preview,
        template_only: false,
        sizes: None,
        dynamics_sizes: None,
    };
    let first = recon::run(
        &cap,
        &body,
        &options,
        &recon::NoProgress,
        &CancelToken::new(),
        &checkpoints,
    )
    .unwrap();
    // Skinning at the rest pose is the identity; only where the skirt's waist hugs the body closer than
    // the posed clearance is a vertex pushed out, and then by at most that clearance.
    let g = &first.sequence.garments[0];
    let moved: Vec<f32> = g.frames[1]
        .iter()
        .zip(&g.canonical)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>().sqrt())
        .collect();
    let exact = moved.iter().filter(|&&d| d < 1e-5).count();
    assert!(
        exact * 10 >= moved.len() * 9,
        "{exact} of {} unmoved",
        moved.len()
    );
    assert!(moved.iter().all(|&d| d <= POSED_CLEARANCE + 1e-5));
    use recmv::recon::CheckpointStore;
    assert!(checkpoints.load("templates").is_some());
    let second = recon::run(
        &cap,
        &body,
        &options,
        &recon::NoProgress,
        &CancelToken::new(),
        &checkpoints,
    )
    .unwrap();
    assert_eq!(second.templates, first.templates);
}

#[test]
fn cancel_and_bad_outfits_stop_the_run() {
    let body = BodyModel::embedded().unwrap();
    let cap = capture(2);
    let cancel = CancelToken::new();
    cancel.cancel();
    let options = ReconOptions {
        garments: vec![],
        preset: Preset::Preview,
        template_only: false,
        sizes: None,
        dynamics_sizes: None,
    };
    let e = recon::run(
        &cap,
        &body,
        &options,
        &recon::NoProgress,
        &cancel,
        &MemoryCheckpoints::default(),
    )
    .unwrap_err();
    assert!(matches!(e, recon::ReconError::Cancelled));
    for garments in [
        vec![GarmentType::Dress, GarmentType::LongPants],
        vec![GarmentType::LongPants, GarmentType::Skirt],
        vec![GarmentType::Coat, GarmentType::Coat],
    ] {
        let options = ReconOptions {
            garments,
            preset: Preset::Preview,
            template_only: false,
            sizes: None,
            dynamics_sizes: None,
        };
        let e = recon::run(
            &cap,
            &body,
            &options,
            &recon::NoProgress,
            &CancelToken::new(),
            &MemoryCheckpoints::default(),
        );
        assert!(matches!(e, Err(recon::ReconError::Outfit { .. })));
    }
}
