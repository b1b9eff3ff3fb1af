//! Export speed: 300 frames of two 10k-vertex garments to result.glb, one .glb per garment and meshes.zip.
//! Run with `cargo bench --bench export`; the target is result.glb in under 5 s on the 2-core machine.

#[path = "../tests/export_common/mod.rs"]
mod export_common;

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::Instant;

use export_common::wavy_grid;
use recmv::export::{Sequence, write_frames_zip, write_garment_glb, write_glb};
use recmv::garment::GarmentType;

const FRAMES: usize = 300;
const SIDE: usize = 100;

fn timed(label: &str, path: &Path, write: impl FnOnce(BufWriter<File>)) {
    let start = Instant::now();
    write(BufWriter::with_capacity(
        1 << 20,
        File::create(path).expect("create output"),
    ));
    let seconds = start.elapsed().as_secs_f64();
    let mb = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
    println!("{label:<28} {seconds:>7.3} s  {mb:>8.1} MB");
}

fn main() {
    let seq = Sequence {
        fps: 30.0,
        garments: vec![
            wavy_grid("long_sleeve_upper", GarmentType::LongSleeveUpper, SIDE, FRAMES),
            wavy_grid("long_pants", GarmentType::LongPants, SIDE, FRAMES),
        ],
    };
    // RECMV_BENCH_OUT keeps the files (e.g. to run scripts/validate-gltf.mjs on them); else a temp dir.
    let temp = tempfile::tempdir().expect("temp dir");
    let dir = std::env::var_os("RECMV_BENCH_OUT").map_or_else(|| temp.path().to_path_buf(), Into::into);
    std::fs::create_dir_all(&dir).expect("output dir");
    println!(
        "export bench: {} garments x {} vertices x {FRAMES} frames, {} rayon threads",
        seq.garments.len(),
        SIDE * SIDE,
        rayon::current_num_threads()
    );
    timed("result.glb", &dir.join("result.glb"), |out| {
        write_glb(&seq, out).expect("glb")
    });
    for (g, track) in seq.garments.iter().enumerate() {
        let name = format!("{}.glb", track.name);
        timed(&name, &dir.join(&name), |out| {
            write_garment_glb(&seq, g, out).expect("garment glb")
        });
    }
    timed("meshes.zip", &dir.join("meshes.zip"), |out| {
        write_frames_zip(&seq, out).expect("zip")
    });
}
