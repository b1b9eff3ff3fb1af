//! Synthetic garment sequences for the export tests and benchmark: grids, open tubes and spheres whose
//! faces are counter-clockwise seen from outside, moving smoothly over the frames.

#![allow(dead_code)]

use std::f32::consts::TAU;

use recmv::export::{GarmentTrack, Sequence};
use recmv::garment::GarmentType;

/// Faces of a rows x cols vertex grid indexed `i * cols + j`; with `wrap`, column `cols - 1` joins column 0.
/// Stepping i then j gives the normal `d/di x d/dj`, which the callers point outwards.
pub fn grid_faces(rows: usize, cols: usize, wrap: bool) -> Vec<[u32; 3]> {
    let spans = if wrap { cols } else { cols - 1 };
    let at = |i: usize, j: usize| (i * cols + j % cols) as u32;
    let mut faces = Vec::with_capacity(2 * (rows - 1) * spans);
    for i in 0..rows - 1 {
        for j in 0..spans {
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
            faces.push([a, b, c]);
            faces.push([a, c, d]);
        }
    }
    faces
}

/// A wavy sheet facing the camera (normals towards -z), `n x n` vertices, 0.6 m wide, 2 m in front.
pub fn wavy_grid(name: &str, garment_type: GarmentType, n: usize, frames: usize) -> GarmentTrack {
    let point = |i: usize, j: usize, k: usize| {
        let (x, y) = (
            0.6 * j as f32 / (n - 1) as f32 - 0.3,
            0.6 * i as f32 / (n - 1) as f32 + 0.1,
        );
        let phase = TAU * (x / 0.3 + y / 0.5 + k as f32 / 30.0);
        [x + 0.001 * k as f32, y, 2.0 + 0.02 * phase.sin()]
    };
    let canonical = (0..n * n).map(|v| point(v / n, v % n, 0)).collect();
    let frames = (0..frames)
        .map(|k| (0..n * n).map(|v| point(v / n, v % n, k)).collect())
        .collect();
    GarmentTrack {
        name: name.into(),
        garment_type,
        faces: grid_faces(n, n, false),
        canonical,
        frames,
        colours: None,
    }
}

/// An open tube around the vertical (y, pointing down) axis, like a sleeveless torso: `rings x segments`
/// vertices, radius 0.15 m breathing by 5 %, swaying sideways over the frames.
pub fn tube(
    name: &str,
    garment_type: GarmentType,
    rings: usize,
    segments: usize,
    frames: usize,
) -> GarmentTrack {
    let point = |i: usize, j: usize, k: usize| {
        let phi = TAU * j as f32 / segments as f32;
        let y = -0.2 + 0.6 * i as f32 / (rings - 1) as f32;
        let r = 0.15 * (1.0 + 0.05 * (TAU * (k as f32 / 12.0 + y)).sin());
        [
            0.03 * (TAU * k as f32 / 20.0).sin() + r * phi.cos(),
            y,
            2.5 + r * phi.sin(),
        ]
    };
    let count = rings * segments;
    let canonical = (0..count).map(|v| point(v / segments, v % segments, 0)).collect();
    let frames = (0..frames)
        .map(|k| (0..count).map(|v| point(v / segments, v % segments, k)).collect())
        .collect();
    GarmentTrack {
        name: name.into(),
        garment_type,
        faces: grid_faces(rings, segments, true),
        canonical,
        frames,
        colours: None,
    }
}

/// A closed UV sphere of unit radius at the origin, with single pole vertices.
pub fn unit_sphere(rings: usize, segments: usize) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let mut vertices = vec![[0.0, 0.0, 1.0]];
    for i in 1..rings {
        let theta = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..segments {
            let phi = TAU * j as f32 / segments as f32;
            vertices.push([theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()]);
        }
    }
    let south = vertices.len() as u32;
    vertices.push([0.0, 0.0, -1.0]);
    let at = |i: usize, j: usize| (1 + (i - 1) * segments + j % segments) as u32;
    let mut faces = Vec::new();
    for j in 0..segments {
        faces.push([0, at(1, j), at(1, j + 1)]);
        faces.push([at(rings - 1, j), south, at(rings - 1, j + 1)]);
    }
    for i in 1..rings - 1 {
        for j in 0..segments {
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
            faces.push([a, b, c]);
            faces.push([a, c, d]);
        }
    }
    (vertices, faces)
}

/// Two garments (an upper tube and a lower wavy sheet) over `frames` frames.
pub fn sample_sequence(frames: usize, fps: f32) -> Sequence {
    Sequence {
        fps,
        garments: vec![
            tube("long_sleeve_upper", GarmentType::LongSleeveUpper, 16, 24, frames),
            wavy_grid("pants", GarmentType::LongPants, 12, frames),
        ],
    }
}

pub fn max_error(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| (0..3).map(move |c| (p[c] - q[c]).abs()))
        .fold(0.0, f32::max)
}
