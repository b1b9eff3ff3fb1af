//! Wall-time medians for the benchmarks: a few warm-up runs, then the median of the counted ones.

use std::hint::black_box;
use std::time::Instant;

/// Median wall time in ms of `f` over `runs` runs after `warmup` runs that are not counted.
pub fn median_ms<T>(warmup: usize, runs: usize, mut f: impl FnMut() -> T) -> f64 {
    let mut times: Vec<f64> = (0..warmup + runs)
        .map(|_| {
            let t = Instant::now();
            black_box(f());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.drain(..warmup);
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}
