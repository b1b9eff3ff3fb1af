//! Capture loading speed: a 300-frame 512x512 bundle as a folder, a .zip and a .tar.gz, loaded and
//! validated inside a 2-thread rayon pool (the service's per-job budget on this machine).

use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use image::{GrayImage, Luma, Rgb, RgbImage};
use recmv::camera::Camera;
use recmv::capture::{
    BodyModelId, BodySpec, Capture, CaptureFormat, Frame, LabelScheme, Limits, load, write_bundle,
};
use recmv::garment::GarmentType;

const FRAMES: usize = 300;
const SIDE: u32 = 512;

/// Smooth shading plus hash noise, so PNGs compress about as badly as camera frames do.
fn frame(i: usize) -> Frame {
    let image = RgbImage::from_fn(SIDE, SIDE, |x, y| {
        let h =
            (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663) ^ (i as u32).wrapping_mul(83_492_791))
                .wrapping_mul(2_654_435_761);
        let noise = (h >> 28) as u8;
        Rgb([
            ((x + i as u32) / 2) as u8 ^ noise,
            (y / 2) as u8 ^ noise,
            ((x + y) / 4) as u8 ^ noise,
        ])
    });
    let cx = 256 + (i as i32 % 40) - 20;
    let parsing = GrayImage::from_fn(SIDE, SIDE, |x, y| {
        let dx = (x as i32 - cx).abs();
        Luma([match y {
            0..=60 if dx < 30 => 2,
            61..=110 if dx < 25 => 11,
            111..=280 if dx < 70 => 4,
            111..=260 if dx < 95 => 14 + u8::from(x as i32 > cx),
            281..=450 if dx < 60 => 6,
            451..=490 if dx < 60 => 9 + u8::from(x as i32 > cx),
            _ => 0,
        }])
    });
    let mask = GrayImage::from_fn(SIDE, SIDE, |x, y| {
        Luma([if parsing.get_pixel(x, y).0[0] > 0 { 255 } else { 0 }])
    });
    Frame {
        index: i,
        image,
        parsing,
        mask: Some(mask),
        pose: std::array::from_fn(|k| ((k + i) as f32 * 0.01).sin() * 0.3),
        trans: [0.0, 0.2, 3.0],
        curve_labels: Vec::new(),
    }
}

fn zip_dir(root: &Path, out: &Path) {
    let mut zip = zip::ZipWriter::new(File::create(out).unwrap());
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    let mut rels = vec!["capture.json".to_string()];
    for sub in ["frames", "parsing", "masks"] {
        let mut names: Vec<String> = std::fs::read_dir(root.join(sub))
            .unwrap()
            .map(|e| format!("{sub}/{}", e.unwrap().file_name().to_string_lossy()))
            .collect();
        names.sort();
        rels.extend(names);
    }
    for rel in rels {
        zip.start_file(rel.as_str(), opts).unwrap();
        zip.write_all(&std::fs::read(root.join(&rel)).unwrap()).unwrap();
    }
    zip.finish().unwrap();
}

fn tar_gz_dir(root: &Path, out: &Path) {
    let gz = flate2::write::GzEncoder::new(File::create(out).unwrap(), flate2::Compression::fast());
    let mut tar = tar::Builder::new(gz);
    tar.append_dir_all("capture", root).unwrap();
    tar.into_inner().unwrap().finish().unwrap();
}

fn dir_bytes(root: &Path) -> u64 {
    let mut total = 0;
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(d).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            } else {
                total += e.metadata().unwrap().len();
            }
        }
    }
    total
}

fn main() {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let work = tempfile::tempdir().unwrap();
    let bundle = work.path().join("bundle");
    let t = Instant::now();
    let capture = pool.install(|| Capture {
        fps: 30.0,
        image_size: [SIDE, SIDE],
        camera: Camera::identity(600.0, 600.0, 255.5, 255.5),
        body: BodySpec {
            model: BodyModelId::OpenBodyV1,
            betas: [0.0; 10],
        },
        scheme: LabelScheme::Atr,
        garments: vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        frames: {
            use rayon::prelude::*;
            (0..FRAMES).into_par_iter().map(frame).collect()
        },
        format: CaptureFormat::Bundle,
    });
    pool.install(|| write_bundle(&capture, &bundle)).unwrap();
    let zip = work.path().join("capture.zip");
    zip_dir(&bundle, &zip);
    let tgz = work.path().join("capture.tar.gz");
    tar_gz_dir(&bundle, &tgz);
    println!(
        "generated {FRAMES} frames of {SIDE}x{SIDE} (image + parsing + mask) in {:.2} s: folder {:.1} MB, zip {:.1} MB, tar.gz {:.1} MB",
        t.elapsed().as_secs_f64(),
        dir_bytes(&bundle) as f64 / 1e6,
        std::fs::metadata(&zip).unwrap().len() as f64 / 1e6,
        std::fs::metadata(&tgz).unwrap().len() as f64 / 1e6,
    );
    let limits = Limits::default();
    for (name, path) in [("folder", &bundle), ("zip", &zip), ("tar.gz", &tgz)] {
        for run in 1..=2 {
            let t = Instant::now();
            let loaded = pool.install(|| load(path, &limits)).unwrap();
            let secs = t.elapsed().as_secs_f64();
            assert_eq!(loaded.frames.len(), FRAMES);
            assert!(
                loaded.frames == capture.frames,
                "{name}: loaded frames differ from the written ones"
            );
            println!(
                "load {name:<7} run {run}: {secs:.2} s ({:.1} ms/frame, 2 threads)",
                1e3 * secs / FRAMES as f64
            );
        }
    }
}
