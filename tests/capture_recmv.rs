//! REC-MV's dataset layout, built by the test: imgs/, masks/, parsing_SCH_ATR/*.npy, featurelines/,
//! smpl_rec.npz and camera.npz load with the right numbers, and their problems are reported.

use std::fs::File;
use std::io::Write;
use std::path::Path;

use image::{GrayImage, Luma, Rgb, RgbImage};
use recmv::capture::{
    BodyModelId, CaptureError, CaptureFormat, LabelScheme, Limits, Problem, load, summarize, write_bundle,
};
use recmv::garment::GarmentType;
use recmv::npy::{encode_npy_f32, encode_npy_i32, encode_npy_u8};
use zip::write::SimpleFileOptions;

const W: usize = 32;
const H: usize = 24;
const F: usize = 3;

/// A 0-d numpy unicode string ('<U{n}'), as np.savez stores `gender='female'`.
fn npy_unicode(s: &str) -> Vec<u8> {
    let n = s.chars().count();
    let mut header = format!("{{'descr': '<U{n}', 'fortran_order': False, 'shape': (), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for c in s.chars() {
        out.extend_from_slice(&(c as u32).to_le_bytes());
    }
    out
}

fn write_npz(path: &Path, arrays: &[(&str, Vec<u8>)]) {
    let mut zip = zip::ZipWriter::new(File::create(path).unwrap());
    for (key, bytes) in arrays {
        zip.start_file(format!("{key}.npy"), SimpleFileOptions::default())
            .unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
}

fn pose(f: usize) -> Vec<f32> {
    (0..72).map(|k| 0.02 * k as f32 - 0.5 + 0.25 * f as f32).collect()
}

/// Upper clothes over the top half, pants below, a strip of arm skin: a long-sleeve, long-pants outfit.
fn labels(f: usize) -> Vec<i32> {
    (0..H * W)
        .map(|i| {
            let (x, y) = (i % W, i / W);
            match (x, y) {
                (0..=3, _) => 0,
                (4, 0..=11) => 14,
                (_, 0..=11) => 4,
                (_, 12..=21) => 6,
                _ => (9 + (x + f) % 2) as i32,
            }
        })
        .collect()
}

fn build(dir: &Path) {
    for sub in ["imgs", "masks", "parsing_SCH_ATR", "featurelines"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    for f in 0..F {
        let img = RgbImage::from_fn(W as u32, H as u32, |x, y| {
            Rgb([(x * 8) as u8, (y * 10) as u8, (40 * f) as u8])
        });
        img.save(dir.join(format!("imgs/{f:06}.png"))).unwrap();
        // RobustVideoMatting masks as RGB; any non-zero channel is foreground.
        let mask = RgbImage::from_fn(W as u32, H as u32, |x, _| Rgb([0, 0, if x >= 4 { 3 } else { 0 }]));
        mask.save(dir.join(format!("masks/{f:06}.png"))).unwrap();
        let npy = if f == 0 {
            let v: Vec<u8> = labels(f).iter().map(|&l| l as u8).collect();
            encode_npy_u8(&[H, W], &v)
        } else {
            encode_npy_i32(&[H, W], &labels(f))
        };
        std::fs::write(dir.join(format!("parsing_SCH_ATR/{f:06}.npy")), npy).unwrap();
    }
    std::fs::write(dir.join("imgs/000000_rect.txt"), "1 2 3 4").unwrap();
    // Propagated labels are not read; out-of-range values in them must not matter.
    std::fs::write(
        dir.join("parsing_SCH_ATR/mask_parsing_000000.npy"),
        encode_npy_u8(&[2, 2], &[99; 4]),
    )
    .unwrap();
    std::fs::write(
        dir.join("featurelines/000001.json"),
        r#"{"version": "5.0.1", "flags": {}, "imagePath": "000001.png", "imageData": null,
            "shapes": [{"label": "neck", "points": [[3.5, 4.0], [10.0, 4.5]], "group_id": null,
                        "shape_type": "polygon", "flags": {}},
                       {"label": "left_cuff", "points": [[1, 2], [3, 4]], "shape_type": "polygon"}]}"#,
    )
    .unwrap();
    let poses: Vec<f32> = (0..F).flat_map(pose).collect();
    let trans: Vec<f32> = (0..F).flat_map(|f| [0.1 * f as f32, 0.2, 2.0]).collect();
    let betas: Vec<f32> = (0..10).map(|k| 0.1 * k as f32 - 0.4).collect();
    write_npz(
        &dir.join("smpl_rec.npz"),
        &[
            ("poses", encode_npy_f32(&[F, 24, 3], &poses)),
            ("shape", encode_npy_f32(&[10], &betas)),
            ("trans", encode_npy_f32(&[F, 3], &trans)),
            ("gender", npy_unicode("female")),
            ("vid_seg_indices", encode_npy_i32(&[2], &[0, 2])),
        ],
    );
    write_camera(dir, &[0.0, 0.0, 0.0, 1.0]);
}

fn write_camera(dir: &Path, quat: &[f32]) {
    let mut arrays = vec![
        ("fx", encode_npy_f32(&[], &[500.0])),
        ("fy", encode_npy_f32(&[], &[510.0])),
        ("cx", encode_npy_f32(&[], &[16.0])),
        ("cy", encode_npy_f32(&[], &[12.0])),
        ("T", encode_npy_f32(&[3], &[0.5, 0.25, 0.125])),
    ];
    if !quat.is_empty() {
        arrays.push(("quat", encode_npy_f32(&[4], quat)));
    }
    write_npz(&dir.join("camera.npz"), &arrays);
}

#[test]
fn recmv_layout_loads_with_the_right_numbers() {
    let dir = tempfile::tempdir().unwrap();
    build(dir.path());
    let c = load(dir.path(), &Limits::default()).unwrap();
    assert_eq!(c.format, CaptureFormat::RecMv);
    assert_eq!(c.frames.len(), F);
    assert_eq!(c.image_size, [W as u32, H as u32]);
    assert_eq!(c.fps, 30.0);
    assert_eq!(c.scheme, LabelScheme::Atr);
    assert_eq!(c.body.model, BodyModelId::SmplFemale);
    let betas: Vec<f32> = (0..10).map(|k| 0.1 * k as f32 - 0.4).collect();
    assert_eq!(c.body.betas.to_vec(), betas);
    assert!(c.garments.is_empty());
    for (f, frame) in c.frames.iter().enumerate() {
        assert_eq!(frame.index, f);
        assert_eq!(frame.pose.to_vec(), pose(f));
        assert_eq!(frame.trans, [0.1 * f as f32, 0.2, 2.0]);
        let want: Vec<u8> = labels(f).iter().map(|&l| l as u8).collect();
        assert_eq!(frame.parsing.as_raw(), &want);
        let mask = frame.mask.as_ref().unwrap();
        assert_eq!(mask.get_pixel(3, 5).0, [0]);
        assert_eq!(mask.get_pixel(4, 5).0, [255]);
        assert_eq!(frame.image.get_pixel(2, 3).0, [16, 30, (40 * f) as u8]);
    }
    assert!(c.frames[0].curve_labels.is_empty());
    let curves = &c.frames[1].curve_labels;
    assert_eq!(curves.len(), 2);
    assert_eq!(curves[0].label, "neck");
    assert_eq!(curves[0].points, vec![[3.5, 4.0], [10.0, 4.5]]);
    // quat [0,0,0,1] is pytorch3d's axis flip, so OpenCV's rotation is the identity and t = (-Tx, -Ty, Tz).
    let cam = &c.camera;
    assert_eq!((cam.fx, cam.fy, cam.cx, cam.cy), (500.0, 510.0, 16.0, 12.0));
    for (i, row) in cam.rotation.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            assert!(
                (v - f64::from(u8::from(i == j))).abs() < 1e-12,
                "{:?}",
                cam.rotation
            );
        }
    }
    assert_eq!(cam.translation, [-0.5, -0.25, 0.125]);

    let s = summarize(&c);
    let garments: Vec<GarmentType> = s.suggested_garments.iter().map(|g| g.garment).collect();
    assert_eq!(
        garments,
        vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        "{s:#?}"
    );
    assert_eq!(s.frames_with_curve_labels, 1);
    assert_eq!(s.frames_with_mask, 3);

    // Converted to a bundle, the data survive unchanged.
    let out = tempfile::tempdir().unwrap();
    write_bundle(&c, out.path()).unwrap();
    let back = load(out.path(), &Limits::default()).unwrap();
    assert_eq!(back.format, CaptureFormat::Bundle);
    assert_eq!(back.frames, c.frames);
    assert_eq!(back.camera, c.camera);
    assert_eq!(back.body, c.body);
}

