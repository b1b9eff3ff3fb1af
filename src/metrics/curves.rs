//! Feature-curve error against ground truth: the mean distance between a result's 3D curves and the true
//! ones (point to closed polyline, both directions, in cm), canonical and posed, read from curves.json files.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::MetricsError;

/// The on-disk layout shared by a result's `curves.json` and the truth's `gt/curves3d.json`:
/// `{"garments": {"<garment>": {"<curve>": {"canonical": [[x, y, z], ...], ...}}}}`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CurvesFile {
    pub garments: BTreeMap<String, BTreeMap<String, CurveEntry>>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CurveEntry {
    /// The closed, ordered loop in canonical space, metres.
    pub canonical: Vec<[f32; 3]>,
    /// The loop in each frame's world coordinates, when written.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub frames: Vec<Vec<[f32; 3]>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveError {
    pub garment: String,
    pub curve: String,
    /// Mean distance from result points to the true loop, cm.
    pub result_to_truth_cm: f64,
    /// Mean distance from true points to the result loop, cm.
    pub truth_to_result_cm: f64,
    /// The mean of both.
    pub error_cm: f64,
    /// The same both-ways mean between the posed loops, averaged over the evaluated frames that both
    /// files carry. Unlike the canonical error, it does not depend on the result's body shape being
    /// the true one: a wrong shape moves the canonical space, not where the cloth ends up.
    #[serde(default)]
    pub posed_cm: Option<f64>,
}

pub fn read_curves(path: &Path) -> Result<CurvesFile, MetricsError> {
    let text = std::fs::read_to_string(path).map_err(|source| MetricsError::Io {
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| MetricsError::Io {
        path: path.display().to_string(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
    })
}

/// Mean distance from each point of `a` to the closed polyline `b` (point to segment, f64).
pub fn mean_distance_to_loop(a: &[[f32; 3]], b: &[[f32; 3]]) -> Option<f64> {
    let n = b.len();
    if a.is_empty() || n < 2 {
        return None;
    }
    let f = |p: [f32; 3]| p.map(|x| x as f64);
    let dist = |p: [f64; 3]| -> f64 {
        (0..n)
            .map(|i| {
                let (s, e) = (f(b[i]), f(b[(i + 1) % n]));
                let d = [e[0] - s[0], e[1] - s[1], e[2] - s[2]];
                let len2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let t = if len2 > 0.0 {
                    (((p[0] - s[0]) * d[0] + (p[1] - s[1]) * d[1] + (p[2] - s[2]) * d[2]) / len2)
                        .clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (0..3)
                    .map(|k| (p[k] - s[k] - d[k] * t).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(f64::INFINITY, f64::min)
    };
    Some(a.iter().map(|p| dist(f(*p))).sum::<f64>() / a.len() as f64)
}

/// Both-ways mean distance between two loops, metres.
fn both_ways(a: &[[f32; 3]], b: &[[f32; 3]]) -> Option<(f64, f64)> {
    Some((mean_distance_to_loop(a, b)?, mean_distance_to_loop(b, a)?))
}

/// Errors of every curve present in both files (garment and curve names must match); the posed error
/// over `frames`.
pub fn curve_errors(result: &CurvesFile, truth: &CurvesFile, frames: &[usize]) -> Vec<CurveError> {
    let mut out = Vec::new();
    for (garment, curves) in &result.garments {
        let Some(true_curves) = truth.garments.get(garment) else {
            continue;
        };
        for (curve, entry) in curves {
            let Some(t) = true_curves.get(curve) else { continue };
            let Some((a, b)) = both_ways(&entry.canonical, &t.canonical) else {
                continue;
            };
            let posed: Vec<f64> = frames
                .iter()
                .filter_map(|&f| both_ways(entry.frames.get(f)?, t.frames.get(f)?))
                .map(|(a, b)| (a + b) * 50.0)
                .collect();
            out.push(CurveError {
                garment: garment.clone(),
                curve: curve.clone(),
                result_to_truth_cm: a * 100.0,
                truth_to_result_cm: b * 100.0,
                error_cm: (a + b) * 50.0,
                posed_cm: (!posed.is_empty()).then(|| posed.iter().sum::<f64>() / posed.len() as f64),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(r: f32, y: f32, n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let t = i as f32 / n as f32 * std::f32::consts::TAU;
                [r * t.cos(), y, r * t.sin()]
            })
            .collect()
    }

    #[test]
    fn a_loop_one_centimetre_away_has_error_one_centimetre() {
        let mut a = CurvesFile::default();
        let mut t = CurvesFile::default();
        a.garments.entry("skirt".into()).or_default().insert(
            "bottom_curve".into(),
            CurveEntry {
                canonical: circle(0.3, -0.51, 100),
                // Posed: 2 cm off in frame 0, 4 cm in frame 1.
                frames: vec![circle(0.3, -0.52, 100), circle(0.3, -0.54, 100)],
            },
        );
        t.garments.entry("skirt".into()).or_default().insert(
            "bottom_curve".into(),
            CurveEntry {
                canonical: circle(0.3, -0.5, 400),
                frames: vec![circle(0.3, -0.5, 400); 2],
            },
        );
        let e = curve_errors(&a, &t, &[0, 1]);
        assert_eq!(e.len(), 1);
        assert!((e[0].error_cm - 1.0).abs() < 1e-3, "{e:?}");
        let posed = e[0].posed_cm.unwrap();
        assert!((posed - 3.0).abs() < 1e-3, "{e:?}");
        assert!((curve_errors(&a, &t, &[1])[0].posed_cm.unwrap() - 4.0).abs() < 1e-3);
        // Frames a file does not carry are left out, and none at all gives no posed error.
        assert!((curve_errors(&a, &t, &[0, 7])[0].posed_cm.unwrap() - 2.0).abs() < 1e-3);
        assert_eq!(curve_errors(&a, &t, &[7])[0].posed_cm, None);
        let same = curve_errors(&t, &t, &[0, 1]);
        assert!(same[0].error_cm < 1e-6 && same[0].posed_cm.unwrap() < 1e-6);
    }
}
