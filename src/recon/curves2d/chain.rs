//! Boundary cracks into ordered polylines: cracks that share a pixel corner are chained into paths
//! (open ones from their ends, then closed loops), smoothed lightly, resampled and filtered by length.

// Crack midpoints of a digital boundary zigzag by up to half a pixel around the true line; a
// five-point moving average takes most of that out while moving a smooth curve by far less.

use std::collections::HashMap;

use super::ExtractOptions;
use super::rules::Edge;

/// Half-width of the moving average, in crack midpoints.
const SMOOTH_HALF: usize = 2;

/// The ordered polylines of one curve's cracks. Paths made only of background cracks are dropped
/// unless their cracks may stand free (see rules.rs).
pub(crate) fn polylines(edges: &[&Edge], options: &ExtractOptions) -> Vec<Vec<[f32; 2]>> {
    let mut out = Vec::new();
    for path in chain(edges) {
        let attached = path.iter().any(|&e| !edges[e].background || edges[e].free);
        if !attached {
            continue;
        }
        let closed = path.len() > 2 && {
            let (a, b) = (edges[path[0]], edges[path[path.len() - 1]]);
            a.corners.iter().any(|c| b.corners.contains(c))
        };
        let mids: Vec<[f32; 2]> = path.iter().map(|&e| edges[e].mid).collect();
        let smooth = smooth(&mids, closed);
        let mut line = smooth;
        if closed {
            line.push(line[0]);
        }
        if length(&line) < options.min_piece_px {
            continue;
        }
        out.push(resample(&line, options.spacing_px));
    }
    out
}

/// Paths of edge indices: each edge in exactly one path, consecutive edges sharing a corner.
fn chain(edges: &[&Edge]) -> Vec<Vec<usize>> {
    let mut at: HashMap<u32, Vec<usize>> = HashMap::with_capacity(edges.len() * 2);
    for (i, e) in edges.iter().enumerate() {
        for c in e.corners {
            at.entry(c).or_default().push(i);
        }
    }
    let mut used = vec![false; edges.len()];
    let mut paths = Vec::new();
    let walk = |start_edge: usize, from: u32, used: &mut Vec<bool>| -> Vec<usize> {
        let mut path = vec![start_edge];
        used[start_edge] = true;
        let mut e = start_edge;
        let mut corner = if edges[e].corners[0] == from {
            edges[e].corners[1]
        } else {
            edges[e].corners[0]
        };
        loop {
            let next = at
                .get(&corner)
                .and_then(|list| list.iter().copied().find(|&n| !used[n]));
            let Some(n) = next else { break };
            used[n] = true;
            path.push(n);
            e = n;
            corner = if edges[e].corners[0] == corner {
                edges[e].corners[1]
            } else {
                edges[e].corners[0]
            };
        }
        path
    };
    // Open paths start at corners of odd degree; what is left are loops. Corners in a fixed order keep
    // the result deterministic.
    let mut ends: Vec<u32> = at
        .iter()
        .filter(|(_, l)| l.len() % 2 == 1)
        .map(|(c, _)| *c)
        .collect();
    ends.sort_unstable();
    for c in ends {
        while let Some(&e) = at[&c].iter().find(|&&e| !used[e]) {
            paths.push(walk(e, c, &mut used));
        }
    }
    for e in 0..edges.len() {
        if !used[e] {
            paths.push(walk(e, edges[e].corners[0], &mut used));
        }
    }
    paths
}

fn smooth(points: &[[f32; 2]], closed: bool) -> Vec<[f32; 2]> {
    let n = points.len();
    if n < 3 {
        return points.to_vec();
    }
    (0..n)
        .map(|i| {
            // Open ends keep a symmetric (shrinking) window so they do not drift inwards.
            let half = if closed {
                SMOOTH_HALF.min((n - 1) / 2)
            } else {
                SMOOTH_HALF.min(i).min(n - 1 - i)
            };
            let (mut sx, mut sy) = (0.0f32, 0.0f32);
            for k in 0..=2 * half {
                let j = (i + n + k - half) % n;
                sx += points[j][0];
                sy += points[j][1];
            }
            let c = (2 * half + 1) as f32;
            [sx / c, sy / c]
        })
        .collect()
}

pub(crate) fn length(line: &[[f32; 2]]) -> f32 {
    line.windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
        .sum()
}

