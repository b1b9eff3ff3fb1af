//! OpenCV pinhole camera: projection, pixel rays and depth, and REC-MV's camera.npz convention.
//! Camera axes are OpenCV's: x right, y down, z forward.

use std::collections::HashMap;
use std::io::Cursor;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use crate::npy::{Array, NpyError};

/// Points closer to the camera plane than this (metres) do not project.
const MIN_DEPTH: f64 = 1e-6;
/// Tolerance on R·Rᵀ = I and det R = 1.
const ROTATION_TOLERANCE: f64 = 1e-4;
/// camera.npz is a handful of scalars; anything bigger is not a camera file.
const MAX_CAMERA_NPZ_BYTES: u64 = 1 << 20;

/// A pinhole camera: intrinsics in pixels and the world-to-camera transform X_cam = R·X_world + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    #[error("{field}: {value} is not a finite number")]
    NonFinite { field: String, value: f64 },
    #[error("{field}: focal length must be positive, found {value}")]
    NonPositiveFocal { field: String, value: f64 },
    #[error(
        "world_to_camera: the 3x3 block is not a rotation (max |R·Rᵀ − I| = {orthogonality_error:.3e}, det = {det:.6}; tolerance {ROTATION_TOLERANCE:e})"
    )]
    NotRotation { orthogonality_error: f64, det: f64 },
    #[error("world_to_camera: last row must be [0, 0, 0, 1], found {0:?}")]
    BadLastRow([f64; 4]),
    #[error("quat: a zero quaternion is not a rotation")]
    ZeroQuaternion,
    #[error("{key}: {reason}")]
    Npz { key: String, reason: String },
}

impl CameraError {
    /// The field the error is about, as it is named in capture.json's `camera` object or in camera.npz.
    pub fn field(&self) -> String {
        match self {
            CameraError::NonFinite { field, .. } | CameraError::NonPositiveFocal { field, .. } => {
                field.clone()
            }
            CameraError::NotRotation { .. } | CameraError::BadLastRow(_) => "world_to_camera".into(),
            CameraError::ZeroQuaternion => "quat".into(),
            CameraError::Npz { key, .. } => key.clone(),
        }
    }
}

