//! Closing an open mesh: each boundary loop gets a fan of triangles to its centroid, oriented like the
//! faces beside it, so a garment cut open at its curves becomes a closed surface with an inside.

use std::collections::HashSet;

use super::mesh::{Mesh, MeshError};

/// The closed mesh and, for each face, whether it belongs to a cap (cap faces come after the mesh's own).
#[derive(Debug, Clone, PartialEq)]
pub struct Capped {
    pub mesh: Mesh,
    /// Faces `0..first_cap_face` are the open mesh's own.
    pub first_cap_face: usize,
}

impl Capped {
    pub fn is_cap(&self, face: usize) -> bool {
        face >= self.first_cap_face
    }
}

/// Closes every boundary loop of `mesh` with a centroid fan. Each loop is a cycle of boundary vertices in
/// either direction; the fan takes the direction that makes every cap edge meet its neighbour face in
/// the opposite sense (a consistently oriented, closed result). Loops must be the mesh's boundary loops.
pub fn cap_loops(mesh: &Mesh, loops: &[Vec<u32>]) -> Result<Capped, MeshError> {
    mesh.validate_indices()?;
    let directed: HashSet<(u32, u32)> = mesh
        .faces
        .iter()
        .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
        .collect();
    let mut vertices = mesh.vertices.clone();
    let mut faces = mesh.faces.clone();
    for lp in loops.iter().filter(|l| l.len() >= 3) {
        let centroid = centroid(lp.iter().map(|&i| vertices[i as usize]));
        let c = vertices.len() as u32;
        vertices.push(centroid);
        let forward = lp
            .iter()
            .zip(lp.iter().cycle().skip(1))
            .filter(|&(&a, &b)| directed.contains(&(a, b)))
            .count();
        let follows_faces = 2 * forward >= lp.len();
        for (&a, &b) in lp.iter().zip(lp.iter().cycle().skip(1)) {
            faces.push(if follows_faces { [b, a, c] } else { [a, b, c] });
        }
    }
    Ok(Capped {
        first_cap_face: mesh.faces.len(),
        mesh: Mesh::new(vertices, faces),
    })
}

fn centroid(points: impl Iterator<Item = [f32; 3]>) -> [f32; 3] {
    let (mut sum, mut n) = ([0f64; 3], 0usize);
    for p in points {
        for k in 0..3 {
            sum[k] += f64::from(p[k]);
        }
        n += 1;
    }
    sum.map(|s| (s / n.max(1) as f64) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An open cylinder of radius 1 and height 2 around +y, `n` vertices a ring, outward faces.
    fn tube(n: u32) -> (Mesh, Vec<Vec<u32>>) {
        let mut v = Vec::new();
        for ring in 0..2 {
            for i in 0..n {
                let a = i as f32 / n as f32 * std::f32::consts::TAU;
                v.push([a.cos(), ring as f32 * 2.0 - 1.0, -a.sin()]);
            }
        }
        let mut f = Vec::new();
        for i in 0..n {
            let j = (i + 1) % n;
            f.push([i, j, n + j]);
            f.push([i, n + j, n + i]);
        }
        let mesh = Mesh::new(v, f);
        let loops = mesh.boundary_loops().unwrap();
        (mesh, loops)
    }

    fn signed_volume(m: &Mesh) -> f64 {
        m.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| m.vertices[i as usize].map(f64::from));
                (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0
            })
            .sum()
    }

    #[test]
    fn a_capped_tube_is_closed_outward_and_holds_the_prism_volume() {
        let n = 64;
        let (mesh, loops) = tube(n);
        assert_eq!(loops.len(), 2);
        // One loop reversed: the fan must still orient by the faces, not by the order it was given.
        let given = vec![loops[0].clone(), loops[1].iter().rev().copied().collect()];
        let capped = cap_loops(&mesh, &given).unwrap();
        capped.mesh.check_manifold().unwrap();
        assert!(capped.mesh.boundary_loops().unwrap().is_empty());
        assert_eq!(capped.mesh.euler_characteristic(), 2);
        // A regular n-gon prism of circumradius 1 and height 2: volume n/2 sin(2 pi/n) * 2.
        let want = n as f64 * (std::f64::consts::TAU / n as f64).sin();
        let got = signed_volume(&capped.mesh);
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
        assert_eq!(capped.first_cap_face, mesh.faces.len());
        assert!(capped.is_cap(mesh.faces.len()) && !capped.is_cap(0));
    }

    #[test]
    fn a_bad_index_is_an_error() {
        let mesh = Mesh::new(vec![[0.0; 3]; 3], vec![[0, 1, 7]]);
        assert!(cap_loops(&mesh, &[vec![0, 1, 2]]).is_err());
    }
}