/// Points every `spacing` along the polyline, both ends kept; the last step is shorter than `spacing`.
pub(crate) fn resample(line: &[[f32; 2]], spacing: f32) -> Vec<[f32; 2]> {
    if line.len() < 2 || spacing <= 0.0 {
        return line.to_vec();
    }
    let total = length(line);
    if total <= 0.0 {
        return vec![line[0], line[line.len() - 1]];
    }
    let steps = (total / spacing).ceil().max(1.0) as usize;
    let step = total / steps as f32;
    let mut out = Vec::with_capacity(steps + 1);
    out.push(line[0]);
    let (mut seg, mut seg_start) = (0usize, 0.0f32);
    for k in 1..steps {
        let target = k as f32 * step;
        loop {
            let (a, b) = (line[seg], line[seg + 1]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            if seg_start + len >= target || seg + 2 >= line.len() {
                let t = if len > 0.0 {
                    ((target - seg_start) / len).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
                break;
            }
            seg_start += len;
            seg += 1;
        }
    }
    out.push(line[line.len() - 1]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::garment::CurveName;

    fn edge(corners: [u32; 2], mid: [f32; 2], background: bool) -> Edge {
        Edge {
            curve: CurveName::Neck,
            garment: crate::garment::GarmentType::LongSleeveUpper,
            background,
            free: false,
            corners,
            mid,
        }
    }

    #[test]
    fn a_straight_run_of_cracks_is_one_resampled_line() {
        // Horizontal cracks under pixels x = 0..10 of row 2 on an 11-wide map (corner row 3).
        let w = 11u32;
        let edges: Vec<Edge> = (0..10u32)
            .map(|x| edge([3 * (w + 1) + x, 3 * (w + 1) + x + 1], [x as f32, 2.5], false))
            .collect();
        let refs: Vec<&Edge> = edges.iter().rev().collect();
        let lines = polylines(&refs, &ExtractOptions::default());
        assert_eq!(lines.len(), 1);
        let l = &lines[0];
        assert!(l.iter().all(|p| (p[1] - 2.5).abs() < 1e-5));
        assert_eq!(l.len(), 6, "{l:?}");
        let xs: Vec<f32> = l.iter().map(|p| p[0]).collect();
        assert!((xs[0] - 0.0).abs() < 1e-5 || (xs[0] - 9.0).abs() < 1e-5);
        assert!((length(l) - 9.0).abs() < 1e-4);
    }

    #[test]
    fn background_only_paths_are_dropped_and_loops_close() {
        let w = 11u32;
        let lone: Vec<Edge> = (0..6u32)
            .map(|x| edge([3 * (w + 1) + x, 3 * (w + 1) + x + 1], [x as f32, 2.5], true))
            .collect();
        let refs: Vec<&Edge> = lone.iter().collect();
        assert!(polylines(&refs, &ExtractOptions::default()).is_empty());
        // The four cracks around pixel (5, 5): a closed square loop.
        let c = |x: u32, y: u32| y * (w + 1) + x;
        let sq = [
            edge([c(5, 5), c(6, 5)], [5.0, 4.5], false),
            edge([c(6, 5), c(6, 6)], [5.5, 5.0], false),
            edge([c(5, 6), c(6, 6)], [5.0, 5.5], false),
            edge([c(5, 5), c(5, 6)], [4.5, 5.0], false),
        ];
        let refs: Vec<&Edge> = sq.iter().collect();
        let lines = polylines(&refs, &ExtractOptions::default());
        assert_eq!(lines.len(), 0, "a 2-px loop is below the minimum piece length");
        let opts = ExtractOptions {
            min_piece_px: 0.5,
            ..ExtractOptions::default()
        };
        let lines = polylines(&refs, &opts);
        assert_eq!(lines.len(), 1);
        assert_eq!(lines[0].first(), lines[0].last());
    }

    #[test]
    fn resampling_keeps_ends_and_spacing() {
        let r = resample(&[[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]], 2.0);
        assert_eq!(r.first(), Some(&[0.0, 0.0]));
        assert_eq!(r.last(), Some(&[10.0, 5.0]));
        assert_eq!(r.len(), 9);
        for w in r.windows(2) {
            let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            assert!(d <= 2.0 + 1e-4, "{d}");
        }
    }
}
