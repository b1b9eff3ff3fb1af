//! One synthetic frame: body and garments posed, rasterized into one z-buffer, shaded, labelled, and
//! the true visible pieces of every feature curve read off the same z-buffer.

// A curve point is visible when the surface drawn at its pixel is one of the point's own faces, or is
// not nearer than the point by more than `CURVE_DEPTH_TOLERANCE` where that surface's plane passes
// the point's exact sub-pixel position (steep cloth near silhouettes needs no slope allowance).

use image::{GrayImage, RgbImage};

use super::garment::TrueGarment;
use super::shade::{self, BodyColours};
use crate::body::{BodyModel, SkinningTransforms};
use crate::camera::Camera;
use crate::garment::{CurveName, GarmentType};
use crate::geometry::PointGrid;
use crate::geometry::mesh::{add, dot, normalize, scale, sub, vertex_normals};
use crate::render::{Raster, RasterOptions, RenderError, rasterize_many};

/// Depth slack of the curve visibility test, metres: well under the stand-off between layers.
pub const CURVE_DEPTH_TOLERANCE: f32 = 0.005;
/// Garment vertices keep at least this much from the posed skin.
pub const POSED_CLEARANCE: f32 = 0.003;
/// Near plane of the rasterizer, metres.
const NEAR: f32 = 0.05;
/// Ambient share of the lighting; the rest is Lambert from a light beside the camera.
const AMBIENT: f32 = 0.3;
/// The light: up and to the right of the camera (OpenCV axes, y down).
const LIGHT: [f32; 3] = [0.5, -0.8, 0.0];

/// The visible runs of one curve of one garment in one frame.
pub type CurveRuns = (CurveName, Vec<Vec<[f32; 2]>>);

/// What stays the same in every frame.
pub(crate) struct Scene<'a> {
    pub body: &'a BodyModel,
    pub camera: &'a Camera,
    pub size: usize,
    pub body_labels: &'a [u8],
    pub colours: BodyColours,
    pub garments: &'a [TrueGarment],
    pub backdrop: [f32; 3],
}

pub(crate) struct Rendered {
    pub image: RgbImage,
    pub parsing: GrayImage,
    pub mask: GrayImage,
    pub curves: Vec<(GarmentType, Vec<CurveRuns>)>,
}

/// Poses a garment: skinning of the canonical mesh after its swing, then pushed out of the posed skin.
pub(crate) fn pose_garment(
    garment: &TrueGarment,
    skinning: &SkinningTransforms,
    twist: f32,
    offset: [f32; 2],
    skin: &PointGrid,
    skin_normals: &[[f32; 3]],
) -> Vec<[f32; 3]> {
    let pivot = garment.swing_pivot;
    let mut out: Vec<[f32; 3]> = garment
        .mesh
        .vertices
        .iter()
        .zip(&garment.weights)
        .zip(&garment.swing)
        .map(|((&p, w), &s)| {
            let q = if s > 0.0 {
                // Twist about the tube's axis, swing sideways, and rise a little as a pendulum does.
                let (sn, cs) = (twist * s).sin_cos();
                let (dx, dz) = (p[0] - pivot[0], p[2] - pivot[2]);
                let (ox, oz) = (offset[0] * s, offset[1] * s);
                let rise = (ox * ox + oz * oz) / (2.0 * garment.swing_length.max(0.1));
                [
                    pivot[0] + cs * dx + sn * dz + ox,
                    p[1] + rise,
                    pivot[2] - sn * dx + cs * dz + oz,
                ]
            } else {
                p
            };
            skinning.apply(w, q)
        })
        .collect();
    super::garment::push_outside(&mut out, skin, skin_normals, POSED_CLEARANCE);
    out
}

/// Depth of a screen-space triangle's plane at (u, v): 1/z is affine in screen space.
fn plane_depth(v: [[f32; 3]; 3], u: f32, w: f32) -> Option<f32> {
    let v = v.map(|p| p.map(f64::from));
    let (a, b, c, d) = (
        v[1][0] - v[0][0],
        v[1][1] - v[0][1],
        v[2][0] - v[0][0],
        v[2][1] - v[0][1],
    );
    let det = a * d - c * b;
    if det.abs() < 1e-12 {
        return None;
    }
    let (px, py) = (u as f64 - v[0][0], w as f64 - v[0][1]);
    let l1 = (px * d - py * c) / det;
    let l2 = (a * py - b * px) / det;
    let iz = (1.0 - l1 - l2) / v[0][2] + l1 / v[1][2] + l2 / v[2][2];
    (iz > 0.0).then(|| (1.0 / iz) as f32)
}