#[test]
fn recmv_layout_in_a_zip_folder_and_jpeg_frames() {
    let dir = tempfile::tempdir().unwrap();
    build(dir.path());
    std::fs::remove_file(dir.path().join("imgs/000002.png")).unwrap();
    RgbImage::from_pixel(W as u32, H as u32, Rgb([120, 60, 30]))
        .save(dir.path().join("imgs/000002.jpg"))
        .unwrap();
    let zip_path = dir.path().join("seq.zip");
    {
        let mut zip = zip::ZipWriter::new(File::create(&zip_path).unwrap());
        for sub in ["", "imgs/", "masks/", "parsing_SCH_ATR/", "featurelines/"] {
            for e in std::fs::read_dir(dir.path().join(sub)).unwrap() {
                let p = e.unwrap().path();
                if p.is_file() && p != zip_path {
                    let name = format!("anran_tic/{sub}{}", p.file_name().unwrap().to_string_lossy());
                    zip.start_file(name, SimpleFileOptions::default()).unwrap();
                    zip.write_all(&std::fs::read(&p).unwrap()).unwrap();
                }
            }
        }
        zip.finish().unwrap();
    }
    let c = load(&zip_path, &Limits::default()).unwrap();
    assert_eq!(c.frames.len(), 3);
    let px = c.frames[2].image.get_pixel(10, 10).0;
    assert!(
        px[0].abs_diff(120) < 8 && px[1].abs_diff(60) < 8 && px[2].abs_diff(30) < 8,
        "{px:?}"
    );
    assert_eq!(c.frames[1].pose.to_vec(), pose(1));
}

