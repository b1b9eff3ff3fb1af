//! Reference shapes with known geometry (closed UV spheres), for tests, benchmarks and metric checks.
//! Analytic answers (area, distance between concentric spheres) make them the project's known cases.

use super::Mesh;

/// A closed UV sphere of radius `r` around `center`: `seg` columns, `rings` bands, single-vertex poles,
/// so `seg * (rings - 1) + 2` vertices and no degenerate faces. Faces wind outwards.
pub fn uv_sphere(r: f64, center: [f64; 3], seg: usize, rings: usize) -> Mesh {
    let mut v = vec![[center[0] as f32, (center[1] - r) as f32, center[2] as f32]];
    for j in 1..rings {
        let th = std::f64::consts::PI * j as f64 / rings as f64;
        for i in 0..seg {
            let ph = std::f64::consts::TAU * i as f64 / seg as f64;
            let p = [th.sin() * ph.cos(), -th.cos(), th.sin() * ph.sin()];
            v.push([0, 1, 2].map(|k| (center[k] + r * p[k]) as f32));
        }
    }
    v.push([center[0] as f32, (center[1] + r) as f32, center[2] as f32]);
    let top = (v.len() - 1) as u32;
    let at = |j: usize, i: usize| (1 + (j - 1) * seg + i % seg) as u32;
    let mut f = Vec::new();
    for i in 0..seg {
        f.push([0, at(1, i + 1), at(1, i)]);
        f.push([top, at(rings - 1, i), at(rings - 1, i + 1)]);
    }
    for j in 1..rings - 1 {
        for i in 0..seg {
            f.push([at(j, i), at(j, i + 1), at(j + 1, i + 1)]);
            f.push([at(j, i), at(j + 1, i + 1), at(j + 1, i)]);
        }
    }
    Mesh::new(v, f)
}
