//! Indexed triangle mesh with the topology queries garments need: normals, areas, boundary loops,
//! manifold checks. Positions are f32 metres; faces are counter-clockwise seen from outside.

use std::collections::HashMap;

/// A triangle mesh: vertex positions and counter-clockwise faces.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    pub vertices: Vec<[f32; 3]>,
    pub faces: Vec<[u32; 3]>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MeshError {
    #[error("face {face} refers to vertex {index}, but the mesh has {count} vertices")]
    IndexOutOfRange { face: usize, index: u32, count: usize },
    #[error("face {face} repeats a vertex")]
    DegenerateFace { face: usize },
    #[error("edge ({a}, {b}) is shared by {count} faces; a manifold mesh has at most 2")]
    NonManifoldEdge { a: u32, b: u32, count: usize },
    #[error("edge ({a}, {b}) has the same direction in two faces: inconsistent orientation")]
    InconsistentOrientation { a: u32, b: u32 },
    #[error("vertex {vertex} is non-manifold: its faces form {fans} separate fans")]
    NonManifoldVertex { vertex: u32, fans: usize },
    #[error("boundary edges do not form simple loops at vertex {vertex}")]
    TangledBoundary { vertex: u32 },
}

pub fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}
pub fn normalize(a: [f32; 3]) -> [f32; 3] {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        [0.0, 0.0, 0.0]
    }
}
pub fn lerp(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

impl Mesh {
    pub fn new(vertices: Vec<[f32; 3]>, faces: Vec<[u32; 3]>) -> Self {
        Self { vertices, faces }
    }

    /// Checks indices and that no face repeats a vertex.
    pub fn validate_indices(&self) -> Result<(), MeshError> {
        let count = self.vertices.len();
        for (fi, f) in self.faces.iter().enumerate() {
            for &i in f {
                if i as usize >= count {
                    return Err(MeshError::IndexOutOfRange {
                        face: fi,
                        index: i,
                        count,
                    });
                }
            }
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
                return Err(MeshError::DegenerateFace { face: fi });
            }
        }
        Ok(())
    }

    /// Area-weighted vertex normals (unit length; zero for isolated vertices).
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        vertex_normals(&self.vertices, &self.faces)
    }

    /// Face normals scaled by twice the face area.
    pub fn face_area_normals(&self) -> Vec<[f32; 3]> {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.vertices[i as usize]);
                cross(sub(b, a), sub(c, a))
            })
            .collect()
    }

    pub fn area(&self) -> f64 {
        self.face_area_normals()
            .iter()
            .map(|n| 0.5 * norm(*n) as f64)
            .sum()
    }

    /// Number of faces on each undirected edge.
    pub fn edge_face_counts(&self) -> HashMap<(u32, u32), usize> {
        let mut counts = HashMap::with_capacity(self.faces.len() * 3 / 2 + 1);
        for f in &self.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                *counts.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        counts
    }

    /// Checks that the mesh is an oriented 2-manifold, possibly with boundary: every edge has one or two
    /// faces, shared edges run in opposite directions, and every vertex's faces form a single fan.
    pub fn check_manifold(&self) -> Result<(), MeshError> {
        self.validate_indices()?;
        let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &self.faces {
            for k in 0..3 {
                let e = (f[k], f[(k + 1) % 3]);
                let c = directed.entry(e).or_insert(0);
                *c += 1;
                if *c > 1 {
                    return Err(MeshError::InconsistentOrientation { a: e.0, b: e.1 });
                }
            }
        }
        for (&(a, b), &count) in &self.edge_face_counts() {
            if count > 2 {
                return Err(MeshError::NonManifoldEdge { a, b, count });
            }
        }
        // A vertex is manifold when walking around it through shared edges visits all its faces.
        let mut vertex_faces: Vec<Vec<usize>> = vec![Vec::new(); self.vertices.len()];
        for (fi, f) in self.faces.iter().enumerate() {
            for &v in f {
                vertex_faces[v as usize].push(fi);
            }
        }
        for (v, faces) in vertex_faces.iter().enumerate() {
            if faces.len() <= 1 {
                continue;
            }
            let fans = count_fans(v as u32, faces, &self.faces);
            if fans != 1 {
                return Err(MeshError::NonManifoldVertex {
                    vertex: v as u32,
                    fans,
                });
            }
        }
        Ok(())
    }

    /// Boundary loops as ordered vertex cycles, each following the faces' orientation (the surface lies
    /// to the left of the walk seen from outside). Loops are returned longest first.
    pub fn boundary_loops(&self) -> Result<Vec<Vec<u32>>, MeshError> {
        let counts = self.edge_face_counts();
        // A boundary edge appears in exactly one face, in that face's direction.
        let mut next: HashMap<u32, u32> = HashMap::new();
        for f in &self.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                if counts[&(a.min(b), a.max(b))] == 1 && next.insert(a, b).is_some() {
                    return Err(MeshError::TangledBoundary { vertex: a });
                }
            }
        }
        let mut starts: Vec<u32> = next.keys().copied().collect();
        starts.sort_unstable();
        let mut visited = std::collections::HashSet::new();
        let mut loops = Vec::new();
        for s in starts {
            if visited.contains(&s) {
                continue;
            }
            let mut lp = vec![s];
            visited.insert(s);
            let mut cur = s;
            loop {
                let Some(&n) = next.get(&cur) else {
                    return Err(MeshError::TangledBoundary { vertex: cur });
                };
                if n == s {
                    break;
                }
                if !visited.insert(n) {
                    return Err(MeshError::TangledBoundary { vertex: n });
                }
                lp.push(n);
                cur = n;
            }
            loops.push(lp);
        }
        loops.sort_by_key(|l| std::cmp::Reverse(l.len()));
        Ok(loops)
    }

    /// Euler characteristic V - E + F.
    pub fn euler_characteristic(&self) -> i64 {
        self.vertices.len() as i64 - self.edge_face_counts().len() as i64 + self.faces.len() as i64
    }

    /// Connected components by shared vertices (count).
    pub fn component_count(&self) -> usize {
        let mut parent: Vec<u32> = (0..self.vertices.len() as u32).collect();
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                p[x as usize] = p[p[x as usize] as usize];
                x = p[x as usize];
            }
            x
        }
        let mut used = vec![false; self.vertices.len()];
        for f in &self.faces {
            for k in 0..3 {
                used[f[k] as usize] = true;
                let (a, b) = (find(&mut parent, f[k]), find(&mut parent, f[(k + 1) % 3]));
                if a != b {
                    parent[a as usize] = b;
                }
            }
        }
        (0..self.vertices.len() as u32)
            .filter(|&v| used[v as usize] && find(&mut parent, v) == v)
            .count()
    }

    /// Drops vertices no face uses and renumbers; returns the map old index -> new index.
    pub fn compact(&mut self) -> Vec<Option<u32>> {
        let mut map = vec![None; self.vertices.len()];
        let mut verts = Vec::new();
        for f in &mut self.faces {
            for i in f.iter_mut() {
                let new = *map[*i as usize].get_or_insert_with(|| {
                    verts.push(self.vertices[*i as usize]);
                    (verts.len() - 1) as u32
                });
                *i = new;
            }
        }
        self.vertices = verts;
        map
    }

    /// Axis-aligned bounds (min, max); zeros for an empty mesh.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        points_bounds(&self.vertices)
    }
}

