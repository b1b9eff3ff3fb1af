//! The SDF training step the surface stage runs (IGR: 4x128 softplus network, 2048 surface and 1024 space
//! points, forward-mode tangents, Adam), in a pool of 1 and of 2 threads: steps per second, and the process
//! CPU time over wall time of the 1-thread job, which must stay near 1 (the job's budget holds).
//!
//! `cargo bench --bench sdf` prints a table; `-- --json [--threads N]` prints one JSON line per thread count
//! for `scripts/sdf-vs-pytorch.sh`.

use std::time::Instant;

use burn::prelude::Device;
use recmv::geometry::shapes::uv_sphere;
use recmv::recon::surface::igr::{IgrOptions, OrientedSamples, fit};
use recmv::recon::surface::net::{Normalization, Sdf, SdfConfig};

const WARMUP_STEPS: usize = 5;
const TIMED_STEPS: usize = 40;

/// User plus system CPU seconds of this process so far (Linux `/proc/self/stat`, in clock ticks of 1/100 s).
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesized command name; utime and stime are fields 14 and 15 of the whole line.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

struct Measured {
    threads: usize,
    steps_per_second: f64,
    cpu_over_wall: Option<f64>,
    first_loss: f32,
    last_loss: f32,
}

fn measure(threads: usize, samples: &OrientedSamples) -> Measured {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let device = Device::flex().autodiff();
        let norm = Normalization::around(&samples.points, 0.25);
        let sdf = Sdf::new(SdfConfig::default(), norm, 1, &device);
        let warm = IgrOptions {
            steps: WARMUP_STEPS,
            ..IgrOptions::default()
        };
        let mut first_loss = f32::NAN;
        let (sdf, _) = fit(sdf, samples, &warm, |step, l| {
            if step == 0 {
                first_loss = l.surface;
            }
            true
        });
        let timed = IgrOptions {
            steps: TIMED_STEPS,
            seed: 2,
            ..IgrOptions::default()
        };
        // The clock starts after the first step: a fit's one-off space pool (nearest-sample distances)
        // is not a step, and PyTorch's script builds its pool before its clock starts too.
        let mut start = None;
        let (_, last) = fit(sdf, samples, &timed, |step, _| {
            if step == 0 {
                start = Some((process_cpu_seconds(), Instant::now()));
            }
            true
        });
        let (cpu0, t0) = start.expect("the timed fit runs steps");
        let wall = t0.elapsed().as_secs_f64();
        let cpu = process_cpu_seconds().zip(cpu0).map(|(b, a)| (b - a) / wall);
        Measured {
            threads,
            steps_per_second: (TIMED_STEPS - 1) as f64 / wall,
            cpu_over_wall: cpu,
            first_loss,
            last_loss: last.surface,
        }
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let json = args.iter().any(|a| a == "--json");
    let only: Option<usize> = args
        .iter()
        .position(|a| a == "--threads")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok());
    let sphere = uv_sphere(0.4, [0.0, 1.0, 0.0], 96, 48);
    let samples = OrientedSamples::of_mesh(&sphere, 50_000, 3).expect("a sphere has area");
    for threads in [1, 2].into_iter().filter(|t| only.is_none_or(|o| o == *t)) {
        let m = measure(threads, &samples);
        let ratio = m.cpu_over_wall.map_or("null".to_string(), |r| format!("{r:.3}"));
        if json {
            println!(
                "{{\"framework\":\"burn\",\"threads\":{},\"steps_per_second\":{:.3},\"ms_per_step\":{:.2},\
                 \"cpu_over_wall\":{ratio},\"first_loss\":{},\"last_loss\":{}}}",
                m.threads,
                m.steps_per_second,
                1e3 / m.steps_per_second,
                m.first_loss,
                m.last_loss
            );
        } else {
            println!(
                "{} thread(s): {:.2} steps/s ({:.1} ms/step), process CPU / wall {ratio}, surface loss {:.4} -> {:.4}",
                m.threads,
                m.steps_per_second,
                1e3 / m.steps_per_second,
                m.first_loss,
                m.last_loss
            );
        }
    }
}
