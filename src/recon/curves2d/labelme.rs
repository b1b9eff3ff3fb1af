//! REC-MV LabelMe curve labels as a frame's curves: endpoint pairs snapped to the garment's label
//! contour along the shorter arc between them (as its tools/parsing_mask_to_fl.py does), polylines kept.

// The contour is the crack boundary of the owning garment's cleaned mask (all loops, holes included);
// REC-MV's morphological opening is left out since it would move the contour off the labelled mask.
// Its rule that a pair starting within 10 px of the previous pair's end stays raw is left out too: an
// unsnapped segment is a straight chord across whatever the garment does between its ends.

use super::chain::resample;
use super::{ExtractOptions, clean, outfit_curves};
use crate::capture::{Frame, LabelScheme};
use crate::garment::{CurveName, GarmentType};
use crate::recon::curves::stage::FrameCurves;

fn curve_named(label: &str) -> Option<CurveName> {
    let all = [
        CurveName::Neck,
        CurveName::LeftCuff,
        CurveName::RightCuff,
        CurveName::UpperBottom,
        CurveName::BottomCurve,
        CurveName::LeftPant,
        CurveName::RightPant,
        CurveName::Opening,
    ];
    all.into_iter().find(|c| c.as_str() == label.trim())
}

/// The garment whose contour a curve lies on: `upper_bottom` is the upper garment's hem when there is
/// one, else the bottom's waist.
fn owner(curve: CurveName, outfit: &[GarmentType]) -> Option<GarmentType> {
    let carries = |g: &&GarmentType| g.curves().contains(&curve);
    if curve == CurveName::UpperBottom {
        outfit
            .iter()
            .filter(carries)
            .find(|g| !g.is_bottom())
            .or_else(|| outfit.iter().find(carries))
            .copied()
    } else {
        outfit.iter().find(carries).copied()
    }
}

/// Closed crack-midpoint loops of a binary mask (outside the image counts as outside the mask),
/// each without its closing repeat.
fn contour_loops(mask: &[bool], w: usize, h: usize) -> Vec<Vec<[f32; 2]>> {
    // Cracks as (corner a, corner b, midpoint) with corners indexed y * (w + 1) + x.
    let inside = |x: i64, y: i64| {
        x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h && mask[y as usize * w + x as usize]
    };
    let corner = |x: i64, y: i64| (y * (w as i64 + 1) + x) as u32;
    let mut cracks: Vec<([u32; 2], [f32; 2])> = Vec::new();
    for y in 0..h as i64 {
        for x in 0..=w as i64 {
            // Between pixel (x - 1, y) and (x, y).
            if inside(x - 1, y) != inside(x, y) {
                cracks.push(([corner(x, y), corner(x, y + 1)], [x as f32 - 0.5, y as f32]));
            }
        }
    }
    for y in 0..=h as i64 {
        for x in 0..w as i64 {
            if inside(x, y - 1) != inside(x, y) {
                cracks.push(([corner(x, y), corner(x + 1, y)], [x as f32, y as f32 - 0.5]));
            }
        }
    }
    let mut at: std::collections::HashMap<u32, Vec<usize>> = std::collections::HashMap::new();
    for (i, (c, _)) in cracks.iter().enumerate() {
        for &k in c {
            at.entry(k).or_default().push(i);
        }
    }
    let mut used = vec![false; cracks.len()];
    let mut loops = Vec::new();
    for s in 0..cracks.len() {
        if used[s] {
            continue;
        }
        used[s] = true;
        let mut lp = vec![cracks[s].1];
        let mut corner_now = cracks[s].0[1];
        while let Some(n) = at[&corner_now].iter().copied().find(|&n| !used[n]) {
            used[n] = true;
            lp.push(cracks[n].1);
            let c = cracks[n].0;
            corner_now = if c[0] == corner_now { c[1] } else { c[0] };
        }
        loops.push(lp);
    }
    loops
}