fn problems(dir: &Path) -> Vec<Problem> {
    match load(dir, &Limits::default()) {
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
fn recmv_problems_are_reported_together() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    build(d);
    let poses: Vec<f32> = (0..F + 1).flat_map(pose).collect();
    let mut trans: Vec<f32> = (0..F).flat_map(|f| [0.1 * f as f32, 0.2, 2.0]).collect();
    trans[4] = f32::NAN;
    write_npz(
        &d.join("smpl_rec.npz"),
        &[
            ("poses", encode_npy_f32(&[F + 1, 72], &poses)),
            ("shape", encode_npy_f32(&[9], &[0.0; 9])),
            ("trans", encode_npy_f32(&[F, 3], &trans)),
            ("gender", npy_unicode("alien")),
        ],
    );
    write_camera(d, &[]);
    let mut bad = labels(0);
    bad[2 * W + 7] = 18;
    std::fs::write(
        d.join("parsing_SCH_ATR/000000.npy"),
        encode_npy_i32(&[H, W], &bad),
    )
    .unwrap();
    std::fs::write(
        d.join("parsing_SCH_ATR/000001.npy"),
        encode_npy_i32(&[H, W - 1], &labels(1)[..H * (W - 1)]),
    )
    .unwrap();
    std::fs::remove_file(d.join("parsing_SCH_ATR/000002.npy")).unwrap();
    GrayImage::from_pixel(W as u32 + 1, H as u32, Luma([255]))
        .save(d.join("masks/000001.png"))
        .unwrap();
    std::fs::write(
        d.join("featurelines/000001.json"),
        r#"{"shapes": [{"label": 3, "points": [[1, "a"]]}]}"#,
    )
    .unwrap();
    let p = problems(d);
    has(
        &p,
        "smpl_rec.npz",
        Some("poses"),
        "4 frames, but imgs/ has 3 images",
    );
    has(&p, "smpl_rec.npz", Some("trans[1]"), "non-finite");
    has(&p, "smpl_rec.npz", Some("shape"), "expected 10 betas");
    has(&p, "smpl_rec.npz", Some("gender"), "unknown gender \"alien\"");
    has(&p, "camera.npz", Some("quat"), "missing");
    has(
        &p,
        "parsing_SCH_ATR/",
        None,
        "2 label maps, but imgs/ has 3 images",
    );
    has(
        &p,
        "parsing_SCH_ATR/000000.npy",
        None,
        "value 18 at (7, 2) is not an ATR label (0..17)",
    );
    has(&p, "parsing_SCH_ATR/000001.npy", None, "size 31x24 differs");
    has(&p, "parsing_SCH_ATR/000002.npy", None, "missing");
    has(&p, "masks/000001.png", None, "size 33x24 differs");
    has(
        &p,
        "featurelines/000001.json",
        Some("shapes[0].label"),
        "expected a string",
    );
    has(
        &p,
        "featurelines/000001.json",
        Some("shapes[0].points[0][1]"),
        "expected a number",
    );
    assert_eq!(p.len(), 12, "{p:#?}");
}

#[test]
fn recmv_frames_must_be_numbered_without_gaps_and_gender_defaults_to_neutral() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    build(d);
    std::fs::rename(d.join("imgs/000001.png"), d.join("imgs/000007.png")).unwrap();
    has(&problems(d), "imgs/", None, "no image for frame 000001");

    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    build(d);
    let poses: Vec<f32> = (0..F).flat_map(pose).collect();
    let trans: Vec<f32> = (0..F).flat_map(|f| [0.1 * f as f32, 0.2, 2.0]).collect();
    write_npz(
        &d.join("smpl_rec.npz"),
        &[
            ("poses", encode_npy_f32(&[F, 72], &poses)),
            ("shape", encode_npy_f32(&[1, 10], &[0.0; 10])),
            ("trans", encode_npy_f32(&[F, 3], &trans)),
        ],
    );
    std::fs::remove_dir_all(d.join("masks")).unwrap();
    let c = load(d, &Limits::default()).unwrap();
    assert_eq!(c.body.model, BodyModelId::SmplNeutral);
    assert!(c.frames.iter().all(|f| f.mask.is_none()));
    assert_eq!(c.frames[2].pose.to_vec(), pose(2));
}
