//! Depth tests of projected points against a raster: curve-point and mesh-vertex visibility.
//! A point is visible when it is in the image and no drawn surface is nearer than its z - tolerance.

use super::raster::{Raster, RasterOptions, RenderError, rasterize};

/// How the raster's depth is read at a sub-pixel position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DepthSampling {
    /// The pixel whose centre is nearest (`round(u), round(v)`).
    #[default]
    Nearest,
    /// Bilinear over the four surrounding pixel centres. Empty neighbours (and ones outside the image)
    /// drop out and the remaining weights are renormalised; when they carry less than half the weight the
    /// position counts as empty. This follows sloped surfaces between pixel centres, where nearest
    /// sampling is off by up to half a pixel times the slope.
    Bilinear,
}

/// Depth of the drawn surface at `(u, v)`; `None` where nothing is drawn or outside the image.
pub fn sample_depth(raster: &Raster, u: f32, v: f32, sampling: DepthSampling) -> Option<f32> {
    match sampling {
        DepthSampling::Nearest => {
            let i = raster.index(u.round() as i64, v.round() as i64)?;
            let d = raster.depth[i];
            d.is_finite().then_some(d)
        }
        DepthSampling::Bilinear => {
            let (x0, y0) = (u.floor(), v.floor());
            let (fx, fy) = (u - x0, v - y0);
            let (x0, y0) = (x0 as i64, y0 as i64);
            let mut weight = 0.0f32;
            let mut sum = 0.0f32;
            for (dx, dy, w) in [
                (0, 0, (1.0 - fx) * (1.0 - fy)),
                (1, 0, fx * (1.0 - fy)),
                (0, 1, (1.0 - fx) * fy),
                (1, 1, fx * fy),
            ] {
                if let Some(i) = raster.index(x0 + dx, y0 + dy)
                    && raster.depth[i].is_finite()
                {
                    weight += w;
                    sum += w * raster.depth[i];
                }
            }
            (weight >= 0.5).then(|| sum / weight)
        }
    }
}

fn in_frame(raster: &Raster, u: f32, v: f32) -> bool {
    // NaN fails both comparisons, so a NaN point is out of frame.
    let (x, y) = (u.round(), v.round());
    x >= 0.0 && y >= 0.0 && (x as usize) < raster.width && (y as usize) < raster.height
}

/// Nearest-pixel visibility of a projected point `[u, v, z]`. Points outside the image, or with z <= 0 or
/// NaN, are not visible: they have no observation in this frame.
pub fn point_visible(raster: &Raster, point: [f32; 3], tolerance: f32) -> bool {
    point_visible_with(raster, point, tolerance, DepthSampling::Nearest)
}

/// `point_visible` with a choice of depth sampling.
pub fn point_visible_with(raster: &Raster, point: [f32; 3], tolerance: f32, sampling: DepthSampling) -> bool {
    let [u, v, z] = point;
    if z.is_nan() || z <= 0.0 || !in_frame(raster, u, v) {
        return false;
    }
    match sample_depth(raster, u, v, sampling) {
        Some(d) => d >= z - tolerance,
        None => true,
    }
}

/// `point_visible_with` for many points.
pub fn points_visible(
    raster: &Raster,
    points: &[[f32; 3]],
    tolerance: f32,
    sampling: DepthSampling,
) -> Vec<bool> {
    points
        .iter()
        .map(|&p| point_visible_with(raster, p, tolerance, sampling))
        .collect()
}

/// What the vertices of a mesh are tested against.
#[derive(Debug, Clone, Copy)]
pub enum Occluders<'a> {
    /// The mesh alone (self-occlusion), rasterized here.
    Own {
        width: usize,
        height: usize,
        options: &'a RasterOptions,
    },
    /// A raster made elsewhere, e.g. garments and body together from `rasterize_many`.
    Raster {
        raster: &'a Raster,
        sampling: DepthSampling,
    },
}

/// Visibility of every vertex of a mesh given in screen space.
///
/// With `Occluders::Own` a vertex is visible when the face drawn at its nearest pixel is one of its own;
/// otherwise the occluding depth is that face's plane evaluated at the vertex's sub-pixel position rather
/// than the pixel-centre depth, so steep surfaces need only a tolerance for the surface's sag between
/// neighbouring faces, not for its slope. Vertices at z <= near, non-finite or outside the image are not
/// visible.
pub fn mesh_vertices_visible(
    screen: &[[f32; 3]],
    faces: &[[u32; 3]],
    occluders: Occluders<'_>,
    tolerance: f32,
) -> Result<Vec<bool>, RenderError> {
    match occluders {
        Occluders::Raster { raster, sampling } => Ok(points_visible(raster, screen, tolerance, sampling)),
        Occluders::Own {
            width,
            height,
            options,
        } => {
            let raster = rasterize(screen, faces, width, height, options)?;
            Ok(screen
                .iter()
                .enumerate()
                .map(|(k, &[u, v, z])| {
                    if z.is_nan() || z <= options.near || !in_frame(&raster, u, v) {
                        return false;
                    }
                    let Some(i) = raster.index(u.round() as i64, v.round() as i64) else {
                        return false;
                    };
                    if raster.face[i] == u32::MAX {
                        return true;
                    }
                    let tri = faces[raster.face[i] as usize];
                    if tri.contains(&(k as u32)) {
                        return true;
                    }
                    let d = plane_depth(tri.map(|k| screen[k as usize]), u, v).unwrap_or(raster.depth[i]);
                    d >= z - tolerance
                })
                .collect())
        }
    }
}

/// Depth of a triangle's plane at screen position (u, v): 1/z is affine in screen space.
fn plane_depth(v: [[f32; 3]; 3], u: f32, w: f32) -> Option<f32> {
    let v = v.map(|p| p.map(f64::from));
    let (du1, dv1, du2, dv2) = (
        v[1][0] - v[0][0],
        v[1][1] - v[0][1],
        v[2][0] - v[0][0],
        v[2][1] - v[0][1],
    );
    let det = du1 * dv2 - du2 * dv1;
    if det == 0.0 {
        return None;
    }
    let (px, py) = (u as f64 - v[0][0], w as f64 - v[0][1]);
    let l1 = (px * dv2 - py * du2) / det;
    let l2 = (du1 * py - dv1 * px) / det;
    let iz = (1.0 - l1 - l2) / v[0][2] + l1 / v[1][2] + l2 / v[2][2];
    (iz > 0.0).then(|| (1.0 / iz) as f32)
}