impl Camera {
    /// A camera at the world origin looking down +z: the world is the camera frame (PeopleSnapshot).
    pub fn identity(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Camera {
            fx,
            fy,
            cx,
            cy,
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.0; 3],
        }
    }

    /// From a row-major 4x4 world-to-camera matrix [R t; 0 1]; refuses a non-rotation R.
    pub fn from_world_to_camera_4x4(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        m: [[f64; 4]; 4],
    ) -> Result<Self, CameraError> {
        for (r, row) in m.iter().enumerate() {
            for (c, &value) in row.iter().enumerate() {
                if !value.is_finite() {
                    return Err(CameraError::NonFinite {
                        field: format!("world_to_camera[{r}][{c}]"),
                        value,
                    });
                }
            }
        }
        let last = m[3];
        let expected = [0.0, 0.0, 0.0, 1.0];
        if last.iter().zip(expected).any(|(a, b)| (a - b).abs() > 1e-9) {
            return Err(CameraError::BadLastRow(last));
        }
        let camera = Camera {
            fx,
            fy,
            cx,
            cy,
            rotation: [
                [m[0][0], m[0][1], m[0][2]],
                [m[1][0], m[1][1], m[1][2]],
                [m[2][0], m[2][1], m[2][2]],
            ],
            translation: [m[0][3], m[1][3], m[2][3]],
        };
        camera.validate()?;
        Ok(camera)
    }

    /// The row-major 4x4 world-to-camera matrix, as capture.json stores it.
    pub fn world_to_camera_4x4(&self) -> [[f64; 4]; 4] {
        let r = &self.rotation;
        let t = &self.translation;
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// Checks every number is finite, both focal lengths are positive and R is a rotation.
    pub fn validate(&self) -> Result<(), CameraError> {
        for (field, value) in [("fx", self.fx), ("fy", self.fy), ("cx", self.cx), ("cy", self.cy)] {
            if !value.is_finite() {
                return Err(CameraError::NonFinite {
                    field: field.into(),
                    value,
                });
            }
        }
        for (field, value) in [("fx", self.fx), ("fy", self.fy)] {
            if value <= 0.0 {
                return Err(CameraError::NonPositiveFocal {
                    field: field.into(),
                    value,
                });
            }
        }
        for (i, &value) in self.translation.iter().enumerate() {
            if !value.is_finite() {
                return Err(CameraError::NonFinite {
                    field: format!("world_to_camera[{i}][3]"),
                    value,
                });
            }
        }
        for (r, row) in self.rotation.iter().enumerate() {
            for (c, &value) in row.iter().enumerate() {
                if !value.is_finite() {
                    return Err(CameraError::NonFinite {
                        field: format!("world_to_camera[{r}][{c}]"),
                        value,
                    });
                }
            }
        }
        let r = self.rotation_matrix();
        let orthogonality_error = (r * r.transpose() - Matrix3::identity()).amax();
        let det = r.determinant();
        if orthogonality_error > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
            return Err(CameraError::NotRotation {
                orthogonality_error,
                det,
            });
        }
        Ok(())
    }

    /// Imports REC-MV's camera.npz arrays (fx, fy, cx, cy, quat (w,x,y,z), T) so that `project` gives the
    /// pixels REC-MV's RectifiedPerspectiveCameras gives.
    ///
    /// REC-MV maps world to its camera in pytorch3d's row-vector form P_cam = P·R + T, R = quat2mat(quat),
    /// i.e. X_p3d = Rᵀ·X + T, in pytorch3d's axes (+x left, +y up, +z forward). Its screen transform then
    /// gives u = cx − fx·X_p3d/Z, v = cy − fy·Y_p3d/Z. Flipping x and y (F = diag(−1, −1, 1)) turns that
    /// into an OpenCV pinhole with R_cv = F·Rᵀ and t_cv = F·T.
    pub fn from_recmv_npz(arrays: &HashMap<String, Array>) -> Result<Self, CameraError> {
        let fx = npz_values(arrays, "fx", 1)?[0];
        let fy = npz_values(arrays, "fy", 1)?[0];
        let cx = npz_values(arrays, "cx", 1)?[0];
        let cy = npz_values(arrays, "cy", 1)?[0];
        let q = npz_values(arrays, "quat", 4)?;
        let t = npz_values(arrays, "T", 3)?;
        let quaternion = Quaternion::new(q[0], q[1], q[2], q[3]);
        if quaternion.norm() < 1e-12 {
            return Err(CameraError::ZeroQuaternion);
        }
        // pytorch3d's quaternion_to_matrix divides by |q|², so a non-unit quaternion is the rotation of its
        // normalized self; UnitQuaternion normalizes the same way.
        let r_p3d = UnitQuaternion::from_quaternion(quaternion)
            .to_rotation_matrix()
            .into_inner();
        let flip = Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0));
        let r_cv = flip * r_p3d.transpose();
        let t_cv = flip * Vector3::new(t[0], t[1], t[2]);
        let camera = Camera {
            fx,
            fy,
            cx,
            cy,
            rotation: [
                [r_cv[(0, 0)], r_cv[(0, 1)], r_cv[(0, 2)]],
                [r_cv[(1, 0)], r_cv[(1, 1)], r_cv[(1, 2)]],
                [r_cv[(2, 0)], r_cv[(2, 1)], r_cv[(2, 2)]],
            ],
            translation: [t_cv[0], t_cv[1], t_cv[2]],
        };
        camera.validate()?;
        Ok(camera)
    }

    /// `from_recmv_npz` on the bytes of a camera.npz file.
    pub fn from_recmv_npz_bytes(bytes: &[u8]) -> Result<Self, CameraError> {
        let arrays =
            crate::npy::read_npz(Cursor::new(bytes), MAX_CAMERA_NPZ_BYTES).map_err(|e| CameraError::Npz {
                key: npy_error_key(&e),
                reason: e.to_string(),
            })?;
        Self::from_recmv_npz(&arrays)
    }

    fn rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }

    fn cam_coords_of_f32(&self, p: [f32; 3]) -> [f64; 3] {
        self.cam_coords(p.map(|x| x as f64))
    }

    fn cam_coords(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [0, 1, 2].map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + t[i])
    }

    /// `project` in f64 throughout, for callers (and tests) that need more than f32's ~1e-4 px at 1000 px.
    pub fn project_f64(&self, p_world: [f64; 3]) -> Option<[f64; 2]> {
        let c = self.cam_coords(p_world);
        if c[2] <= MIN_DEPTH || !c[2].is_finite() {
            return None;
        }
        Some([self.cx + self.fx * c[0] / c[2], self.cy + self.fy * c[1] / c[2]])
    }

    /// World point to camera coordinates (OpenCV axes).
    pub fn to_camera(&self, p_world: [f32; 3]) -> [f32; 3] {
        self.cam_coords_of_f32(p_world).map(|x| x as f32)
    }

    /// Depth along the optical axis (camera z) of a world point.
    pub fn depth(&self, p_world: [f32; 3]) -> f32 {
        self.cam_coords_of_f32(p_world)[2] as f32
    }

    /// Pixel coordinates of a world point, or None when it is on or behind the camera plane.
    pub fn project(&self, p_world: [f32; 3]) -> Option<[f32; 2]> {
        self.project_f64(p_world.map(|x| x as f64))
            .map(|px| px.map(|x| x as f32))
    }

    /// Pixel coordinates and depth without the depth check: the caller decides what to do with points
    /// behind the camera (their pixels are mirrored, and infinite at depth 0).
    pub fn project_with_depth(&self, p_world: [f32; 3]) -> ([f32; 2], f32) {
        let c = self.cam_coords_of_f32(p_world);
        (self.pixel_of(c), c[2] as f32)
    }

    /// Rows d(u)/d(x_world) and d(v)/d(x_world) of the pinhole projection at `p_world`.
    pub fn pixel_jacobian(&self, p_world: [f32; 3]) -> [[f32; 3]; 2] {
        let c = self.cam_coords_of_f32(p_world);
        let z = c[2].max(1e-6);
        let du = [self.fx / z, 0.0, -self.fx * c[0] / (z * z)];
        let dv = [0.0, self.fy / z, -self.fy * c[1] / (z * z)];
        let r = &self.rotation;
        let row = |d: [f64; 3]| std::array::from_fn(|j| (0..3).map(|i| d[i] * r[i][j]).sum::<f64>() as f32);
        [row(du), row(dv)]
    }

    /// `project_with_depth` as one screen-space point [u, v, depth], the rasterizer's input.
    pub fn screen(&self, p_world: [f32; 3]) -> [f32; 3] {
        let ([u, v], z) = self.project_with_depth(p_world);
        [u, v, z]
    }

    fn pixel_of(&self, c: [f64; 3]) -> [f32; 2] {
        [
            (self.cx + self.fx * c[0] / c[2]) as f32,
            (self.cy + self.fy * c[1] / c[2]) as f32,
        ]
    }

    /// The camera centre in world coordinates, −Rᵀ·t.
    pub fn center_world(&self) -> [f32; 3] {
        let c = self.center_world_f64();
        c.map(|x| x as f32)
    }

    fn center_world_f64(&self) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [0, 1, 2].map(|j| -(r[0][j] * t[0] + r[1][j] * t[1] + r[2][j] * t[2]))
    }

    /// The ray through pixel (u, v): origin at the camera centre and a unit direction, both in world
    /// coordinates. Integer (u, v) are pixel centres, as in REC-MV.
    pub fn pixel_ray(&self, u: f32, v: f32) -> ([f32; 3], [f32; 3]) {
        let d = [
            (u as f64 - self.cx) / self.fx,
            (v as f64 - self.cy) / self.fy,
            1.0,
        ];
        let r = &self.rotation;
        let world = [0, 1, 2].map(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2]);
        let len = (world[0] * world[0] + world[1] * world[1] + world[2] * world[2]).sqrt();
        let dir = world.map(|x| (x / len) as f32);
        (self.center_world(), dir)
    }
}

