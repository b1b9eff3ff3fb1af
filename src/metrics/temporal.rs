//! Temporal consistency of fixed-topology sequences: CCV (RMS vertex motion between adjacent frames) and
//! REC-MV's accel (mean second difference over consecutive triples), in centimetres.
//!
//! A result and the truth have different meshes, so their CCVs are compared as RMS over the surface
//! ([`ccv_per_pair_on_surface`]): a dress's truth moved by 6.98 cm per frame over its vertices and by
//! 7.51 over its area, since its vertices crowd where it moves least; over its area, a reconstruction of
//! the same shape and motion moved by 7.55.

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

/// `CCV_t` in cm for every adjacent pair as the RMS over the surface of frame `t`: each vertex weighs a
/// third of the area of its faces. The same surface and motion give the same value however it is meshed.
pub fn ccv_per_pair_on_surface<V: AsRef<[[f32; 3]]> + Sync>(
    frames: &[V],
    faces: &[[u32; 3]],
) -> Result<Vec<f64>, MetricsError> {
    let n = vertex_count(frames)?;
    frames
        .par_windows(2)
        .map(|w| {
            let (a, b) = (w[0].as_ref(), w[1].as_ref());
            let areas = vertex_areas(a, faces)?;
            let total: f64 = areas.iter().sum();
            if total <= 0.0 || n == 0 {
                return Err(MetricsError::EmptySurface);
            }
            let sum: f64 = a
                .iter()
                .zip(b)
                .zip(&areas)
                .map(|((&p, &q), w)| w * norm2(diff(p, q)))
                .sum();
            Ok(CM_PER_M * (sum / total).sqrt())
        })
        .collect()
}

/// A third of the area of each vertex's faces (f64).
fn vertex_areas(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Result<Vec<f64>, MetricsError> {
    let mut areas = vec![0.0; vertices.len()];
    for (face, f) in faces.iter().enumerate() {
        let mut corners = [[0.0f64; 3]; 3];
        for (corner, &index) in corners.iter_mut().zip(f) {
            let p = vertices.get(index as usize).ok_or(MetricsError::FaceIndex {
                face,
                index,
                vertices: vertices.len(),
            })?;
            *corner = p.map(f64::from);
        }
        let (u, v) = (
            [0, 1, 2].map(|k| corners[1][k] - corners[0][k]),
            [0, 1, 2].map(|k| corners[2][k] - corners[0][k]),
        );
        let c = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let third = norm2(c).sqrt() / 6.0;
        for &index in f {
            areas[index as usize] += third;
        }
    }
    Ok(areas)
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

    /// A w x h rectangle (corner at the origin, in z = 0) meshed with `cuts` columns of cells, their
    /// widths growing to the right, so the vertices crowd near the axis; rotated about z by `angle` per frame.
    fn rotating_rectangle(w: f32, h: f32, cuts: usize, angle: f32) -> (Vec<Vec<[f32; 3]>>, Vec<[u32; 3]>) {
        let xs: Vec<f32> = (0..=cuts).map(|i| w * (i as f32 / cuts as f32).powi(3)).collect();
        let ys: Vec<f32> = (0..=cuts).map(|j| h * j as f32 / cuts as f32).collect();
        let base: Vec<[f32; 3]> = ys
            .iter()
            .flat_map(|&y| xs.iter().map(move |&x| [x, y, 0.0]))
            .collect();
        let row = cuts as u32 + 1;
        let faces = (0..cuts as u32)
            .flat_map(|j| {
                (0..cuts as u32).flat_map(move |i| {
                    let a = j * row + i;
                    [[a, a + 1, a + row + 1], [a, a + row + 1, a + row]]
                })
            })
            .collect();
        let frames = (0..3)
            .map(|k| {
                let (s, c) = (angle * k as f32).sin_cos();
                base.iter()
                    .map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1], 0.0])
                    .collect()
            })
            .collect();
        (frames, faces)
    }

    #[test]
    fn ccv_on_the_surface_is_the_area_rms_whatever_the_meshing() {
        // Rotation by θ moves a point at radius r by 2 r sin(θ/2); over the rectangle's area the mean of
        // r² is (w² + h²) / 3, so the RMS motion is 2 sin(θ/2) sqrt((w² + h²) / 3).
        let (w, h, angle) = (0.6f32, 0.3f32, 0.05f32);
        let exact = CM_PER_M * 2.0 * (angle as f64 / 2.0).sin() * (((w * w + h * h) / 3.0) as f64).sqrt();
        let (frames, faces) = rotating_rectangle(w, h, 40, angle);
        let on_surface = ccv_per_pair_on_surface(&frames, &faces).unwrap();
        let per_vertex = ccv_per_pair(&frames).unwrap();
        for c in &on_surface {
            assert!((c - exact).abs() < 0.01 * exact, "{c} vs {exact}");
        }
        // The vertices crowd at small x, where the motion is small: their plain RMS is well below.
        assert!(per_vertex[0] < 0.8 * exact, "{} vs {exact}", per_vertex[0]);
        let bad = [[0u32, 1, 9999]];
        assert!(matches!(
            ccv_per_pair_on_surface(&frames, &bad),
            Err(MetricsError::FaceIndex { index: 9999, .. })
        ));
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
