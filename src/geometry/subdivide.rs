//! Edge-midpoint (1-to-4) subdivision of open triangle meshes that keeps given edge loops (garment
//! boundaries) as loops, and densification to a target vertex count, with each new vertex's two parents.
//!
//! New vertices are appended after the old ones, so old indices stay valid and every new vertex's parents
//! have smaller indices than it: per-vertex data (skinning weights) extends in one pass in index order.

use std::collections::HashMap;

use super::mesh::{Mesh, MeshError, add, scale};

/// The vertex count registration densifies garment templates to (DESIGN.md, "Making it fit a CPU").
pub const DEFAULT_TARGET_VERTICES: usize = 12_000;

/// Subdivision never runs more levels than this: 4^8 times the faces is past any garment's budget.
const MAX_LEVELS: usize = 8;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SubdivideError {
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("loop {index} has {len} vertices; a loop needs at least 3")]
    LoopTooShort { index: usize, len: usize },
    #[error("loop {index} steps from vertex {a} to vertex {b}, which share no face edge")]
    LoopOffEdges { index: usize, a: u32, b: u32 },
}

/// A subdivided mesh with its loops re-indexed and where each new vertex came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Subdivided {
    pub mesh: Mesh,
    /// The input loops in the same order, each with the midpoints of its edges between their ends.
    pub loops: Vec<Vec<u32>>,
    /// Vertex count of the input mesh; vertices from this index on are midpoints.
    pub original_vertices: usize,
    /// `parents[k]` are the two vertices whose midpoint is vertex `original_vertices + k`.
    pub parents: Vec<[u32; 2]>,
    /// How many 1-to-4 steps were applied.
    pub levels: usize,
}

impl Subdivided {
    fn unchanged(mesh: &Mesh, loops: &[Vec<u32>]) -> Self {
        Self {
            mesh: mesh.clone(),
            loops: loops.to_vec(),
            original_vertices: mesh.vertices.len(),
            parents: Vec::new(),
            levels: 0,
        }
    }

    /// Per-vertex values of the input mesh extended to the output: each midpoint gets its parents' mean.
    /// `values` must have one entry per input vertex.
    pub fn interpolate<const N: usize>(&self, values: &[[f32; N]]) -> Vec<[f32; N]> {
        let mut out = values.to_vec();
        out.reserve(self.parents.len());
        for &[a, b] in &self.parents {
            let (a, b) = (out[a as usize], out[b as usize]);
            out.push(std::array::from_fn(|k| 0.5 * (a[k] + b[k])));
        }
        out
    }
}

/// Each undirected edge `(min, max)` with its index into the edge list.
type EdgeIndex = HashMap<(u32, u32), u32>;

/// Undirected edges in first-seen face order, each with its index.
fn edge_index(faces: &[[u32; 3]]) -> (Vec<[u32; 2]>, EdgeIndex) {
    let mut edges = Vec::with_capacity(faces.len() * 3 / 2 + 1);
    let mut index = HashMap::with_capacity(faces.len() * 3 / 2 + 1);
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            index.entry((a.min(b), a.max(b))).or_insert_with(|| {
                edges.push([a.min(b), a.max(b)]);
                (edges.len() - 1) as u32
            });
        }
    }
    (edges, index)
}

fn check_loops(loops: &[Vec<u32>], index: &EdgeIndex) -> Result<(), SubdivideError> {
    for (i, lp) in loops.iter().enumerate() {
        if lp.len() < 3 {
            return Err(SubdivideError::LoopTooShort {
                index: i,
                len: lp.len(),
            });
        }
        for k in 0..lp.len() {
            let (a, b) = (lp[k], lp[(k + 1) % lp.len()]);
            if !index.contains_key(&(a.min(b), a.max(b))) {
                return Err(SubdivideError::LoopOffEdges { index: i, a, b });
            }
        }
    }
    Ok(())
}

