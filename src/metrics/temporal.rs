//! Temporal consistency of fixed-topology sequences: CCV (RMS vertex motion between adjacent frames) and
//! REC-MV's accel (mean second difference over consecutive triples), in centimetres.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{CM_PER_M, MetricsError};

/// Vertex count shared by all frames; frames must all have it.
fn vertex_count<V: AsRef<[[f32; 3]]>>(frames: &[V]) -> Result<usize, MetricsError> {
    let expected = frames.first().map_or(0, |f| f.as_ref().len());
    if !frames.is_empty() && expected == 0 {
        return Err(MetricsError::NoVertices);
    }
    for (frame, f) in frames.iter().enumerate() {
        let found = f.as_ref().len();
        if found != expected {
            return Err(MetricsError::VertexCount {
                frame,
                expected,
                found,
            });
        }
    }
    Ok(expected)
}

// Differences are taken in f64: the difference of two f32 values is exact there, so static and constant
// velocity sequences give exact answers.
fn diff(a: [f32; 3], b: [f32; 3]) -> [f64; 3] {
    [0, 1, 2].map(|k| b[k] as f64 - a[k] as f64)
}

fn norm2(d: [f64; 3]) -> f64 {
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// `CCV_t` in cm for every adjacent pair `(t, t + 1)`: the RMS over vertices of the displacement.
/// Empty for fewer than two frames.
pub fn ccv_per_pair<V: AsRef<[[f32; 3]]> + Sync>(frames: &[V]) -> Result<Vec<f64>, MetricsError> {
    let n = vertex_count(frames)?;
    Ok(frames
        .par_windows(2)
        .map(|w| {
            let (a, b) = (w[0].as_ref(), w[1].as_ref());
            let sum: f64 = a.iter().zip(b).map(|(&p, &q)| norm2(diff(p, q))).sum();
            CM_PER_M * (sum / n as f64).sqrt()
        })
        .collect())
}

/// `accel_t` in cm for every consecutive triple `(t, t + 1, t + 2)`: the mean over vertices of
/// `|(b - a) - (c - b)|`, as REC-MV's `tools/compute_CSI.py`. Empty for fewer than three frames.
pub fn accel_per_triple<V: AsRef<[[f32; 3]]> + Sync>(frames: &[V]) -> Result<Vec<f64>, MetricsError> {
    let n = vertex_count(frames)?;
    Ok(frames
        .par_windows(3)
        .map(|w| {
            let (a, b, c) = (w[0].as_ref(), w[1].as_ref(), w[2].as_ref());
            let sum: f64 = (0..n)
                .map(|v| {
                    let (d0, d1) = (diff(a[v], b[v]), diff(b[v], c[v]));
                    norm2([0, 1, 2].map(|k| d0[k] - d1[k])).sqrt()
                })
                .sum();
            CM_PER_M * sum / n as f64
        })
        .collect())
}

/// The arithmetic mean; `None` for no values.
pub fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// A result's CCV against the truth's over the same frame pairs, in cm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CcvComparison {
    /// `mean_t CCV_t(result)`.
    pub result_cm: f64,
    /// `mean_t CCV_t(truth)`.
    pub truth_cm: f64,
    /// `mean_t |CCV_t(result) - CCV_t(truth)|`: per-pair disagreement, never cancels out.
    pub diff_cm: f64,
    /// `result_cm - truth_cm`: positive when the result moves (or jitters) more than the truth.
    pub signed_diff_cm: f64,
}

