//! Cutting a triangle mesh along the zero level set of a per-vertex scalar, keeping the positive side.
//! New vertices sit on the crossing edges, so the cut becomes clean boundary loops.

use std::collections::HashMap;

use super::mesh::{Mesh, lerp};

/// Where a vertex of a clipped mesh came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VertexOrigin {
    /// An original vertex.
    Original(u32),
    /// A new vertex on the original edge (a, b) at `a + t (b - a)`.
    Edge { a: u32, b: u32, t: f32 },
}

/// The part of `mesh` where `values >= 0`, each triangle clipped exactly at the zero crossing (values are
/// interpolated linearly along edges). Orientation is preserved; unused vertices are dropped.
pub fn clip_by_values(mesh: &Mesh, values: &[f32]) -> (Mesh, Vec<VertexOrigin>) {
    let mut out_vertices = Vec::new();
    let mut origins = Vec::new();
    let mut original_map: HashMap<u32, u32> = HashMap::new();
    let mut edge_map: HashMap<(u32, u32), u32> = HashMap::new();
    let mut faces = Vec::new();
    let inside = |i: u32| values[i as usize] >= 0.0;
    for f in &mesh.faces {
        let count = f.iter().filter(|&&i| inside(i)).count();
        if count == 0 {
            continue;
        }
        let mut poly: Vec<u32> = Vec::with_capacity(4);
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if inside(a) {
                let id = *original_map.entry(a).or_insert_with(|| {
                    out_vertices.push(mesh.vertices[a as usize]);
                    origins.push(VertexOrigin::Original(a));
                    (out_vertices.len() - 1) as u32
                });
                poly.push(id);
            }
            if inside(a) != inside(b) {
                // One key per undirected edge so both faces share the new vertex.
                let (lo, hi) = (a.min(b), a.max(b));
                let id = *edge_map.entry((lo, hi)).or_insert_with(|| {
                    let (vl, vh) = (values[lo as usize], values[hi as usize]);
                    let t = (vl / (vl - vh)).clamp(0.0, 1.0);
                    out_vertices.push(lerp(mesh.vertices[lo as usize], mesh.vertices[hi as usize], t));
                    origins.push(VertexOrigin::Edge { a: lo, b: hi, t });
                    (out_vertices.len() - 1) as u32
                });
                poly.push(id);
            }
        }
        for k in 1..poly.len().saturating_sub(1) {
            faces.push([poly[0], poly[k], poly[k + 1]]);
        }
    }
    (Mesh::new(out_vertices, faces), origins)
}

/// Faces of the connected component (through shared edges) that contains face `seed`.
pub fn component_of_face(mesh: &Mesh, seed: usize) -> Vec<usize> {
    let mut edge_faces: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (fi, f) in mesh.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            edge_faces.entry((a.min(b), a.max(b))).or_default().push(fi);
        }
    }
    let mut seen = vec![false; mesh.faces.len()];
    let mut stack = vec![seed];
    let mut out = Vec::new();
    if seed >= mesh.faces.len() {
        return out;
    }
    seen[seed] = true;
    while let Some(fi) = stack.pop() {
        out.push(fi);
        let f = mesh.faces[fi];
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            for &g in &edge_faces[&(a.min(b), a.max(b))] {
                if !seen[g] {
                    seen[g] = true;
                    stack.push(g);
                }
            }
        }
    }
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid of n x n quads on [0, 1]^2.
    fn grid(n: usize) -> Mesh {
        crate::geometry::mesh::unit_grid(n)
    }

    #[test]
    fn clipping_a_square_by_a_circle_leaves_a_disc_with_a_round_boundary() {
        let m = grid(40);
        let values: Vec<f32> = m
            .vertices
            .iter()
            .map(|p| 0.3 - ((p[0] - 0.5).powi(2) + (p[1] - 0.5).powi(2)).sqrt())
            .collect();
        let (disc, origins) = clip_by_values(&m, &values);
        disc.check_manifold().unwrap();
        let loops = disc.boundary_loops().unwrap();
        assert_eq!(loops.len(), 1);
        // Every boundary vertex lies on the circle (linear interpolation of a smooth function).
        for &i in &loops[0] {
            let p = disc.vertices[i as usize];
            let r = ((p[0] - 0.5).powi(2) + (p[1] - 0.5).powi(2)).sqrt();
            assert!((r - 0.3).abs() < 2e-3, "{r}");
            assert!(
                matches!(origins[i as usize], VertexOrigin::Edge { .. }) || values_at(&origins, i, &values)
            );
        }
        let area = disc.area();
        let expected = std::f64::consts::PI * 0.09;
        assert!((area - expected).abs() / expected < 0.01, "{area} vs {expected}");
        assert_eq!(component_of_face(&disc, 0).len(), disc.faces.len());
    }

    fn values_at(origins: &[VertexOrigin], i: u32, values: &[f32]) -> bool {
        matches!(origins[i as usize], VertexOrigin::Original(o) if values[o as usize].abs() < 1e-6)
    }

    #[test]
    fn a_band_cut_splits_into_two_components() {
        let m = grid(20);
        let values: Vec<f32> = m.vertices.iter().map(|p| (p[0] - 0.5).abs() - 0.1).collect();
        let (cut, _) = clip_by_values(&m, &values);
        cut.check_manifold().unwrap();
        let left = component_of_face(&cut, 0);
        assert!(left.len() < cut.faces.len());
        assert!(left.iter().all(|&f| {
            cut.faces[f]
                .iter()
                .all(|&v| cut.vertices[v as usize][0] <= 0.4 + 1e-6)
        }));
    }
}
