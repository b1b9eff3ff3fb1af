//! Synthetic capture speed: 60 frames at 512x512 (generate, then write the bundle and gt/) inside a
//! 2-thread rayon pool, the service's per-job budget on this machine. Target: under 10 s in all.

use std::time::Instant;

use recmv::body::BodyModel;
use recmv::garment::GarmentType;
use recmv::synth::{Motion, SynthOptions, generate, write};

fn main() {
    let body = BodyModel::embedded().expect("the embedded body model loads");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a 2-thread pool");
    for (garments, motion, noise) in [
        (
            vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
            Motion::Rotate,
            0,
        ),
        (
            vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt],
            Motion::Walk,
            2,
        ),
    ] {
        let opts = SynthOptions {
            garments: garments.clone(),
            motion,
            frames: 60,
            size: 512,
            seed: 1,
            noise,
        };
        let dir = tempfile::tempdir().expect("a temporary folder");
        let (gen_s, write_s, vertices) = pool.install(|| {
            let t = Instant::now();
            let synth = generate(&body, &opts).expect("generate");
            let gen_s = t.elapsed().as_secs_f64();
            let t = Instant::now();
            write(&synth, dir.path()).expect("write");
            let vertices: Vec<usize> = synth.garments.iter().map(|g| g.mesh.vertices.len()).collect();
            (gen_s, t.elapsed().as_secs_f64(), vertices)
        });
        let names: Vec<&str> = garments.iter().map(|g| g.as_str()).collect();
        println!(
            "synth {} {} noise {noise}: 60 frames 512x512, 2 threads: generate {gen_s:.2} s, write {write_s:.2} s, total {:.2} s (garment vertices {vertices:?})",
            names.join("+"),
            motion.as_str(),
            gen_s + write_s,
        );
    }
}