/// Visibility of vertex `vertex` of mesh `mesh` at screen position `p`.
fn vertex_visible(
    raster: &Raster,
    screens: &[Vec<[f32; 3]>],
    faces: &[&[[u32; 3]]],
    mesh: usize,
    vertex: u32,
) -> bool {
    let [u, v, z] = screens[mesh][vertex as usize];
    if z.is_nan() || z <= NEAR || !u.is_finite() || !v.is_finite() {
        return false;
    }
    let Some(i) = raster.index(u.round() as i64, v.round() as i64) else {
        return false;
    };
    if raster.face[i] == u32::MAX {
        return true;
    }
    let (m, f) = (raster.mesh[i] as usize, raster.face[i] as usize);
    let tri = faces[m][f];
    if m == mesh && tri.contains(&vertex) {
        return true;
    }
    let depth = plane_depth(tri.map(|k| screens[m][k as usize]), u, v).unwrap_or(raster.depth[i]);
    depth >= z - CURVE_DEPTH_TOLERANCE
}

/// Maximal runs of consecutive visible points of a closed loop (a fully visible loop is closed by
/// repeating its first point); runs of a single point are dropped.
pub(crate) fn visible_runs(points: &[[f32; 2]], visible: &[bool]) -> Vec<Vec<[f32; 2]>> {
    let n = points.len();
    if n == 0 {
        return Vec::new();
    }
    if visible.iter().all(|&v| v) {
        let mut run = points.to_vec();
        run.push(points[0]);
        return vec![run];
    }
    // Start just after a hidden point so no run wraps around the loop's start.
    let start = (0..n).find(|&i| !visible[i]).map_or(0, |i| (i + 1) % n);
    let mut runs = Vec::new();
    let mut cur: Vec<[f32; 2]> = Vec::new();
    for k in 0..n {
        let i = (start + k) % n;
        if visible[i] {
            cur.push(points[i]);
        } else if !cur.is_empty() {
            runs.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        runs.push(cur);
    }
    runs.retain(|r| r.len() >= 2);
    runs
}

/// Renders one frame from posed body and garment vertices.
pub(crate) fn render(
    scene: &Scene<'_>,
    body_vertices: &[[f32; 3]],
    garment_vertices: &[Vec<[f32; 3]>],
) -> Result<Rendered, RenderError> {
    let cam = scene.camera;
    let size = scene.size;
    let project = |pts: &[[f32; 3]]| -> Vec<[f32; 3]> { pts.iter().map(|&p| cam.screen(p)).collect() };
    // Garments first: a tie in depth goes to the mesh submitted first, and cloth lies on the skin.
    let mut screens: Vec<Vec<[f32; 3]>> = garment_vertices.iter().map(|g| project(g)).collect();
    screens.push(project(body_vertices));
    let mut faces: Vec<&[[u32; 3]]> = scene.garments.iter().map(|g| g.mesh.faces.as_slice()).collect();
    faces.push(&scene.body.faces);
    let meshes: Vec<crate::render::MeshView<'_>> = screens
        .iter()
        .map(|s| s.as_slice())
        .zip(faces.iter().copied())
        .collect();
    let raster = rasterize_many(
        &meshes,
        size,
        size,
        &RasterOptions {
            near: NEAR,
            parallel: false,
        },
    )?;
    let body_index = scene.garments.len();
    let world: Vec<&[[f32; 3]]> = garment_vertices
        .iter()
        .map(|g| g.as_slice())
        .chain(std::iter::once(body_vertices))
        .collect();
    let normals: Vec<Vec<[f32; 3]>> = world
        .iter()
        .zip(&faces)
        .map(|(v, f)| vertex_normals(v, f))
        .collect();
    let mut rgb = vec![0u8; size * size * 3];
    let mut parsing = vec![0u8; size * size];
    let mut mask = vec![0u8; size * size];
    let (fx, fy, cx, cy) = (cam.fx as f32, cam.fy as f32, cam.cx as f32, cam.cy as f32);
    for y in 0..size {
        for x in 0..size {
            let i = y * size + x;
            let colour = if raster.face[i] == u32::MAX {
                shade::background(x, y, size, size, scene.backdrop)
            } else {
                let (m, f, b) = (raster.mesh[i] as usize, raster.face[i] as usize, raster.bary[i]);
                let tri = faces[m][f];
                let (label, albedo) = if m == body_index {
                    let k = (0..3).max_by(|&a, &c| b[a].total_cmp(&b[c])).unwrap_or(0);
                    let label = scene.body_labels[tri[k] as usize];
                    (label, scene.colours.of_label(label).map(|c| c as f32))
                } else {
                    let g = &scene.garments[m];
                    let canon = &g.mesh.vertices;
                    let p: [f32; 3] = std::array::from_fn(|d| {
                        b[0] * canon[tri[0] as usize][d]
                            + b[1] * canon[tri[1] as usize][d]
                            + b[2] * canon[tri[2] as usize][d]
                    });
                    (
                        shade::garment_label(g.garment_type()),
                        shade::pattern_albedo(&g.params.pattern, p),
                    )
                };
                parsing[i] = label;
                mask[i] = 255;
                let nm = &normals[m];
                let mut n = normalize(add(
                    add(scale(nm[tri[0] as usize], b[0]), scale(nm[tri[1] as usize], b[1])),
                    scale(nm[tri[2] as usize], b[2]),
                ));
                let z = raster.depth[i];
                let p = [(x as f32 - cx) / fx * z, (y as f32 - cy) / fy * z, z];
                // Seen from either side, the lit side is the one facing the camera.
                if dot(n, p) > 0.0 {
                    n = scale(n, -1.0);
                }
                let lambert = dot(n, normalize(sub(LIGHT, p))).max(0.0);
                albedo.map(|c| c * (AMBIENT + (1.0 - AMBIENT) * lambert))
            };
            for k in 0..3 {
                rgb[3 * i + k] = colour[k].round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    let curves = scene
        .garments
        .iter()
        .enumerate()
        .map(|(gi, g)| {
            let runs = g
                .curves
                .iter()
                .map(|(name, lp)| {
                    let pts: Vec<[f32; 2]> = lp
                        .iter()
                        .map(|&v| {
                            let s = screens[gi][v as usize];
                            [s[0], s[1]]
                        })
                        .collect();
                    let vis: Vec<bool> = lp
                        .iter()
                        .map(|&v| vertex_visible(&raster, &screens, &faces, gi, v))
                        .collect();
                    (*name, visible_runs(&pts, &vis))
                })
                .collect();
            (g.garment_type(), runs)
        })
        .collect();
    let side = size as u32;
    Ok(Rendered {
        image: RgbImage::from_raw(side, side, rgb).expect("buffer is size * size * 3"),
        parsing: GrayImage::from_raw(side, side, parsing).expect("buffer is size * size"),
        mask: GrayImage::from_raw(side, side, mask).expect("buffer is size * size"),
        curves,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_split_at_hidden_points_and_wrap_around() {
        let pts: Vec<[f32; 2]> = (0..6).map(|i| [i as f32, 0.0]).collect();
        let vis = [true, true, false, true, true, true];
        let runs = visible_runs(&pts, &vis);
        assert_eq!(
            runs,
            vec![vec![[3.0, 0.0], [4.0, 0.0], [5.0, 0.0], [0.0, 0.0], [1.0, 0.0]]]
        );
        let vis = [true, false, true, true, false, false];
        assert_eq!(visible_runs(&pts, &vis), vec![vec![[2.0, 0.0], [3.0, 0.0]]]);
        assert_eq!(visible_runs(&pts, &[true; 6]).len(), 1);
        assert_eq!(visible_runs(&pts, &[true; 6])[0].len(), 7);
        assert!(visible_runs(&pts, &[false; 6]).is_empty());
    }

    #[test]
    fn plane_depth_is_exact_for_a_tilted_triangle() {
        // The plane z = 2 + 0.5 x in camera space, projected with f = 100 at the origin.
        let cam = |p: [f32; 3]| [100.0 * p[0] / p[2], 100.0 * p[1] / p[2], p[2]];
        let tri = [[0.0, 0.0, 2.0], [0.4, 0.0, 2.2], [0.0, 0.4, 2.0]].map(cam);
        let q = [0.1f32, 0.1, 2.05];
        let s = cam(q);
        let d = plane_depth(tri, s[0], s[1]).unwrap();
        assert!((d - 2.05).abs() < 1e-4, "{d}");
    }
}
