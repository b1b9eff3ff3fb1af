//! Scoring extracted 2D curves against true visible curves: mean distance of extracted points to the
//! truth, and recall and precision by length within a tolerance, per curve and overall.

// Lengths are measured on polylines cut into pieces of at most SAMPLE_PX, each piece counted by its
// midpoint's distance to the other side, so the score does not depend on either side's point spacing.
// Curves are matched by name only: a left cuff called right is wrong twice (missed and spurious).

use serde::Serialize;

use super::skeleton::segment_distance;
use crate::garment::{CurveName, GarmentType};
use crate::recon::curves::stage::observed_name;

const SAMPLE_PX: f32 = 0.5;

/// A curve's visible pieces: its name and polylines in pixels.
pub type CurveRuns = (CurveName, Vec<Vec<[f32; 2]>>);

/// Sums for one curve, kept as sums so frames and captures add up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurveStats {
    pub curve: CurveName,
    /// Length of the true visible pieces, pixels.
    pub true_length: f64,
    /// Of that, the length within the tolerance of an extracted piece.
    pub recalled_length: f64,
    pub extracted_length: f64,
    /// Of the extracted length, what lies within the tolerance of the truth.
    pub precise_length: f64,
    /// Sum of extracted points' distances to the true pieces, over `points` points.
    pub distance_sum: f64,
    pub points: usize,
    /// Extracted points of a curve the truth does not show at all (no distance exists for them).
    pub unmatched_points: usize,
}

impl CurveStats {
    fn new(curve: CurveName) -> Self {
        Self {
            curve,
            true_length: 0.0,
            recalled_length: 0.0,
            extracted_length: 0.0,
            precise_length: 0.0,
            distance_sum: 0.0,
            points: 0,
            unmatched_points: 0,
        }
    }

    fn add(&mut self, o: &CurveStats) {
        self.true_length += o.true_length;
        self.recalled_length += o.recalled_length;
        self.extracted_length += o.extracted_length;
        self.precise_length += o.precise_length;
        self.distance_sum += o.distance_sum;
        self.points += o.points;
        self.unmatched_points += o.unmatched_points;
    }

    /// Mean distance of extracted points to the truth, pixels (0 with no matched points).
    pub fn mean_distance_px(&self) -> f64 {
        if self.points == 0 {
            0.0
        } else {
            self.distance_sum / self.points as f64
        }
    }

    /// Recall by length (1 when nothing is visible).
    pub fn recall(&self) -> f64 {
        if self.true_length > 0.0 {
            self.recalled_length / self.true_length
        } else {
            1.0
        }
    }

    /// Precision by length (1 when nothing was extracted).
    pub fn precision(&self) -> f64 {
        if self.extracted_length > 0.0 {
            self.precise_length / self.extracted_length
        } else {
            1.0
        }
    }
}

/// A score: overall numbers and the per-curve sums they come from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CurveScore {
    pub mean_distance_px: f64,
    pub recall_by_length: f64,
    pub precision_by_length: f64,
    pub per_curve: Vec<CurveStats>,
}

impl CurveScore {
    /// The score of several frames or captures together: sums per curve, then the ratios.
    pub fn combine<'a>(scores: impl IntoIterator<Item = &'a CurveScore>) -> CurveScore {
        let mut per: Vec<CurveStats> = Vec::new();
        for s in scores {
            for c in &s.per_curve {
                match per.iter_mut().find(|p| p.curve == c.curve) {
                    Some(p) => p.add(c),
                    None => per.push(*c),
                }
            }
        }
        Self::from_stats(per)
    }

    fn from_stats(per_curve: Vec<CurveStats>) -> CurveScore {
        let mut total = CurveStats::new(CurveName::Neck);
        for c in &per_curve {
            total.add(c);
        }
        CurveScore {
            mean_distance_px: total.mean_distance_px(),
            recall_by_length: total.recall(),
            precision_by_length: total.precision(),
            per_curve,
        }
    }

    pub fn curve(&self, name: CurveName) -> Option<&CurveStats> {
        self.per_curve.iter().find(|c| c.curve == name)
    }
}

/// Distance from p to the nearest segment of any polyline (a lone point counts as a segment).
fn distance_to(p: [f32; 2], lines: &[Vec<[f32; 2]>]) -> f32 {
    let mut best = f32::INFINITY;
    for l in lines {
        match l.len() {
            0 => {}
            1 => best = best.min(segment_distance(p, l[0], l[0])),
            _ => {
                for s in l.windows(2) {
                    best = best.min(segment_distance(p, s[0], s[1]));
                }
            }
        }
    }
    best
}

