//! Mask IoU, and per-mesh visible silhouettes rendered through one z-buffer with a projection closure,
//! to compare each garment's rendered mask (occluded by the others) with its parsing-label mask.

use super::MetricsError;
use crate::render::{RasterOptions, rasterize_world};

/// `|a ∩ b| / |a ∪ b|` of two row-major masks of the same size; 1 when both are empty (they agree).
pub fn iou(a: &[bool], b: &[bool]) -> Result<f64, MetricsError> {
    if a.len() != b.len() {
        return Err(MetricsError::MaskSize {
            a: a.len(),
            b: b.len(),
        });
    }
    let (mut inter, mut union) = (0usize, 0usize);
    for (&x, &y) in a.iter().zip(b) {
        inter += (x && y) as usize;
        union += (x || y) as usize;
    }
    Ok(if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    })
}

/// Renders world-space meshes into one `width x height` z-buffer and returns, per mesh in input order, the
/// row-major mask of pixels where that mesh is the nearest surface. `project` maps a world point to
/// `[u, v, z_cam]` (pixels, centres on integers; z > 0 in front). Meshes only there to occlude (a body)
/// go in the list too; their masks are simply ignored.
pub fn visible_silhouettes<V, F, P>(
    meshes: &[(V, F)],
    project: P,
    width: usize,
    height: usize,
) -> Result<Vec<Vec<bool>>, MetricsError>
where
    V: AsRef<[[f32; 3]]> + Sync,
    F: AsRef<[[u32; 3]]> + Sync,
    P: Fn([f32; 3]) -> [f32; 3] + Sync,
{
    let raster = rasterize_world(meshes, project, width, height, &RasterOptions::default())?;
    let mut masks = vec![vec![false; width * height]; meshes.len()];
    for (i, &m) in raster.mesh.iter().enumerate() {
        if let Some(mask) = masks.get_mut(m as usize) {
            mask[i] = true;
        }
    }
    Ok(masks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_known_answers() {
        let a = [true, true, false, false];
        assert_eq!(iou(&a, &a).unwrap(), 1.0);
        assert_eq!(iou(&a, &[false, false, true, true]).unwrap(), 0.0);
        // 2 shared pixels of 5 in the union, then 2 of 4.
        let x = [true, true, true, true, false, false];
        let y = [false, false, true, true, true, false];
        assert_eq!(iou(&x, &y).unwrap(), 2.0 / 5.0);
        let y = [false, false, true, true, false, false];
        assert_eq!(iou(&x, &y).unwrap(), 0.5);
        assert_eq!(iou(&[false; 3], &[false; 3]).unwrap(), 1.0);
        assert!(matches!(
            iou(&a, &[true]),
            Err(MetricsError::MaskSize { a: 4, b: 1 })
        ));
    }

    /// An axis-aligned square of side `s` at depth `z`, lower corner `(x, y)`, as two triangles.
    fn square(x: f32, y: f32, s: f32, z: f32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let v = vec![[x, y, z], [x + s, y, z], [x + s, y + s, z], [x, y + s, z]];
        (v, vec![[0, 1, 2], [0, 2, 3]])
    }

    #[test]
    fn overlapping_squares_occlude_by_depth() {
        // World units are centimetres on a plane; the projection scales them to pixels and keeps z.
        // Edges sit on half-pixels, so each 0.2 m square covers exactly 20 x 20 pixel centres.
        let project = |p: [f32; 3]| [p[0] * 100.0, p[1] * 100.0, p[2]];
        let back = square(0.095, 0.095, 0.2, 3.0);
        let front = square(-0.005, -0.005, 0.2, 2.0);
        let masks = visible_silhouettes(&[back.clone(), front.clone()], project, 40, 40).unwrap();
        let count = |m: &Vec<bool>| m.iter().filter(|&&b| b).count();
        assert_eq!(count(&masks[1]), 400);
        // The back square loses its 10 x 10 overlap with the front one.
        assert_eq!(count(&masks[0]), 300);
        assert!(!masks[0][15 * 40 + 15] && masks[1][15 * 40 + 15]);
        assert!(masks[0][25 * 40 + 25]);
        // Order does not matter for occlusion, only depth.
        let swapped = visible_silhouettes(&[front, back], project, 40, 40).unwrap();
        assert_eq!(swapped[0], masks[1]);
        assert_eq!(swapped[1], masks[0]);
        // IoU of the visible back square against its full square: 300 / 400.
        let full = visible_silhouettes(&[square(0.095, 0.095, 0.2, 3.0)], project, 40, 40).unwrap();
        assert_eq!(iou(&masks[0], &full[0]).unwrap(), 0.75);
    }
}
