//! Which vertices of a canonical surface a camera circling it can see: the part of a marching-cubes
//! surface that registration may fit to (its caps and inner folds were never seen).
//!
//! As REC-MV's `surface_finder`: horizontal views every 360/n degrees around the vertical axis, each a
//! z-buffer of the mesh alone; a vertex counts as seen when some view sees it.

use rayon::prelude::*;

use crate::camera::Camera;
use crate::geometry::Mesh;
use crate::geometry::mesh::{cross, normalize, points_bounds, sub};
use crate::render::{Occluders, RasterOptions, RenderError, mesh_vertices_visible};

/// Image side of each view; the garment fills about 90% of it.
const VIEW_SIZE: usize = 384;
/// Depth slack of the z-buffer test as a fraction of the mesh's radius.
const TOLERANCE: f32 = 0.004;

/// Per vertex: seen from at least one of `views` horizontal views around the mesh.
pub fn seen_from_around(mesh: &Mesh, views: usize) -> Result<Vec<bool>, RenderError> {
    let (lo, hi) = points_bounds(&mesh.vertices);
    let center = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let radius = 0.5
        * (0..3)
            .map(|k| (hi[k] - lo[k]).powi(2))
            .sum::<f32>()
            .sqrt()
            .max(1e-3);
    let per_view: Vec<Vec<bool>> = (0..views)
        .into_par_iter()
        .map(|v| {
            let angle = std::f32::consts::TAU * v as f32 / views as f32;
            let camera = orbit_camera(center, radius, angle);
            let screen: Vec<[f32; 3]> = mesh.vertices.iter().map(|&p| camera.screen(p)).collect();
            let options = RasterOptions {
                parallel: false,
                ..RasterOptions::default()
            };
            let occluders = Occluders::Own {
                width: VIEW_SIZE,
                height: VIEW_SIZE,
                options: &options,
            };
            mesh_vertices_visible(&screen, &mesh.faces, occluders, TOLERANCE * radius)
        })
        .collect::<Result<_, _>>()?;
    Ok((0..mesh.vertices.len())
        .map(|i| per_view.iter().any(|seen| seen[i]))
        .collect())
}

/// A pinhole camera on the horizontal circle around `center` at `angle` (0 looks along -z), level,
/// far enough that a sphere of `radius` fits the view.
fn orbit_camera(center: [f32; 3], radius: f32, angle: f32) -> Camera {
    let focal = VIEW_SIZE as f32 * 1.5;
    let distance = radius * (focal / (0.45 * VIEW_SIZE as f32)) + radius;
    let eye = [
        center[0] + distance * angle.sin(),
        center[1],
        center[2] + distance * angle.cos(),
    ];
    let forward = normalize(sub(center, eye));
    let down = [0.0, -1.0, 0.0];
    let right = normalize(cross(down, forward));
    let rotation = [right, down, forward].map(|r| r.map(f64::from));
    let translation = [0, 1, 2].map(|i| -(0..3).map(|k| rotation[i][k] * eye[k] as f64).sum::<f64>());
    let half = VIEW_SIZE as f64 / 2.0;
    Camera {
        rotation,
        translation,
        ..Camera::identity(focal as f64, focal as f64, half, half)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::shapes::uv_sphere;

    #[test]
    fn the_outside_of_a_sphere_is_seen_and_a_sphere_inside_it_is_not() {
        let outer = uv_sphere(0.5, [0.0; 3], 48, 24);
        let inner = uv_sphere(0.2, [0.0; 3], 24, 12);
        let offset = outer.vertices.len() as u32;
        let mut both = outer.clone();
        both.vertices.extend(&inner.vertices);
        both.faces
            .extend(inner.faces.iter().map(|f| f.map(|i| i + offset)));
        let seen = seen_from_around(&both, 12).unwrap();
        let outer_seen = seen[..offset as usize].iter().filter(|s| **s).count();
        let inner_seen = seen[offset as usize..].iter().filter(|s| **s).count();
        // Horizontal views see everything but the caps near the poles, which they graze.
        assert!(
            outer_seen as f64 > 0.85 * offset as f64,
            "{outer_seen} of {offset}"
        );
        assert_eq!(inner_seen, 0);
    }
}
