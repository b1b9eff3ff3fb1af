//! Parallel sums that give the same bits on any number of threads: fixed chunks, each summed in order,
//! then the chunks' sums added in order (a rayon reduce tree follows work stealing and does not).

use std::ops::Range;

use rayon::prelude::*;

/// Items per partial sum.
pub const CHUNK: usize = 1024;

/// The sum over `0..len` of `part(range)` for consecutive ranges of `CHUNK`, folded in order by `add`.
pub fn ordered_sum<A: Send>(
    len: usize,
    zero: A,
    part: impl Fn(Range<usize>) -> A + Sync,
    add: impl Fn(A, A) -> A,
) -> A {
    (0..len.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| part(c * CHUNK..((c + 1) * CHUNK).min(len)))
        .collect::<Vec<A>>()
        .into_iter()
        .fold(zero, add)
}