pub fn points_bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    if points.is_empty() {
        return ([0.0; 3], [0.0; 3]);
    }
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Area-weighted unit vertex normals of any vertex array with the given faces.
pub fn vertex_normals(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut normals = vec![[0.0f32; 3]; vertices.len()];
    for f in faces {
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        let n = cross(sub(b, a), sub(c, a));
        for &i in f {
            normals[i as usize] = add(normals[i as usize], n);
        }
    }
    normals.into_iter().map(normalize).collect()
}

fn count_fans(v: u32, faces: &[usize], all: &[[u32; 3]]) -> usize {
    // Two faces around v are adjacent when they share an edge through v.
    let others = |f: &[u32; 3]| -> [u32; 2] {
        let k = f.iter().position(|&x| x == v).unwrap_or(0);
        [f[(k + 1) % 3], f[(k + 2) % 3]]
    };
    let mut seen = vec![false; faces.len()];
    let mut fans = 0;
    for start in 0..faces.len() {
        if seen[start] {
            continue;
        }
        fans += 1;
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(i) = stack.pop() {
            let oi = others(&all[faces[i]]);
            for j in 0..faces.len() {
                if !seen[j] {
                    let oj = others(&all[faces[j]]);
                    if oi.iter().any(|x| oj.contains(x)) {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
    }
    fans
}

/// A grid of n x n squares on [0, 1]^2 (two triangles each), for tests of mesh algorithms.
#[cfg(test)]
pub(crate) fn unit_grid(n: usize) -> Mesh {
    let mut v = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            v.push([i as f32 / n as f32, j as f32 / n as f32, 0.0]);
        }
    }
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut f = Vec::new();
    for j in 0..n {
        for i in 0..n {
            f.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            f.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    Mesh::new(v, f)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Mesh {
        Mesh::new(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn square_has_one_boundary_loop_in_face_order() {
        let m = square();
        m.check_manifold().unwrap();
        let loops = m.boundary_loops().unwrap();
        assert_eq!(loops, vec![vec![0, 1, 2, 3]]);
        assert!((m.area() - 1.0).abs() < 1e-6);
        assert_eq!(m.euler_characteristic(), 1);
        let n = m.vertex_normals();
        assert!(n.iter().all(|n| (n[2] - 1.0).abs() < 1e-6));
    }

    #[test]
    fn tetrahedron_is_closed_and_flipped_face_is_caught() {
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut f = vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]];
        let m = Mesh::new(v.clone(), f.clone());
        m.check_manifold().unwrap();
        assert!(m.boundary_loops().unwrap().is_empty());
        assert_eq!(m.euler_characteristic(), 2);
        f[0] = [0, 1, 2];
        assert!(matches!(
            Mesh::new(v, f).check_manifold(),
            Err(MeshError::InconsistentOrientation { .. })
        ));
    }

    #[test]
    fn bowtie_vertex_is_non_manifold() {
        let m = Mesh::new(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [-1.0, 0.0, 0.0],
                [-1.0, -1.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 3, 4]],
        );
        assert!(matches!(
            m.check_manifold(),
            Err(MeshError::NonManifoldVertex { vertex: 0, fans: 2 })
        ));
    }
}