fn dist2(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn nearest_index(lp: &[[f32; 2]], p: [f32; 2]) -> (usize, f32) {
    lp.iter()
        .enumerate()
        .map(|(i, q)| (i, dist2(*q, p)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or((0, f32::INFINITY), |(i, d)| (i, d.sqrt()))
}

/// Snaps the visible segment between endpoints `p0` and `p1` to a contour: the loop nearest to both
/// ends, along its shorter arc from the point nearest `p0` to the point nearest `p1`. None when an end
/// is farther than `max_px` from every loop (REC-MV then keeps the raw pair).
pub fn snap_pair(loops: &[Vec<[f32; 2]>], p0: [f32; 2], p1: [f32; 2], max_px: f32) -> Option<Vec<[f32; 2]>> {
    let (lp, i0, i1, d0, d1) = loops
        .iter()
        .filter(|l| l.len() >= 3)
        .map(|l| {
            let (i0, d0) = nearest_index(l, p0);
            let (i1, d1) = nearest_index(l, p1);
            (l, i0, i1, d0, d1)
        })
        .min_by(|a, b| (a.3 + a.4).total_cmp(&(b.3 + b.4)))?;
    if d0 > max_px || d1 > max_px {
        return None;
    }
    let n = lp.len();
    let arc = |from: usize, to: usize| -> Vec<[f32; 2]> {
        let mut out = vec![lp[from]];
        let mut i = from;
        while i != to {
            i = (i + 1) % n;
            out.push(lp[i]);
        }
        out
    };
    let forward = arc(i0, i1);
    let mut backward = arc(i1, i0);
    backward.reverse();
    let len = |a: &[[f32; 2]]| super::chain::length(a);
    Some(if len(&forward) <= len(&backward) {
        forward
    } else {
        backward
    })
}

/// The frame's curves from its REC-MV labels, or None when it has none this outfit can use. Labels
/// with an even number of points, at most `max_pair_points`, are endpoint pairs of visible segments;
/// longer labels are polylines and kept as given. Names not among the outfit's curves are skipped.
pub fn from_curve_labels(
    frame: &Frame,
    scheme: LabelScheme,
    outfit: &[GarmentType],
    options: &ExtractOptions,
) -> Option<FrameCurves> {
    let names = outfit_curves(outfit);
    let usable: Vec<(CurveName, &[[f32; 2]])> = frame
        .curve_labels
        .iter()
        .filter_map(|l| curve_named(&l.label).map(|c| (c, l.points.as_slice())))
        .filter(|(c, p)| names.contains(c) && p.len() >= 2)
        .collect();
    if usable.is_empty() {
        return None;
    }
    let (w, h) = (frame.parsing.width() as usize, frame.parsing.height() as usize);
    let mut labels = frame.parsing.as_raw().clone();
    clean::remove_specks(&mut labels, w, h, options.min_component_px);
    let mut contours: Vec<(GarmentType, Vec<Vec<[f32; 2]>>)> = Vec::new();
    let mut curves: Vec<(CurveName, Vec<Vec<[f32; 2]>>)> = names.iter().map(|&n| (n, Vec::new())).collect();
    for (curve, points) in usable {
        let pairs = points.len() % 2 == 0 && points.len() <= options.max_pair_points;
        let lines: Vec<Vec<[f32; 2]>> = if !pairs {
            vec![points.to_vec()]
        } else {
            let Some(g) = owner(curve, outfit) else {
                continue;
            };
            if !contours.iter().any(|(o, _)| *o == g) {
                let own = scheme.garment_labels(g);
                let mask: Vec<bool> = labels.iter().map(|l| own.contains(l)).collect();
                contours.push((g, contour_loops(&mask, w, h)));
            }
            let loops = &contours.iter().find(|(o, _)| *o == g).expect("just added").1;
            points
                .chunks_exact(2)
                .map(
                    |pair| match snap_pair(loops, pair[0], pair[1], options.snap_max_px) {
                        Some(arc) => resample(&arc, options.spacing_px),
                        None => vec![pair[0], pair[1]],
                    },
                )
                .collect()
        };
        if let Some((_, out)) = curves.iter_mut().find(|(c, _)| *c == curve) {
            out.extend(lines);
        }
    }
    Some(FrameCurves {
        frame: frame.index,
        curves,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rectangle_has_one_loop_through_its_crack_midpoints() {
        let (w, h) = (6, 5);
        let mut mask = vec![false; w * h];
        for y in 1..4 {
            for x in 1..5 {
                mask[y * w + x] = true;
            }
        }
        let loops = contour_loops(&mask, w, h);
        assert_eq!(loops.len(), 1);
        assert_eq!(loops[0].len(), 2 * (4 + 3));
        assert!(loops[0].contains(&[0.5, 2.0]) && loops[0].contains(&[2.0, 3.5]));
    }

    #[test]
    fn pairs_take_the_shorter_arc() {
        // A 20 x 10 rectangle's loop; the pair spans its bottom side.
        let (w, h) = (24, 14);
        let mut mask = vec![false; w * h];
        for y in 2..12 {
            for x in 2..22 {
                mask[y * w + x] = true;
            }
        }
        let loops = contour_loops(&mask, w, h);
        let arc = snap_pair(&loops, [3.0, 13.0], [20.0, 12.8], 10.0).unwrap();
        assert!(arc.iter().all(|p| (p[1] - 11.5).abs() < 1e-6), "{arc:?}");
        assert_eq!(arc.len(), 18);
        assert!(snap_pair(&loops, [3.0, 40.0], [20.0, 12.8], 10.0).is_none());
        assert_eq!(
            owner(
                CurveName::UpperBottom,
                &[GarmentType::LongPants, GarmentType::LongSleeveUpper]
            ),
            Some(GarmentType::LongSleeveUpper)
        );
        assert_eq!(
            owner(CurveName::UpperBottom, &[GarmentType::Skirt]),
            Some(GarmentType::Skirt)
        );
        assert_eq!(curve_named("left_pant"), Some(CurveName::LeftPant));
        assert_eq!(curve_named("sleeve"), None);
    }
}