/// Exactly `n` finite values of a camera.npz key (any shape holding n elements: REC-MV saves scalars as
/// 0-d or 1-element arrays depending on the script).
fn npz_values(arrays: &HashMap<String, Array>, key: &str, n: usize) -> Result<Vec<f64>, CameraError> {
    let array = arrays.get(key).ok_or_else(|| CameraError::Npz {
        key: key.into(),
        reason: "missing".into(),
    })?;
    let values = array.to_f64(key).map_err(|e| CameraError::Npz {
        key: key.into(),
        reason: e.to_string(),
    })?;
    if values.len() != n {
        return Err(CameraError::Npz {
            key: key.into(),
            reason: format!(
                "expected {n} number{}, found shape {:?}",
                if n == 1 { "" } else { "s" },
                array.shape
            ),
        });
    }
    if let Some(&value) = values.iter().find(|x| !x.is_finite()) {
        return Err(CameraError::NonFinite {
            field: key.into(),
            value,
        });
    }
    Ok(values)
}

fn npy_error_key(e: &NpyError) -> String {
    match e {
        NpyError::Format { key, .. }
        | NpyError::Dtype { key, .. }
        | NpyError::Shape { key, .. }
        | NpyError::NonFinite { key, .. } => key.clone(),
        NpyError::Missing(key) => key.clone(),
        NpyError::Archive(_) | NpyError::Io(..) => "camera.npz".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::npy::{encode_npy_f32, parse_npy};
    use std::io::Write;

    /// xorshift64*: deterministic test values without a rand dependency.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next()
        }
    }

    fn npz_arrays(fx: f64, fy: f64, cx: f64, cy: f64, quat: [f64; 4], t: [f64; 3]) -> HashMap<String, Array> {
        let mut m = HashMap::new();
        let f = |shape: &[usize], v: &[f64]| Array {
            shape: shape.to_vec(),
            data: crate::npy::ArrayData::Float(v.to_vec()),
        };
        m.insert("fx".into(), f(&[], &[fx]));
        m.insert("fy".into(), f(&[1], &[fy]));
        m.insert("cx".into(), f(&[], &[cx]));
        m.insert("cy".into(), f(&[], &[cy]));
        m.insert("quat".into(), f(&[4], &quat));
        m.insert("T".into(), f(&[3], &t));
        m
    }

    /// pytorch3d's quaternion_to_matrix, written out from its formula.
    fn p3d_quat_to_mat(q: [f64; 4]) -> [[f64; 3]; 3] {
        let [r, i, j, k] = q;
        let two_s = 2.0 / (r * r + i * i + j * j + k * k);
        [
            [
                1.0 - two_s * (j * j + k * k),
                two_s * (i * j - k * r),
                two_s * (i * k + j * r),
            ],
            [
                two_s * (i * j + k * r),
                1.0 - two_s * (i * i + k * k),
                two_s * (j * k - i * r),
            ],
            [
                two_s * (i * k - j * r),
                two_s * (j * k + i * r),
                1.0 - two_s * (i * i + j * j),
            ],
        ]
    }

    /// REC-MV's projection as its code does it: row-vector world->view, perspective NDC with the
    /// "rectified" principal point, then pytorch3d's NDC->screen map.
    fn recmv_project(
        p: [f64; 3],
        (fx, fy, cx, cy): (f64, f64, f64, f64),
        quat: [f64; 4],
        t: [f64; 3],
        (w, h): (f64, f64),
    ) -> [f64; 2] {
        let r = p3d_quat_to_mat(quat);
        // P_cam = P·R + T with P a row vector.
        let cam: Vec<f64> = (0..3)
            .map(|j| p[0] * r[0][j] + p[1] * r[1][j] + p[2] * r[2][j] + t[j])
            .collect();
        let (fx_ndc, fy_ndc) = (fx / (w / 2.0), fy / (h / 2.0));
        let px = 1.0 - 1.0 / w - cx / (w / 2.0);
        let py = 1.0 - 1.0 / h - cy / (h / 2.0);
        let x_ndc = fx_ndc * cam[0] / cam[2] + px;
        let y_ndc = fy_ndc * cam[1] / cam[2] + py;
        [
            (w - 1.0) / 2.0 - w * x_ndc / 2.0,
            (h - 1.0) / 2.0 - h * y_ndc / 2.0,
        ]
    }

    #[test]
    fn recmv_import_matches_recmv_projection() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let mut checked = 0;
        for _ in 0..200 {
            let quat = [0, 1, 2, 3].map(|_| rng.range(-1.0, 1.0));
            let t = [rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), rng.range(2.0, 4.0)];
            let intr = (
                rng.range(400.0, 1200.0),
                rng.range(400.0, 1200.0),
                rng.range(200.0, 800.0),
                rng.range(200.0, 800.0),
            );
            let size = (1080.0, 1080.0);
            let cam = Camera::from_recmv_npz(&npz_arrays(intr.0, intr.1, intr.2, intr.3, quat, t)).unwrap();
            for _ in 0..10 {
                let p_f32 = [0, 1, 2].map(|_| rng.range(-1.0, 1.0) as f32);
                let p = p_f32.map(|x| x as f64);
                let r = p3d_quat_to_mat(quat);
                let z = (0..3).map(|i| p[i] * r[i][2]).sum::<f64>() + t[2];
                let ours = cam.project(p_f32);
                if z <= 1e-3 {
                    continue;
                }
                let want = recmv_project(p, intr, quat, t, size);
                let exact = cam.project_f64(p).expect("in front of the camera");
                assert!((exact[0] - want[0]).abs() < 1e-6, "{exact:?} vs {want:?}");
                assert!((exact[1] - want[1]).abs() < 1e-6, "{exact:?} vs {want:?}");
                // The f32 interface agrees up to f32's own rounding of the pixel value.
                let ours = ours.expect("in front of the camera");
                let tol = 1e-6 + 2.0 * f32::EPSILON as f64 * want[0].abs().max(want[1].abs());
                assert!((ours[0] as f64 - want[0]).abs() < tol, "{ours:?} vs {want:?}");
                assert!((ours[1] as f64 - want[1]).abs() < tol, "{ours:?} vs {want:?}");
                assert!((cam.depth(p_f32) as f64 - z).abs() < 1e-5);
                checked += 1;
            }
        }
        assert!(checked > 1000, "only {checked} points were in front");
    }

    #[test]
    fn people_snapshot_quaternion_is_the_identity_in_opencv_axes() {
        let cam = Camera::from_recmv_npz(&npz_arrays(
            1000.0,
            1000.0,
            540.0,
            540.0,
            [0.0, 0.0, 0.0, 1.0],
            [0.0; 3],
        ))
        .unwrap();
        for (i, row) in cam.rotation.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                assert!(
                    (v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12,
                    "{:?}",
                    cam.rotation
                );
            }
        }
        // A point right and below the axis lands right and below the principal point.
        let px = cam.project([0.1, 0.2, 2.0]).unwrap();
        assert!(
            (px[0] - 590.0).abs() < 1e-4 && (px[1] - 640.0).abs() < 1e-4,
            "{px:?}"
        );
    }

    #[test]
    fn npz_bytes_import_and_errors_name_the_key() {
        let mut buf = Cursor::new(Vec::new());
        {
            let mut zip = zip::ZipWriter::new(&mut buf);
            let opts = zip::write::SimpleFileOptions::default();
            for (k, v) in [
                ("fx", vec![500.0f32]),
                ("fy", vec![500.0]),
                ("cx", vec![16.0]),
                ("cy", vec![12.0]),
                ("quat", vec![0.0, 0.0, 0.0, 1.0]),
            ] {
                zip.start_file(format!("{k}.npy"), opts).unwrap();
                zip.write_all(&encode_npy_f32(&[v.len()], &v)).unwrap();
            }
            zip.finish().unwrap();
        }
        let e = Camera::from_recmv_npz_bytes(buf.get_ref()).unwrap_err();
        assert_eq!(e.field(), "T");
        assert!(e.to_string().contains("T: missing"), "{e}");
        let e = Camera::from_recmv_npz_bytes(b"not a zip").unwrap_err();
        assert!(matches!(e, CameraError::Npz { .. }));

        let mut arrays = npz_arrays(500.0, 500.0, 1.0, 1.0, [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
        arrays.insert(
            "T".into(),
            parse_npy("T", &encode_npy_f32(&[2], &[0.0, 0.0])).unwrap(),
        );
        let e = Camera::from_recmv_npz(&arrays).unwrap_err();
        assert!(e.to_string().contains("expected 3 numbers"), "{e}");
        arrays.insert(
            "T".into(),
            parse_npy("T", &encode_npy_f32(&[3], &[0.0, f32::NAN, 0.0])).unwrap(),
        );
        assert_eq!(Camera::from_recmv_npz(&arrays).unwrap_err().field(), "T");
        let zero = npz_arrays(500.0, 500.0, 1.0, 1.0, [0.0; 4], [0.0; 3]);
        assert_eq!(
            Camera::from_recmv_npz(&zero).unwrap_err(),
            CameraError::ZeroQuaternion
        );
    }

    fn rotated_camera() -> Camera {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1)
            .to_rotation_matrix()
            .into_inner();
        let mut m = [[0.0; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] = r[(i, j)];
            }
        }
        m[0][3] = 0.2;
        m[1][3] = -0.1;
        m[2][3] = 3.0;
        m[3][3] = 1.0;
        Camera::from_world_to_camera_4x4(600.0, 620.0, 256.0, 250.0, m).unwrap()
    }

    #[test]
    fn pixel_ray_points_project_back_to_their_pixel() {
        let cam = rotated_camera();
        for (u, v) in [(0.0f32, 0.0f32), (256.0, 250.0), (511.0, 17.0), (100.5, 480.25)] {
            let (o, d) = cam.pixel_ray(u, v);
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-6);
            for s in [0.5f32, 2.0, 7.0] {
                let p = [o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]];
                let px = cam.project(p).unwrap();
                assert!(
                    (px[0] - u).abs() < 2e-3 && (px[1] - v).abs() < 2e-3,
                    "{px:?} vs {u},{v}"
                );
                assert!(cam.depth(p) > 0.0);
            }
        }
        // The centre is at depth zero and does not project.
        let c = cam.center_world();
        assert!(cam.depth(c).abs() < 1e-5);
        assert_eq!(cam.project(c), None);
    }

    #[test]
    fn pixel_jacobian_matches_central_differences_of_the_projection() {
        let cam = rotated_camera();
        for p in [[0.1f64, -0.2, 0.3], [-0.4, 0.5, -0.2], [0.0, 0.0, 0.0]] {
            let jac = cam.pixel_jacobian(p.map(|x| x as f32));
            let h = 1e-6;
            for c in 0..3 {
                let (mut lo, mut hi) = (p, p);
                lo[c] -= h;
                hi[c] += h;
                let (a, b) = (cam.project_f64(lo).unwrap(), cam.project_f64(hi).unwrap());
                for k in 0..2 {
                    let fd = (b[k] - a[k]) / (2.0 * h);
                    assert!(
                        (jac[k][c] as f64 - fd).abs() < 1e-3 * fd.abs().max(1.0),
                        "{k} {c}: {} vs {fd}",
                        jac[k][c]
                    );
                }
            }
        }
    }

    #[test]
    fn depth_and_behind_the_camera() {
        let cam = Camera::identity(500.0, 500.0, 10.0, 20.0);
        assert_eq!(cam.depth([1.0, 2.0, 3.5]), 3.5);
        assert_eq!(cam.project([0.0, 0.0, -1.0]), None);
        let (px, z) = cam.project_with_depth([1.0, -1.0, 2.0]);
        assert_eq!(z, 2.0);
        assert_eq!(px, [260.0, -230.0]);
        assert_eq!(cam.to_camera([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0]);
        let moved = Camera {
            translation: [0.0, 0.0, 2.0],
            ..cam
        };
        assert_eq!(moved.depth([0.0, 0.0, 1.0]), 3.0);
        assert_eq!(moved.center_world(), [0.0, 0.0, -2.0]);
        assert_eq!(moved.world_to_camera_4x4()[2][3], 2.0);
    }

    #[test]
    fn non_rotations_are_refused() {
        let mut scaled = [
            [2.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0; 4],
        ];
        scaled[3][3] = 1.0;
        assert!(matches!(
            Camera::from_world_to_camera_4x4(1.0, 1.0, 0.0, 0.0, scaled),
            Err(CameraError::NotRotation { .. })
        ));
        let mirror = [
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let e = Camera::from_world_to_camera_4x4(1.0, 1.0, 0.0, 0.0, mirror).unwrap_err();
        assert!(matches!(e, CameraError::NotRotation { det, .. } if (det + 1.0).abs() < 1e-12));
        let mut bad_row = mirror;
        bad_row[0][0] = 1.0;
        bad_row[3][0] = 0.5;
        assert!(matches!(
            Camera::from_world_to_camera_4x4(1.0, 1.0, 0.0, 0.0, bad_row),
            Err(CameraError::BadLastRow(_))
        ));
        let mut nan = Camera::identity(1.0, 1.0, 0.0, 0.0).world_to_camera_4x4();
        nan[1][3] = f64::NAN;
        let e = Camera::from_world_to_camera_4x4(1.0, 1.0, 0.0, 0.0, nan).unwrap_err();
        assert_eq!(e.field(), "world_to_camera[1][3]");
        let e = Camera::identity(0.0, 1.0, 0.0, 0.0).validate().unwrap_err();
        assert_eq!(e.field(), "fx");
        // Within tolerance is accepted.
        let mut nearly = Camera::identity(1.0, 1.0, 0.0, 0.0).world_to_camera_4x4();
        nearly[0][0] = 1.0 + 2e-5;
        assert!(Camera::from_world_to_camera_4x4(1.0, 1.0, 0.0, 0.0, nearly).is_ok());
    }
}
