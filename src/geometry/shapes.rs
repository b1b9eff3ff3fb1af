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
        f.push([0, at(1, i), at(1, i + 1)]);
        f.push([top, at(rings - 1, i + 1), at(rings - 1, i)]);
    }
    for j in 1..rings - 1 {
        for i in 0..seg {
            f.push([at(j, i), at(j + 1, i + 1), at(j, i + 1)]);
            f.push([at(j, i), at(j + 1, i), at(j + 1, i + 1)]);
        }
    }
    Mesh::new(v, f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_uv_sphere_winds_outward_and_holds_nearly_the_ball_volume() {
        let m = uv_sphere(0.5, [0.1, 0.2, 0.3], 64, 32);
        let volume: f64 = m
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| m.vertices[i as usize].map(f64::from));
                (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0
            })
            .sum();
        let ball = 4.0 / 3.0 * std::f64::consts::PI * 0.125;
        assert!(volume > 0.98 * ball && volume < ball, "{volume} vs {ball}");
    }
}
