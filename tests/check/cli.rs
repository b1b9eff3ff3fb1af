//! `recmv check` as a user runs it: a synthetic capture prints its summary and body agreement, writes the
//! contact sheet and exits 0; a capture the service would refuse prints the field and exits non-zero.

use std::process::Command;

use recmv::body::BodyModel;
use recmv::synth::{SynthOptions, generate, write};

fn recmv_check(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_recmv"))
        .arg("check")
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn check_prints_the_summary_and_refuses_what_the_service_would() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good");
    let opts = SynthOptions {
        frames: 4,
        size: 96,
        seed: 4,
        ..SynthOptions::default()
    };
    let synth = generate(&BodyModel::embedded().unwrap(), &opts).unwrap();
    write(&synth, &good).unwrap();
    let sheet = dir.path().join("sheet.png");
    let (ok, stdout, stderr) = recmv_check(&[good.to_str().unwrap(), "--out", sheet.to_str().unwrap()]);
    assert!(ok, "{stdout}\n{stderr}");
    for want in [
        "4 frames of 96x96",
        "upper-clothes",
        "suggested garments:",
        "body agreement: mean IoU",
        "problems: none",
    ] {
        assert!(stdout.contains(want), "missing {want:?} in:\n{stdout}");
    }
    // One line per frame in the agreement table.
    let rows = stdout
        .lines()
        .skip_while(|l| !l.contains("frame    IoU"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .count();
    assert_eq!(rows, 4, "{stdout}");
    let png = image::open(&sheet).unwrap();
    assert_eq!((png.width(), png.height()), (4 + 3 * 100, 4 + 2 * 100));

    let mut bad = synth.capture.clone();
    bad.frames[2].pose[3] = 90.0;
    let bad_dir = dir.path().join("bad");
    recmv::capture::write_bundle(&bad, &bad_dir).unwrap();
    let (ok, stdout, stderr) = recmv_check(&[bad_dir.to_str().unwrap()]);
    assert!(!ok, "{stdout}");
    assert!(
        stdout.contains("capture.json: frames[2].pose[3]: joint 1"),
        "{stdout}"
    );
    assert!(
        stderr.contains("the service would refuse this capture (1 problem)"),
        "{stderr}"
    );

    let (ok, stdout, _) = recmv_check(&[bad_dir.to_str().unwrap(), "--json"]);
    assert!(!ok);
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["refused"], true);
    assert_eq!(v["check"]["problems"][0]["field"], "frames[2].pose[3]");
    assert_eq!(v["summary"]["frames"], 4);
}