/// One 1-to-4 step: a vertex at every edge midpoint, each face split into three corner faces and the
/// middle one, orientation kept. `loops` are closed edge cycles of the mesh (usually its boundary loops).
pub fn subdivide(mesh: &Mesh, loops: &[Vec<u32>]) -> Result<Subdivided, SubdivideError> {
    mesh.validate_indices()?;
    let (edges, index) = edge_index(&mesh.faces);
    check_loops(loops, &index)?;
    let base = mesh.vertices.len() as u32;
    let mid = |a: u32, b: u32| base + index[&(a.min(b), a.max(b))];
    let mut vertices = mesh.vertices.clone();
    vertices.extend(
        edges
            .iter()
            .map(|&[a, b]| scale(add(mesh.vertices[a as usize], mesh.vertices[b as usize]), 0.5)),
    );
    let mut faces = Vec::with_capacity(mesh.faces.len() * 4);
    for &[a, b, c] in &mesh.faces {
        let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
        faces.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
    }
    let loops = loops
        .iter()
        .map(|lp| {
            (0..lp.len())
                .flat_map(|k| [lp[k], mid(lp[k], lp[(k + 1) % lp.len()])])
                .collect()
        })
        .collect();
    Ok(Subdivided {
        mesh: Mesh::new(vertices, faces),
        loops,
        original_vertices: mesh.vertices.len(),
        parents: edges,
        levels: 1,
    })
}

/// Subdivides until the vertex count is about `target`. Rule: take another step while the count is
/// under `target / 2`, or while the next step's count (`V + E`, known before subdividing) is closer to
/// `target` than the current one. A step roughly quadruples the count, so the result lands in about
/// `[target / 2, 2 * target]`; a mesh already at or past the target is returned unchanged.
pub fn densify_to(mesh: &Mesh, loops: &[Vec<u32>], target: usize) -> Result<Subdivided, SubdivideError> {
    let mut out = Subdivided::unchanged(mesh, loops);
    mesh.validate_indices()?;
    check_loops(loops, &edge_index(&mesh.faces).1)?;
    while out.levels < MAX_LEVELS && !mesh.faces.is_empty() {
        let v = out.mesh.vertices.len();
        let next = v + edge_index(&out.mesh.faces).0.len();
        if !(2 * v < target || next.abs_diff(target) < v.abs_diff(target)) {
            break;
        }
        let step = subdivide(&out.mesh, &out.loops)?;
        out.mesh = step.mesh;
        out.loops = step.loops;
        out.parents.extend(step.parents);
        out.levels += 1;
    }
    Ok(out)
}

