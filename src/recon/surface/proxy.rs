//! The explicit proxy of an implicit surface: marching cubes of the SDF network over its garment's box,
//! coarse to fine, batched through the network, keeping the largest connected piece.
//!
//! A network fitted to samples of one garment can still cross zero far from them (a spurious blob in an
//! empty corner of the box); no garment is made of two pieces, so only the largest one is the garment.

use super::net::Sdf;
use crate::geometry::marching_cubes::{Grid, Isosurface, MarchingCubesError, extract_coarse_to_fine_batched};

/// Coarse cells are this many fine cells a side; only coarse cells near the zero set are refined.
const REFINE: usize = 4;
/// Bound on |grad f| assumed when skipping coarse cells; a trained SDF is close to 1, slack for the rest.
const LIPSCHITZ: f32 = 1.5;

/// The zero set of `sdf` on a grid of about `cells` cells along the box's longest side.
pub fn extract(sdf: &Sdf, cells: usize) -> Result<Isosurface, MarchingCubesError> {
    let n = cells.div_ceil(REFINE).max(1) * REFINE;
    let norm = sdf.normalization;
    let side = 2.0 * norm.scale;
    let cell = side / n as f32;
    let origin = norm.center.map(|c| c - norm.scale);
    let grid = Grid::new(origin, cell, [n; 3])?;
    let surface = extract_coarse_to_fine_batched(&grid, REFINE, LIPSCHITZ, &|p: &[[f32; 3]]| sdf.values(p))?;
    Ok(largest_piece(surface.surface))
}

/// The connected component with the most vertices, its grid edges kept in step.
fn largest_piece(surface: Isosurface) -> Isosurface {
    let n = surface.mesh.vertices.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn root(parent: &mut [u32], mut v: u32) -> u32 {
        while parent[v as usize] != v {
            parent[v as usize] = parent[parent[v as usize] as usize];
            v = parent[v as usize];
        }
        v
    }
    for f in &surface.mesh.faces {
        for k in 1..3 {
            let (a, b) = (root(&mut parent, f[0]), root(&mut parent, f[k]));
            parent[a as usize] = b;
        }
    }
    let roots: Vec<u32> = (0..n as u32).map(|v| root(&mut parent, v)).collect();
    let mut sizes = vec![0usize; n];
    roots.iter().for_each(|&r| sizes[r as usize] += 1);
    let Some(biggest) = (0..n).max_by_key(|&r| sizes[r]) else {
        return surface;
    };
    let mut mesh = surface.mesh;
    mesh.faces.retain(|f| roots[f[0] as usize] as usize == biggest);
    let map = mesh.compact();
    let mut edges = vec![surface.edges[0]; mesh.vertices.len()];
    for (old, new) in map.iter().enumerate() {
        if let (Some(new), Some(e)) = (new, surface.edges.get(old)) {
            edges[*new as usize] = *e;
        }
    }
    Isosurface { mesh, edges }
}