/// Compares per-pair CCVs of a result and the truth; `None` when there are no pairs.
pub fn compare_ccv(result: &[f64], truth: &[f64]) -> Result<Option<CcvComparison>, MetricsError> {
    if result.len() != truth.len() {
        return Err(MetricsError::SeriesLength {
            result: result.len(),
            truth: truth.len(),
        });
    }
    let (Some(result_cm), Some(truth_cm)) = (mean(result), mean(truth)) else {
        return Ok(None);
    };
    let abs: Vec<f64> = result.iter().zip(truth).map(|(r, t)| (r - t).abs()).collect();
    Ok(Some(CcvComparison {
        result_cm,
        truth_cm,
        diff_cm: mean(&abs).unwrap_or(0.0),
        signed_diff_cm: result_cm - truth_cm,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `frames` copies of a small point cloud, frame `k` moved by `motion(k)`.
    fn sequence(frames: usize, motion: impl Fn(usize) -> [f32; 3]) -> Vec<Vec<[f32; 3]>> {
        let base: Vec<[f32; 3]> = (0..37)
            .map(|i| {
                [
                    i as f32 * 0.25,
                    (i % 5) as f32 * 0.5 - 1.0,
                    2.0 + (i % 3) as f32 * 0.125,
                ]
            })
            .collect();
        (0..frames)
            .map(|k| {
                base.iter()
                    .map(|p| [0, 1, 2].map(|c| p[c] + motion(k)[c]))
                    .collect()
            })
            .collect()
    }

    #[test]
    fn static_sequence_has_no_motion() {
        let s = sequence(6, |_| [0.0; 3]);
        assert_eq!(ccv_per_pair(&s).unwrap(), vec![0.0; 5]);
        assert_eq!(accel_per_triple(&s).unwrap(), vec![0.0; 4]);
    }

    #[test]
    fn constant_velocity_gives_its_speed_and_no_acceleration() {
        // (3, 4, 0) / 128 m per frame: |v| = 5/128 m = 3.90625 cm, all exactly representable.
        let v = [3.0 / 128.0, 4.0 / 128.0, 0.0];
        let s = sequence(8, |k| v.map(|c| c * k as f32));
        assert_eq!(ccv_per_pair(&s).unwrap(), vec![3.90625; 7]);
        assert_eq!(accel_per_triple(&s).unwrap(), vec![0.0; 6]);
    }

    #[test]
    fn constant_acceleration_gives_its_magnitude() {
        // x_k = a k² / 2 with a = (0, 0, 1/64) m per frame²: accel = 1/64 m = 1.5625 cm per triple.
        let s = sequence(6, |k| [0.0, 0.0, (k * k) as f32 / 128.0]);
        for a in accel_per_triple(&s).unwrap() {
            assert_eq!(a, 1.5625);
        }
        // CCV_t is the displacement |x_{t+1} - x_t| = (2t + 1) / 128 m.
        let ccv = ccv_per_pair(&s).unwrap();
        for (t, c) in ccv.iter().enumerate() {
            assert_eq!(*c, (2 * t + 1) as f64 / 1.28);
        }
    }

    #[test]
    fn comparison_of_result_and_truth() {
        let cmp = compare_ccv(&[1.0, 3.0], &[2.0, 2.0]).unwrap().unwrap();
        assert_eq!(
            cmp,
            CcvComparison {
                result_cm: 2.0,
                truth_cm: 2.0,
                diff_cm: 1.0,
                signed_diff_cm: 0.0
            }
        );
        let cmp = compare_ccv(&[1.5, 2.5], &[1.0, 1.0]).unwrap().unwrap();
        assert_eq!((cmp.diff_cm, cmp.signed_diff_cm), (1.0, 1.0));
        assert!(compare_ccv(&[], &[]).unwrap().is_none());
        assert!(matches!(
            compare_ccv(&[1.0], &[]),
            Err(MetricsError::SeriesLength { result: 1, truth: 0 })
        ));
        assert_eq!(mean(&[]), None);
    }

    #[test]
    fn changing_topology_and_short_sequences() {
        let mut s = sequence(3, |_| [0.0; 3]);
        s[2].pop();
        assert!(matches!(
            ccv_per_pair(&s),
            Err(MetricsError::VertexCount {
                frame: 2,
                expected: 37,
                found: 36
            })
        ));
        let one = sequence(1, |_| [0.0; 3]);
        assert!(ccv_per_pair(&one).unwrap().is_empty());
        assert!(accel_per_triple(&one).unwrap().is_empty());
        let empty: Vec<Vec<[f32; 3]>> = vec![vec![]];
        assert!(matches!(ccv_per_pair(&empty), Err(MetricsError::NoVertices)));
    }
}