/// Length of `lines` within `tolerance` of `other`, and their total length.
fn covered(lines: &[Vec<[f32; 2]>], other: &[Vec<[f32; 2]>], tolerance: f32) -> (f64, f64) {
    let (mut near, mut total) = (0.0f64, 0.0f64);
    for l in lines {
        for s in l.windows(2) {
            let (a, b) = (s[0], s[1]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            if !len.is_finite() || len == 0.0 {
                continue;
            }
            let pieces = (len / SAMPLE_PX).ceil().max(1.0) as usize;
            let piece = len / pieces as f32;
            for k in 0..pieces {
                let t = (k as f32 + 0.5) / pieces as f32;
                let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                total += piece as f64;
                if distance_to(p, other) <= tolerance {
                    near += piece as f64;
                }
            }
        }
    }
    (near, total)
}

/// Scores extracted curves against the truth (visible polylines per curve name) with a tolerance in
/// pixels for recall and precision.
pub fn evaluate(
    extracted: &crate::recon::curves::stage::FrameCurves,
    truth: &[CurveRuns],
    tolerance_px: f32,
) -> CurveScore {
    let mut names: Vec<CurveName> = Vec::new();
    for c in extracted
        .curves
        .iter()
        .map(|c| c.0)
        .chain(truth.iter().map(|t| t.0))
    {
        if !names.contains(&c) {
            names.push(c);
        }
    }
    let gather = |set: &[(CurveName, Vec<Vec<[f32; 2]>>)], name: CurveName| -> Vec<Vec<[f32; 2]>> {
        set.iter()
            .filter(|(c, _)| *c == name)
            .flat_map(|(_, l)| l.iter().cloned())
            .collect()
    };
    let per_curve = names
        .into_iter()
        .map(|name| {
            let ex = gather(&extracted.curves, name);
            let tr = gather(truth, name);
            let mut s = CurveStats::new(name);
            (s.recalled_length, s.true_length) = covered(&tr, &ex, tolerance_px);
            (s.precise_length, s.extracted_length) = covered(&ex, &tr, tolerance_px);
            for p in ex.iter().flatten() {
                let d = distance_to(*p, &tr);
                if d.is_finite() {
                    s.distance_sum += d as f64;
                    s.points += 1;
                } else {
                    s.unmatched_points += 1;
                }
            }
            s
        })
        .collect();
    CurveScore::from_stats(per_curve)
}

/// The true visible curves of a frame keyed by curve name as `FrameCurves` is: per garment runs (as
/// `synth::FrameTruth::curves2d` holds them), with a bottom's waist left out under an upper garment.
pub fn truth_curves(per_garment: &[(GarmentType, Vec<CurveRuns>)], outfit: &[GarmentType]) -> Vec<CurveRuns> {
    let mut out: Vec<CurveRuns> = Vec::new();
    for (g, curves) in per_garment {
        for (c, runs) in curves {
            let Some(name) = observed_name(*g, *c, outfit) else {
                continue;
            };
            match out.iter_mut().find(|(n, _)| *n == name) {
                Some((_, r)) => r.extend(runs.iter().cloned()),
                None => out.push((name, runs.clone())),
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recon::curves::stage::FrameCurves;

    #[test]
    fn a_shifted_half_line_scores_as_expected() {
        let truth = vec![(CurveName::Neck, vec![vec![[0.0, 0.0], [10.0, 0.0]]])];
        let ex = FrameCurves {
            frame: 0,
            curves: vec![
                (CurveName::Neck, vec![vec![[0.0, 1.0], [5.0, 1.0]]]),
                (CurveName::LeftCuff, vec![vec![[50.0, 50.0], [54.0, 50.0]]]),
            ],
        };
        let s = evaluate(&ex, &truth, 1.0);
        let neck = s.curve(CurveName::Neck).unwrap();
        assert!((neck.mean_distance_px() - 1.0).abs() < 1e-9);
        assert!((neck.recall() - 0.5).abs() < 1e-6, "{}", neck.recall());
        assert!((neck.precision() - 1.0).abs() < 1e-9);
        let cuff = s.curve(CurveName::LeftCuff).unwrap();
        assert_eq!((cuff.points, cuff.unmatched_points), (0, 2));
        assert_eq!(cuff.precision(), 0.0);
        // Overall: 5 of 9 extracted px are precise; recall 5 of 10 true px.
        assert!((s.precision_by_length - 5.0 / 9.0).abs() < 1e-6);
        assert!((s.recall_by_length - 0.5).abs() < 1e-6);
        let both = CurveScore::combine([&s, &s]);
        assert!((both.recall_by_length - 0.5).abs() < 1e-6);
        assert_eq!(both.curve(CurveName::Neck).unwrap().points, 4);
    }

    #[test]
    fn the_waist_under_an_upper_garment_is_not_truth() {
        let run = vec![vec![[0.0, 0.0], [1.0, 0.0]]];
        let per = vec![
            (
                GarmentType::LongSleeveUpper,
                vec![(CurveName::UpperBottom, run.clone())],
            ),
            (
                GarmentType::LongPants,
                vec![
                    (CurveName::UpperBottom, run.clone()),
                    (CurveName::LeftPant, run.clone()),
                ],
            ),
        ];
        let outfit = [GarmentType::LongSleeveUpper, GarmentType::LongPants];
        let t = truth_curves(&per, &outfit);
        assert_eq!(t.len(), 2);
        assert_eq!(t[0], (CurveName::UpperBottom, run.clone()));
        let t = truth_curves(&per[1..], &[GarmentType::LongPants]);
        assert_eq!(t[0], (CurveName::UpperBottom, run));
    }
}
