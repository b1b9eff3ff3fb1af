//! The written synthetic bundle: it loads as a capture with the true numbers, gt/ is complete, output is
//! byte-identical for a seed and differs between seeds, and a rotate capture turns once around.

use std::collections::HashSet;
use std::path::Path;

use recmv::body::BodyModel;
use recmv::capture::{Limits, load};
use recmv::export::read_obj;
use recmv::garment::GarmentType;
use recmv::synth::{Motion, SynthOptions, generate, root_yaw, write};

fn options(seed: u64) -> SynthOptions {
    SynthOptions {
        frames: 6,
        size: 128,
        seed,
        ..SynthOptions::default()
    }
}

fn write_to(dir: &Path, opts: &SynthOptions) -> recmv::synth::Synth {
    let body = BodyModel::embedded().unwrap();
    let synth = generate(&body, opts).unwrap();
    write(&synth, dir).unwrap();
    synth
}

fn read(dir: &Path, file: &str) -> Vec<u8> {
    std::fs::read(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"))
}

#[test]
fn bundle_loads_with_true_numbers_and_gt_is_complete_and_reproducible() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let c = tempfile::tempdir().unwrap();
    let synth = write_to(a.path(), &options(11));
    write_to(b.path(), &options(11));
    write_to(c.path(), &options(12));

    let capture = load(a.path(), &Limits::default()).unwrap();
    assert_eq!(capture.frames.len(), 6);
    assert_eq!(capture.image_size, [128, 128]);
    assert_eq!(
        capture.garments,
        vec![GarmentType::LongSleeveUpper, GarmentType::LongPants]
    );
    assert_eq!(capture.body.betas, synth.truth.betas);
    let mut labels = HashSet::new();
    for (i, f) in capture.frames.iter().enumerate() {
        assert_eq!(f.image.dimensions(), (128, 128));
        assert_eq!(
            f.pose.to_vec(),
            synth.truth.frames[i].pose,
            "frame {i}: noise 0 writes the true pose"
        );
        assert_eq!(f.trans, synth.truth.frames[i].trans);
        labels.extend(f.parsing.as_raw().iter().copied());
        // The mask is exactly the labelled foreground.
        let mask = f.mask.as_ref().unwrap();
        assert!(
            mask.as_raw()
                .iter()
                .zip(f.parsing.as_raw())
                .all(|(&m, &l)| (m > 0) == (l > 0))
        );
    }
    // Background, hair, upper-clothes, pants, shoes, face, arms; every label valid ATR.
    for l in [0u8, 2, 4, 6, 11, 14, 15] {
        assert!(labels.contains(&l), "label {l} missing from {labels:?}");
    }
    assert!(labels.iter().all(|&l| l <= 17));
    assert!(
        !labels.contains(&5) && !labels.contains(&7),
        "no skirt or dress worn"
    );

    for g in ["long_sleeve_upper", "long_pants"] {
        let canonical = read_obj(&read(a.path(), &format!("gt/canonical/{g}.obj"))[..]).unwrap();
        for f in 0..6 {
            let m = read_obj(&read(a.path(), &format!("gt/meshes/{g}_{f:06}.obj"))[..]).unwrap();
            assert_eq!(m.faces, canonical.faces, "{g} frame {f}: fixed topology");
        }
    }
    let curves3d: serde_json::Value = serde_json::from_slice(&read(a.path(), "gt/curves3d.json")).unwrap();
    let neck = &curves3d["garments"]["long_sleeve_upper"]["neck"];
    let n = neck["vertices"].as_array().unwrap().len();
    assert!(n > 20);
    assert_eq!(neck["canonical"].as_array().unwrap().len(), n);
    assert_eq!(neck["frames"].as_array().unwrap().len(), 6);
    assert_eq!(neck["frames"][5].as_array().unwrap().len(), n);
    assert!(curves3d["garments"]["long_pants"]["left_pant"].is_object());
    let c2: serde_json::Value = serde_json::from_slice(&read(a.path(), "gt/curves2d/000003.json")).unwrap();
    assert_eq!(c2["frame"], 3);
    assert!(c2["garments"]["long_sleeve_upper"]["left_cuff"].is_array());
    let truth: serde_json::Value = serde_json::from_slice(&read(a.path(), "gt/truth.json")).unwrap();
    assert_eq!(truth["seed"], 11);
    assert_eq!(truth["options"]["motion"], "rotate");
    assert_eq!(truth["frames"].as_array().unwrap().len(), 6);
    assert_eq!(truth["frames"][0]["pose"].as_array().unwrap().len(), 72);
    assert_eq!(truth["garments"][0]["type"], "long_sleeve_upper");

    for file in [
        "capture.json",
        "frames/000002.png",
        "parsing/000004.png",
        "gt/meshes/long_pants_000003.obj",
        "gt/curves2d/000001.json",
        "gt/truth.json",
    ] {
        assert_eq!(
            read(a.path(), file),
            read(b.path(), file),
            "{file} differs for the same seed"
        );
    }
    for file in [
        "capture.json",
        "frames/000002.png",
        "gt/meshes/long_pants_000003.obj",
    ] {
        assert_ne!(
            read(a.path(), file),
            read(c.path(), file),
            "{file} equal for different seeds"
        );
    }
}

#[test]
fn a_rotate_capture_turns_the_root_once_around() {
    let body = BodyModel::embedded().unwrap();
    let opts = SynthOptions {
        frames: 9,
        size: 64,
        seed: 4,
        motion: Motion::Rotate,
        ..SynthOptions::default()
    };
    let synth = generate(&body, &opts).unwrap();
    let yaws: Vec<f64> = synth
        .capture
        .frames
        .iter()
        .map(|f| root_yaw([f.pose[0], f.pose[1], f.pose[2]]))
        .collect();
    let mut total = 0.0;
    for w in yaws.windows(2) {
        let mut d = w[1] - w[0];
        while d > std::f64::consts::PI {
            d -= std::f64::consts::TAU;
        }
        while d < -std::f64::consts::PI {
            d += std::f64::consts::TAU;
        }
        // Steady: each step is an eighth of a turn.
        assert!((d.abs() - std::f64::consts::TAU / 8.0).abs() < 1e-3, "{d}");
        total += d;
    }
    assert!(
        (total.abs().to_degrees() - 360.0).abs() < 0.1,
        "{}",
        total.to_degrees()
    );
    // A-pose: the arms hang 50-60 degrees below the T-pose's horizontal, and only the root turns.
    for f in &synth.capture.frames {
        let l_shoulder = 16 * 3 + 2;
        assert!(
            (-60.5..=-49.5).contains(&f.pose[l_shoulder].to_degrees()),
            "{}",
            f.pose[l_shoulder]
        );
        assert_eq!(f.pose[3..], synth.capture.frames[0].pose[3..]);
        assert_eq!(f.trans, synth.capture.frames[0].trans);
    }
    // The person stands 2.5-3 m away, whole body in view.
    let z =
        synth.frames[0].body_vertices.iter().map(|p| p[2]).sum::<f32>() / synth.shaped.vertices.len() as f32;
    assert!((2.4..=3.1).contains(&z), "{z}");
    let cam = &synth.capture.camera;
    for fr in &synth.frames {
        for p in &fr.body_vertices {
            let [u, v] = cam.project(*p).unwrap();
            assert!(u > 0.0 && v > 0.0 && u < 63.0 && v < 63.0);
        }
    }
}
