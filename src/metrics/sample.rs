//! Deterministic area-uniform point samples on triangle meshes, drawn with a small seeded PRNG.
//! Stratified over the cumulative area, so Chamfer estimates vary less from seed to seed.

use super::MetricsError;

/// SplitMix64 (Steele, Lea and Flood, 2014): 64 bits of state, passes BigCrush, and any seed is a good one,
/// which matters because seeds here are derived from frame and garment indices.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// A seed for one (garment, frame, side) from a base seed, so every surface gets its own stream.
pub(crate) fn derive_seed(seed: u64, parts: &[u64]) -> u64 {
    parts.iter().fold(SplitMix64::new(seed).next_u64(), |s, &p| {
        SplitMix64::new(s ^ p).next_u64()
    })
}

/// Checks face indices and vertex coordinates, so the samplers and distance queries can index freely.
pub(crate) fn check_mesh(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Result<(), MetricsError> {
    for (face, f) in faces.iter().enumerate() {
        if let Some(&index) = f.iter().find(|&&i| i as usize >= vertices.len()) {
            return Err(MetricsError::FaceIndex {
                face,
                index,
                vertices: vertices.len(),
            });
        }
    }
    match vertices.iter().position(|v| v.iter().any(|c| !c.is_finite())) {
        Some(vertex) => Err(MetricsError::NonFinite { vertex }),
        None => Ok(()),
    }
}

/// Twice the area of a triangle, in f64.
pub(crate) fn double_area(t: [[f32; 3]; 3]) -> f64 {
    let [a, b, c] = t.map(|v| v.map(f64::from));
    let (u, w) = ([0, 1, 2].map(|k| b[k] - a[k]), [0, 1, 2].map(|k| c[k] - a[k]));
    let n = [
        u[1] * w[2] - u[2] * w[1],
        u[2] * w[0] - u[0] * w[2],
        u[0] * w[1] - u[1] * w[0],
    ];
    (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

/// `n` area-uniform points on the mesh's triangles (see the module doc for the stratification); the same
/// seed gives the same points. Zero-area triangles are never chosen; a mesh without area is an error.
pub fn sample_surface(
    vertices: &[[f32; 3]],
    faces: &[[u32; 3]],
    n: usize,
    seed: u64,
) -> Result<Vec<[f32; 3]>, MetricsError> {
    Ok(sample_surface_faces(vertices, faces, n, seed)?
        .into_iter()
        .map(|(p, _)| p)
        .collect())
}

/// [`sample_surface`] with the face each point lies on.
pub fn sample_surface_faces(
    vertices: &[[f32; 3]],
    faces: &[[u32; 3]],
    n: usize,
    seed: u64,
) -> Result<Vec<([f32; 3], usize)>, MetricsError> {
    check_mesh(vertices, faces)?;
    let mut cumulative = Vec::with_capacity(faces.len());
    let mut total = 0.0f64;
    let mut last_positive = None;
    for (i, f) in faces.iter().enumerate() {
        let a = double_area(f.map(|k| vertices[k as usize]));
        if a > 0.0 {
            last_positive = Some(i);
        }
        total += a;
        cumulative.push(total);
    }
    let Some(last_positive) = last_positive else {
        return Err(MetricsError::EmptySurface);
    };
    let mut rng = SplitMix64::new(seed);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let target = (i as f64 + rng.next_f64()) / n as f64 * total;
        // The first triangle whose cumulative area passes the target; zero-area ones never do.
        let t = cumulative.partition_point(|&c| c <= target).min(last_positive);
        let [a, b, c] = faces[t].map(|k| vertices[k as usize].map(f64::from));
        let s = rng.next_f64().sqrt();
        let r = rng.next_f64();
        let w = [1.0 - s, s * (1.0 - r), s * r];
        out.push((
            [0, 1, 2].map(|k| (w[0] * a[k] + w[1] * b[k] + w[2] * c[k]) as f32),
            t,
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two triangles in the z = 0 plane with areas 1 and 3 (m²).
    fn two_triangles() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let v = vec![
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [10.0, 0.0, 0.0],
            [13.0, 0.0, 0.0],
            [10.0, 2.0, 0.0],
        ];
        (v, vec![[0, 1, 2], [3, 4, 5]])
    }

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // First outputs for seed 0 from the published reference implementation.
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        let x = SplitMix64::new(5).next_f64();
        assert!((0.0..1.0).contains(&x));
    }

    #[test]
    fn samples_split_by_area_and_stay_on_their_triangles() {
        let (v, f) = two_triangles();
        let n = 10_000;
        let pts = sample_surface(&v, &f, n, 42).unwrap();
        assert_eq!(pts.len(), n);
        let first: Vec<_> = pts.iter().filter(|p| p[0] < 5.0).collect();
        // Stratification puts exactly a quarter (within one sample) on the area-1 triangle.
        assert!((first.len() as i64 - n as i64 / 4).abs() <= 1, "{}", first.len());
        for p in &pts {
            assert_eq!(p[2], 0.0);
            if p[0] < 5.0 {
                assert!(p[0] >= 0.0 && p[1] >= 0.0 && p[0] / 2.0 + p[1] <= 1.0 + 1e-6);
            } else {
                assert!(p[0] >= 10.0 && p[1] >= 0.0 && (p[0] - 10.0) / 3.0 + p[1] / 2.0 <= 1.0 + 1e-6);
            }
        }
        // Uniform inside the triangle: the mean is the centroid (2/3, 1/3), to about 3 standard errors.
        let m = first
            .iter()
            .fold([0.0f64; 2], |s, p| [s[0] + p[0] as f64, s[1] + p[1] as f64])
            .map(|s| s / first.len() as f64);
        assert!(
            (m[0] - 2.0 / 3.0).abs() < 0.03 && (m[1] - 1.0 / 3.0).abs() < 0.015,
            "{m:?}"
        );
    }

    #[test]
    fn samples_are_deterministic_per_seed() {
        let (v, f) = two_triangles();
        assert_eq!(
            sample_surface(&v, &f, 100, 7).unwrap(),
            sample_surface(&v, &f, 100, 7).unwrap()
        );
        assert_ne!(
            sample_surface(&v, &f, 100, 7).unwrap(),
            sample_surface(&v, &f, 100, 8).unwrap()
        );
        assert_ne!(derive_seed(1, &[0, 1]), derive_seed(1, &[1, 0]));
    }

    #[test]
    fn degenerate_and_invalid_meshes_are_rejected() {
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        assert!(matches!(
            sample_surface(&v, &[[0, 1, 2]], 10, 0),
            Err(MetricsError::EmptySurface)
        ));
        assert!(matches!(
            sample_surface(&v, &[[0, 1, 3]], 10, 0),
            Err(MetricsError::FaceIndex {
                face: 0,
                index: 3,
                ..
            })
        ));
        let bad = vec![[0.0, 0.0, 0.0], [1.0, f32::NAN, 0.0], [0.0, 1.0, 0.0]];
        assert!(matches!(
            sample_surface(&bad, &[[0, 1, 2]], 10, 0),
            Err(MetricsError::NonFinite { vertex: 1 })
        ));
        // A zero-area face next to a real one is skipped, never sampled.
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 0.0, 0.0]];
        let pts = sample_surface(&v, &[[0, 1, 2], [0, 1, 3]], 1000, 3).unwrap();
        assert!(pts.iter().all(|p| p[0] + p[1] <= 1.0 + 1e-6));
    }
}