/// An open tube along y (two boundary loops, faces outward): `seg` columns and `rings` bands of radius `r`
/// from y = 0 to y = `height`; `(rings + 1) * seg` vertices. The known case for subdivision and
/// registration in tests and benchmarks.
pub fn tube(seg: usize, rings: usize, r: f32, height: f32) -> Mesh {
    let mut v = Vec::new();
    for j in 0..=rings {
        for i in 0..seg {
            let a = std::f32::consts::TAU * i as f32 / seg as f32;
            v.push([r * a.cos(), height * j as f32 / rings as f32, r * a.sin()]);
        }
    }
    let at = |i: usize, j: usize| (j * seg + i % seg) as u32;
    let mut f = Vec::new();
    for j in 0..rings {
        for i in 0..seg {
            f.push([at(i, j), at(i, j + 1), at(i + 1, j + 1)]);
            f.push([at(i, j), at(i + 1, j + 1), at(i + 1, j)]);
        }
    }
    Mesh::new(v, f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::unit_grid;

    fn tube(seg: usize, rings: usize) -> Mesh {
        super::tube(seg, rings, 1.0, 2.0)
    }

    fn edge_count(m: &Mesh) -> usize {
        m.edge_face_counts().len()
    }

    #[test]
    fn one_step_counts_euler_and_exact_midpoints() {
        for m in [unit_grid(3), tube(8, 3)] {
            let loops = m.boundary_loops().unwrap();
            let s = subdivide(&m, &loops).unwrap();
            let (v, e, f) = (m.vertices.len(), edge_count(&m), m.faces.len());
            let boundary: usize = loops.iter().map(Vec::len).sum();
            assert_eq!(s.mesh.vertices.len(), v + e);
            assert_eq!(s.mesh.faces.len(), 4 * f);
            assert_eq!(edge_count(&s.mesh), 2 * e + 3 * f);
            assert_eq!(s.loops.iter().map(Vec::len).sum::<usize>(), 2 * boundary);
            assert_eq!(s.mesh.euler_characteristic(), m.euler_characteristic());
            s.mesh.check_manifold().unwrap();
            assert_eq!(s.parents.len(), e);
            for (k, &[a, b]) in s.parents.iter().enumerate() {
                let (pa, pb) = (m.vertices[a as usize], m.vertices[b as usize]);
                let expect = [0, 1, 2].map(|d| (pa[d] + pb[d]) * 0.5);
                assert_eq!(s.mesh.vertices[v + k], expect);
                assert!(m.edge_face_counts().contains_key(&(a.min(b), a.max(b))));
            }
            // Old vertices keep their index and position.
            assert_eq!(&s.mesh.vertices[..v], &m.vertices[..]);
        }
    }

    #[test]
    fn loops_stay_the_boundary_loops_in_order() {
        let m = tube(6, 2);
        let mut loops = m.boundary_loops().unwrap();
        // Start the second loop elsewhere: the output must keep the caller's start and direction.
        loops[1].rotate_left(2);
        let d = densify_to(&m, &loops, 1000).unwrap();
        assert!(d.levels >= 2);
        let mut mesh_loops = d.mesh.boundary_loops().unwrap();
        assert_eq!(d.loops.len(), mesh_loops.len());
        for (ours, orig) in d.loops.iter().zip(&loops) {
            assert_eq!(ours[0], orig[0]);
            assert_eq!(ours.len(), orig.len() << d.levels);
            // Every original loop vertex sits at its own stride, in the original order.
            let stride = 1 << d.levels;
            let picked: Vec<u32> = ours.iter().step_by(stride).copied().collect();
            assert_eq!(&picked, orig);
            let pos = mesh_loops.iter().position(|l| l.contains(&ours[0])).unwrap();
            let mut theirs = mesh_loops.remove(pos);
            let s = theirs.iter().position(|&x| x == ours[0]).unwrap();
            theirs.rotate_left(s);
            assert_eq!(ours, &theirs);
        }
    }

    #[test]
    fn densify_follows_the_documented_rule() {
        let m = tube(16, 8); // 144 vertices
        let d = densify_to(&m, &m.boundary_loops().unwrap(), DEFAULT_TARGET_VERTICES).unwrap();
        // 144 -> 544 -> 2112 -> 8320 -> 33024: 8320 is the first count past 6000 and nearer than 33024.
        assert_eq!(d.levels, 3);
        assert_eq!(d.mesh.vertices.len(), 8320);
        assert_eq!(d.original_vertices, 144);
        assert_eq!(d.parents.len(), 8320 - 144);
        // 2112 is nearer to 4000 than 8320 is, and not under 2000.
        assert_eq!(densify_to(&m, &[], 4000).unwrap().mesh.vertices.len(), 2112);
        // Under half the target forces a step even when the step overshoots further.
        assert_eq!(densify_to(&m, &[], 1100).unwrap().mesh.vertices.len(), 2112);
        assert_eq!(densify_to(&m, &[], 100).unwrap().levels, 0);
        // Parents always precede their child, so interpolation in one pass reproduces the positions.
        assert!(
            d.parents
                .iter()
                .enumerate()
                .all(|(k, p)| p[0].max(p[1]) < (144 + k) as u32)
        );
        let again = d.interpolate(&m.vertices);
        for (a, b) in again.iter().zip(&d.mesh.vertices) {
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-6));
        }
    }

    #[test]
    fn loops_off_the_mesh_are_refused() {
        let m = unit_grid(2);
        assert_eq!(
            subdivide(&m, &[vec![0, 1]]),
            Err(SubdivideError::LoopTooShort { index: 0, len: 2 })
        );
        assert_eq!(
            densify_to(&m, &[vec![0, 1, 8]], 100),
            Err(SubdivideError::LoopOffEdges { index: 0, a: 1, b: 8 })
        );
        let bad = Mesh::new(vec![[0.0; 3]; 2], vec![[0, 1, 2]]);
        assert!(matches!(subdivide(&bad, &[]), Err(SubdivideError::Mesh(_))));
    }
}
