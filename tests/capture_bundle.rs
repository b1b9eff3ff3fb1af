//! Capture bundles: write_bundle -> load round trips (folder, zip, tar.gz), validation problems, unsafe
//! archives and size caps.

use std::fs::File;
use std::io::Write;
use std::path::Path;

use image::{GrayImage, Luma, Rgb, RgbImage};
use recmv::camera::Camera;
use recmv::capture::{
    BodyModelId, BodySpec, Capture, CaptureError, CaptureFormat, CurveLabel, Frame, LabelScheme, Limits,
    Problem, load, write_bundle,
};
use recmv::garment::GarmentType;
use serde_json::{Value, json};
use zip::write::SimpleFileOptions;

const W: u32 = 32;
const H: u32 = 24;

fn sample_capture(frames: usize) -> Capture {
    let camera = Camera::from_world_to_camera_4x4(
        40.0,
        41.5,
        15.5,
        11.5,
        [
            [0.0, -1.0, 0.0, 0.1],
            [1.0, 0.0, 0.0, -0.2],
            [0.0, 0.0, 1.0, 3.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
    )
    .unwrap();
    let frames = (0..frames)
        .map(|i| Frame {
            index: i,
            image: RgbImage::from_fn(W, H, |x, y| Rgb([(x * 7 + i as u32) as u8, (y * 9) as u8, 200])),
            parsing: GrayImage::from_fn(W, H, |x, y| Luma([((x / 4 + y / 6 + i as u32) % 18) as u8])),
            mask: (i != 1).then(|| GrayImage::from_fn(W, H, |x, _| Luma([if x > 8 { 255 } else { 0 }]))),
            pose: std::array::from_fn(|k| 0.01 * k as f32 - 0.3 + 0.1 * i as f32),
            trans: [0.1 * i as f32, -0.25, 2.5],
            curve_labels: if i == 2 {
                vec![CurveLabel {
                    label: "neck".into(),
                    points: vec![[1.5, 2.0], [10.25, 3.0]],
                }]
            } else {
                Vec::new()
            },
        })
        .collect();
    Capture {
        fps: 25.0,
        image_size: [W, H],
        camera,
        body: BodySpec {
            model: BodyModelId::OpenBodyV1,
            betas: [0.5, -0.25, 0.125, 0.0, 1.0, -1.0, 0.3, 0.0, 0.0, 2.0],
        },
        scheme: LabelScheme::Atr,
        garments: vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        frames,
        format: CaptureFormat::Bundle,
    }
}

fn files_under(root: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().replace('\\', "/");
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn zip_dir(root: &Path, out: &Path, prefix: &str) {
    let mut zip = zip::ZipWriter::new(File::create(out).unwrap());
    let opts = SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (rel, bytes) in files_under(root) {
        zip.start_file(format!("{prefix}{rel}"), opts).unwrap();
        zip.write_all(&bytes).unwrap();
    }
    zip.finish().unwrap();
}

fn tar_gz_dir(root: &Path, out: &Path, prefix: &str) {
    let gz = flate2::write::GzEncoder::new(File::create(out).unwrap(), flate2::Compression::fast());
    let mut tar = tar::Builder::new(gz);
    // As `git archive` writes: a pax global header first.
    let comment = b"52 comment=0123456789abcdef0123456789abcdef01234567\n";
    let mut global = tar::Header::new_ustar();
    global.set_entry_type(tar::EntryType::XGlobalHeader);
    global.set_path("pax_global_header").unwrap();
    global.set_size(comment.len() as u64);
    global.set_cksum();
    tar.append(&global, &comment[..]).unwrap();
    for (rel, bytes) in files_under(root) {
        let mut header = tar::Header::new_gnu();
        header.set_size(bytes.len() as u64);
        header.set_mode(0o644);
        header.set_cksum();
        tar.append_data(&mut header, format!("{prefix}{rel}"), bytes.as_slice())
            .unwrap();
    }
    tar.into_inner().unwrap().finish().unwrap();
}

fn written(frames: usize) -> (tempfile::TempDir, Capture) {
    let dir = tempfile::tempdir().unwrap();
    let capture = sample_capture(frames);
    write_bundle(&capture, dir.path()).unwrap();
    (dir, capture)
}

#[test]
fn round_trip_folder_zip_and_tar_gz() {
    let (dir, capture) = written(3);
    let folder = load(dir.path(), &Limits::default()).unwrap();
    assert_eq!(folder, capture);
    assert!(folder.frames[1].mask.is_none() && folder.frames[0].mask.is_some());

    let archives = tempfile::tempdir().unwrap();
    let zip = archives.path().join("capture.zip");
    zip_dir(dir.path(), &zip, "");
    assert_eq!(load(&zip, &Limits::default()).unwrap(), capture);

    let tgz = archives.path().join("capture.tgz");
    tar_gz_dir(dir.path(), &tgz, "./");
    assert_eq!(load(&tgz, &Limits::default()).unwrap(), capture);

    // One top-level folder, as when a folder is zipped; macOS clutter beside it is ignored.
    let nested = archives.path().join("nested.zip");
    zip_dir(dir.path(), &nested, "my-capture/");
    assert_eq!(load(&nested, &Limits::default()).unwrap(), capture);
    let nested_tgz = archives.path().join("nested.tar.gz");
    tar_gz_dir(dir.path(), &nested_tgz, "my-capture/");
    assert_eq!(load(&nested_tgz, &Limits::default()).unwrap(), capture);

    // A folder holding the bundle one level down.
    let outer = tempfile::tempdir().unwrap();
    std::fs::rename(dir.path(), outer.path().join("inner")).unwrap();
    assert_eq!(load(outer.path(), &Limits::default()).unwrap(), capture);
}

#[test]
fn the_design_md_example_loads_with_identity_camera() {
    let (dir, capture) = written(2);
    let path = dir.path().join("capture.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    v["camera"].as_object_mut().unwrap().remove("world_to_camera");
    v["format"] = json!("recmv-capture/1");
    std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
    let loaded = load(dir.path(), &Limits::default()).unwrap();
    assert_eq!(loaded.camera, Camera::identity(40.0, 41.5, 15.5, 11.5));
    assert_eq!(loaded.frames, capture.frames);
}

fn edit_json(dir: &Path, f: impl FnOnce(&mut Value)) {
    let path = dir.join("capture.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

fn problems(dir: &Path, limits: &Limits) -> Vec<Problem> {
    match load(dir, limits) {
        Err(CaptureError::Invalid(p)) => p,
        other => panic!("expected Invalid, got {other:?}"),
    }
}

fn has(problems: &[Problem], file: &str, field: Option<&str>, message_part: &str) {
    assert!(
        problems
            .iter()
            .any(|p| p.file == file && p.field.as_deref() == field && p.message.contains(message_part)),
        "no problem {file} / {field:?} / {message_part:?} in:\n{}",
        problems
            .iter()
            .map(|p| p.to_string())
            .collect::<Vec<_>>()
            .join("\n")
    );
}

#[test]
fn every_problem_is_reported_at_once_with_file_and_field() {
    let (dir, _) = written(3);
    let d = dir.path();
    edit_json(d, |v| {
        v["format"] = json!("recmv-capture/2");
        v["fps"] = json!(1e39);
        v["extra"] = json!(1);
        v["camera"]["fx"] = json!("600");
        v["body"]["model"] = json!("smplx");
        v["body"]["betas"][3] = json!(1e39);
        v["parsing"]["scheme"] = json!("pascal");
        v["garments"] = json!(["long_pants", "poncho"]);
        v["frames"][1]["pose"].as_array_mut().unwrap().truncate(69);
        v["frames"][0]["trans"] = json!([0.0, 0.0, 150.0]);
        v["frames"][2]["pose"][5] = json!("x");
        v["frames"][2]["trans"][1] = json!(-1e40);
        v["frames"][2]["colour"] = json!("red");
    });
    std::fs::remove_file(d.join("frames/000002.png")).unwrap();
    RgbImage::new(30, 24).save(d.join("frames/000001.png")).unwrap();
    RgbImage::new(W, H).save(d.join("parsing/000001.png")).unwrap();
    GrayImage::from_fn(W, H, |x, y| {
        Luma([if (x, y) == (5, 7) || (x, y) == (9, 9) {
            23
        } else {
            4
        }])
    })
    .save(d.join("parsing/000000.png"))
    .unwrap();
    GrayImage::new(W, H + 1).save(d.join("masks/000002.png")).unwrap();

    // The scheme is unknown here, so label values cannot be checked yet; see the next test.
    let p = problems(d, &Limits::default());
    has(
        &p,
        "capture.json",
        Some("format"),
        "unknown format \"recmv-capture/2\"",
    );
    has(&p, "capture.json", Some("fps"), "not a finite 32-bit number");
    has(&p, "capture.json", Some("extra"), "unknown field");
    has(
        &p,
        "capture.json",
        Some("camera.fx"),
        "expected a number, found a string",
    );
    has(
        &p,
        "capture.json",
        Some("body.model"),
        "unknown body model \"smplx\"",
    );
    has(&p, "capture.json", Some("body.betas[3]"), "not a finite");
    has(
        &p,
        "capture.json",
        Some("parsing.scheme"),
        "unknown label scheme \"pascal\"",
    );
    has(
        &p,
        "capture.json",
        Some("garments[1]"),
        "unknown garment type \"poncho\"",
    );
    has(
        &p,
        "capture.json",
        Some("frames[1].pose"),
        "expected 72 numbers, found 69",
    );
    has(
        &p,
        "capture.json",
        Some("frames[0].trans"),
        "|trans| = 150.0 m is over 100 m",
    );
    has(
        &p,
        "capture.json",
        Some("frames[2].pose[5]"),
        "expected a number, found a string",
    );
    has(&p, "capture.json", Some("frames[2].trans[1]"), "not a finite");
    has(&p, "capture.json", Some("frames[2].colour"), "unknown field");
    has(&p, "frames/000002.png", None, "missing");
    has(
        &p,
        "frames/000001.png",
        None,
        "size 30x24 differs from image_size 32x24",
    );
    has(&p, "parsing/000001.png", None, "8-bit single-channel");
    has(&p, "masks/000002.png", None, "size 32x25 differs");
    assert_eq!(p.len(), 17, "{p:#?}");

    edit_json(d, |v| v["parsing"]["scheme"] = json!("atr"));
    let p = problems(d, &Limits::default());
    has(
        &p,
        "parsing/000000.png",
        None,
        "value 23 at (5, 7) is not an ATR label (0..17); 2 pixels are out of range",
    );
    // The same map is valid LIP (0..19 covers 4, not 23): still refused.
    edit_json(d, |v| v["parsing"]["scheme"] = json!("lip"));
    has(
        &problems(d, &Limits::default()),
        "parsing/000000.png",
        None,
        "not an LIP label (0..19)",
    );
}

#[test]
fn frame_counts_paths_camera_and_json_syntax() {
    let (dir, _) = written(3);
    let d = dir.path();
    edit_json(d, |v| {
        v["frames"].as_array_mut().unwrap().truncate(1);
        v["frames"][0]["image"] = json!("../outside.png");
        v["frames"][0]["parsing"] = json!("/etc/passwd");
        v["camera"]["world_to_camera"][0][0] = json!(2.0);
        v["image_size"] = json!([32, 0]);
    });
    let p = problems(d, &Limits::default());
    has(
        &p,
        "capture.json",
        Some("frames"),
        "expected at least 2 frames, found 1",
    );
    has(
        &p,
        "capture.json",
        Some("frames[0].image"),
        "must be a relative path inside the bundle",
    );
    has(
        &p,
        "capture.json",
        Some("frames[0].parsing"),
        "must be a relative path inside the bundle",
    );
    has(
        &p,
        "capture.json",
        Some("camera.world_to_camera"),
        "not a rotation",
    );
    has(
        &p,
        "capture.json",
        Some("image_size[1]"),
        "whole number of pixels",
    );

    let (dir, _) = written(3);
    let limits = Limits {
        max_frames: 2,
        ..Limits::default()
    };
    has(
        &problems(dir.path(), &limits),
        "capture.json",
        Some("frames"),
        "3 frames is over the limit of 2",
    );

    std::fs::write(dir.path().join("capture.json"), b"{\"format\": ").unwrap();
    has(
        &problems(dir.path(), &Limits::default()),
        "capture.json",
        None,
        "not valid JSON",
    );

    let empty = tempfile::tempdir().unwrap();
    has(
        &problems(empty.path(), &Limits::default()),
        "capture.json",
        None,
        "smpl_rec.npz",
    );
}

#[test]
fn decoded_size_and_missing_paths_are_distinct_errors() {
    let (dir, _) = written(3);
    let limits = Limits {
        max_decoded_bytes: 1000,
        ..Limits::default()
    };
    assert!(matches!(
        load(dir.path(), &limits),
        Err(CaptureError::TooLarge { limit: 1000, .. })
    ));
    let limits = Limits {
        max_total_bytes: 2000,
        ..Limits::default()
    };
    assert!(matches!(
        load(dir.path(), &limits),
        Err(CaptureError::TooLarge { limit: 2000, .. })
    ));
    assert!(matches!(
        load(&dir.path().join("nope"), &Limits::default()),
        Err(CaptureError::Io { .. })
    ));
    let junk = dir.path().join("junk.bin");
    std::fs::write(&junk, b"hello world").unwrap();
    assert!(matches!(
        load(&junk, &Limits::default()),
        Err(CaptureError::UnreadableArchive { .. })
    ));
    let bad_zip = dir.path().join("bad.zip");
    std::fs::write(&bad_zip, b"PK\x03\x04 truncated").unwrap();
    assert!(matches!(
        load(&bad_zip, &Limits::default()),
        Err(CaptureError::UnreadableArchive { .. })
    ));
}

fn zip_with(entries: &[(&str, &[u8])]) -> tempfile::NamedTempFile {
    let file = tempfile::Builder::new().suffix(".zip").tempfile().unwrap();
    let mut zip = zip::ZipWriter::new(File::create(file.path()).unwrap());
    for (name, bytes) in entries {
        zip.start_file(*name, SimpleFileOptions::default()).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
    file
}

fn unsafe_entry(path: &Path) -> String {
    match load(path, &Limits::default()) {
        Err(CaptureError::UnsafeEntry { entry, .. }) => entry,
        other => panic!("expected UnsafeEntry, got {other:?}"),
    }
}

#[test]
fn zip_entries_that_escape_or_link_are_refused() {
    let z = zip_with(&[("capture.json", b"{}"), ("../x", b"evil")]);
    assert_eq!(unsafe_entry(z.path()), "../x");
    let z = zip_with(&[("capture.json", b"{}"), ("frames/../../x", b"evil")]);
    assert_eq!(unsafe_entry(z.path()), "frames/../../x");
    let z = zip_with(&[("/etc/passwd", b"evil"), ("capture.json", b"{}")]);
    assert_eq!(unsafe_entry(z.path()), "/etc/passwd");

    let file = tempfile::Builder::new().suffix(".zip").tempfile().unwrap();
    let mut zip = zip::ZipWriter::new(File::create(file.path()).unwrap());
    zip.start_file("capture.json", SimpleFileOptions::default())
        .unwrap();
    zip.write_all(b"{}").unwrap();
    zip.add_symlink("frames/000000.png", "/etc/passwd", SimpleFileOptions::default())
        .unwrap();
    zip.finish().unwrap();
    assert_eq!(unsafe_entry(file.path()), "frames/000000.png");
}

/// A tar.gz with raw headers, so names the tar crate's builder would refuse can be written.
fn tar_gz_raw(entries: &[(&str, tar::EntryType, &[u8], Option<&str>)]) -> tempfile::NamedTempFile {
    let file = tempfile::Builder::new().suffix(".tar.gz").tempfile().unwrap();
    let gz = flate2::write::GzEncoder::new(File::create(file.path()).unwrap(), flate2::Compression::fast());
    let mut tar = tar::Builder::new(gz);
    for (name, kind, bytes, link) in entries {
        let mut header = tar::Header::new_old();
        let raw = header.as_old_mut();
        raw.name[..name.len()].copy_from_slice(name.as_bytes());
        if let Some(link) = link {
            raw.linkname[..link.len()].copy_from_slice(link.as_bytes());
        }
        header.set_entry_type(*kind);
        header.set_size(bytes.len() as u64);
        header.set_mode(0o644);
        header.set_cksum();
        tar.append(&header, *bytes).unwrap();
    }
    tar.into_inner().unwrap().finish().unwrap();
    file
}

#[test]
fn tar_entries_that_escape_or_link_are_refused() {
    use tar::EntryType as E;
    let t = tar_gz_raw(&[
        ("capture.json", E::Regular, b"{}", None),
        ("../x", E::Regular, b"evil", None),
    ]);
    assert_eq!(unsafe_entry(t.path()), "../x");
    let t = tar_gz_raw(&[("/abs", E::Regular, b"evil", None)]);
    assert_eq!(unsafe_entry(t.path()), "/abs");
    let t = tar_gz_raw(&[("frames/a.png", E::Symlink, b"", Some("/etc/passwd"))]);
    assert_eq!(unsafe_entry(t.path()), "frames/a.png");
    let t = tar_gz_raw(&[
        ("x", E::Regular, b"1", None),
        ("frames/b.png", E::Link, b"", Some("x")),
    ]);
    assert_eq!(unsafe_entry(t.path()), "frames/b.png");
    let t = tar_gz_raw(&[("fifo", E::Fifo, b"", None)]);
    assert_eq!(unsafe_entry(t.path()), "fifo");
}

#[test]
fn zip_bomb_stops_at_the_limit() {
    let file = tempfile::Builder::new().suffix(".zip").tempfile().unwrap();
    {
        let mut zip = zip::ZipWriter::new(File::create(file.path()).unwrap());
        let opts = SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .large_file(false);
        zip.start_file("capture.json", opts).unwrap();
        let zeros = vec![0u8; 1 << 20];
        for _ in 0..200 {
            zip.write_all(&zeros).unwrap();
        }
        zip.finish().unwrap();
    }
    assert!(std::fs::metadata(file.path()).unwrap().len() < 2 << 20);
    let limits = Limits {
        max_total_bytes: 8 << 20,
        ..Limits::default()
    };
    match load(file.path(), &limits) {
        Err(CaptureError::TooLarge { limit, what }) => {
            assert_eq!(limit, 8 << 20);
            assert!(what.contains("capture.json"), "{what}");
        }
        other => panic!("expected TooLarge, got {other:?}"),
    }
}

#[test]
fn tar_gz_bomb_and_entry_count_are_capped() {
    let file = tempfile::Builder::new().suffix(".tar.gz").tempfile().unwrap();
    {
        let gz =
            flate2::write::GzEncoder::new(File::create(file.path()).unwrap(), flate2::Compression::fast());
        let mut tar = tar::Builder::new(gz);
        let mut header = tar::Header::new_gnu();
        header.set_size(64 << 20);
        header.set_mode(0o644);
        header.set_cksum();
        tar.append_data(
            &mut header,
            "capture.json",
            std::io::Read::take(std::io::repeat(0), 64 << 20),
        )
        .unwrap();
        tar.into_inner().unwrap().finish().unwrap();
    }
    let limits = Limits {
        max_total_bytes: 4 << 20,
        ..Limits::default()
    };
    assert!(matches!(
        load(file.path(), &limits),
        Err(CaptureError::TooLarge { .. })
    ));

    let names: Vec<String> = (0..20).map(|i| format!("f{i}")).collect();
    let entries: Vec<(&str, &[u8])> = names.iter().map(|n| (n.as_str(), &b"x"[..])).collect();
    let z = zip_with(&entries);
    let limits = Limits {
        max_entries: 10,
        ..Limits::default()
    };
    assert!(matches!(
        load(z.path(), &limits),
        Err(CaptureError::TooManyEntries { limit: 10 })
    ));
}

#[cfg(unix)]
#[test]
fn folder_symlinks_out_of_the_capture_are_not_followed() {
    let (dir, _) = written(2);
    let outside = tempfile::tempdir().unwrap();
    let secret = outside.path().join("secret.png");
    std::fs::copy(dir.path().join("frames/000000.png"), &secret).unwrap();
    std::fs::remove_file(dir.path().join("frames/000000.png")).unwrap();
    std::os::unix::fs::symlink(&secret, dir.path().join("frames/000000.png")).unwrap();
    has(
        &problems(dir.path(), &Limits::default()),
        "frames/000000.png",
        None,
        "resolves outside the capture folder",
    );
}

#[test]
fn loads_inside_a_two_thread_pool() {
    let (dir, capture) = written(4);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let loaded = pool.install(|| load(dir.path(), &Limits::default())).unwrap();
    assert_eq!(loaded, capture);
}

#[test]
fn zip_bomb_with_a_lying_header_is_still_stopped() {
    let file = tempfile::Builder::new().suffix(".zip").tempfile().unwrap();
    {
        let mut zip = zip::ZipWriter::new(File::create(file.path()).unwrap());
        let opts = SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        zip.start_file("capture.json", opts).unwrap();
        let zeros = vec![0u8; 1 << 20];
        for _ in 0..64 {
            zip.write_all(&zeros).unwrap();
        }
        zip.finish().unwrap();
    }
    // Claim 1000 bytes uncompressed in both the local and the central header.
    let mut bytes = std::fs::read(file.path()).unwrap();
    assert_eq!(&bytes[..4], b"PK\x03\x04");
    bytes[22..26].copy_from_slice(&1000u32.to_le_bytes());
    let central = bytes.windows(4).rposition(|w| w == b"PK\x01\x02").unwrap();
    bytes[central + 24..central + 28].copy_from_slice(&1000u32.to_le_bytes());
    std::fs::write(file.path(), &bytes).unwrap();
    let limits = Limits {
        max_total_bytes: 4 << 20,
        ..Limits::default()
    };
    // The zip crate itself stops past the declared size; our own count of bytes read is the second line.
    let r = load(file.path(), &limits);
    assert!(
        matches!(
            r,
            Err(CaptureError::TooLarge { .. }) | Err(CaptureError::UnreadableArchive { .. })
        ),
        "{r:?}"
    );
}
