//! SMPL-layout body model: shape blend shapes, joint regression, pose blend shapes and linear blend skinning.
//! Loads any SMPL-layout .npz (the licensed SMPL files or the embedded open body) with key-named errors.

use std::collections::HashMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};
use rayon::prelude::*;

use crate::npy::{self, Array, NpyError};

/// SMPL's 24 joints.
pub const NUM_JOINTS: usize = 24;
/// Axis-angle numbers per pose (24 joints x 3).
pub const POSE_LEN: usize = NUM_JOINTS * 3;
/// Shape coefficients the project uses (the first ten of a model's shape space).
pub const NUM_BETAS: usize = 10;

/// SMPL's joint names in order.
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// The open body model the project ships (CC0; templates/body/README.md has its provenance).
pub const EMBEDDED_NPZ: &[u8] = include_bytes!("../../templates/body/open_body_v1.npz");
/// Environment variable naming a body model file when `--body-model` is not given.
pub const BODY_MODEL_ENV: &str = "RECMV_BODY_MODEL";

const MAX_MODEL_BYTES: u64 = 2 << 30;

#[derive(Debug, thiserror::Error)]
pub enum BodyError {
    #[error("body model {file}: {source}")]
    Npz { file: String, source: NpyError },
    #[error("body model {file}: key {key}: {message}")]
    Key {
        file: String,
        key: String,
        message: String,
    },
    #[error("body model {file}: {source}")]
    Io { file: String, source: std::io::Error },
    #[error("betas: expected at most {max} finite numbers, found {found}")]
    Betas { max: usize, found: String },
}

/// An SMPL-layout body model in canonical (rest) space.
#[derive(Debug, Clone)]
pub struct BodyModel {
    pub name: String,
    pub v_template: Vec<[f32; 3]>,
    pub faces: Vec<[u32; 3]>,
    /// Skinning weights per vertex, rows summing to 1.
    pub weights: Vec<[f32; NUM_JOINTS]>,
    /// Sparse joint regressor: per joint, (vertex, weight).
    pub j_regressor: Vec<Vec<(u32, f32)>>,
    /// Parent of each joint; `None` for the root.
    pub parents: [Option<usize>; NUM_JOINTS],
    /// Shape directions, `[vertex][axis][beta]` flattened, `num_betas` per (vertex, axis).
    pub shapedirs: Vec<f32>,
    pub num_betas: usize,
    /// Pose blend shapes, `[vertex][axis][207]` flattened, when the model has them.
    pub posedirs: Option<Vec<f32>>,
}

/// The body with a subject's shape, still in the rest pose.
#[derive(Debug, Clone)]
pub struct ShapedBody {
    pub vertices: Vec<[f32; 3]>,
    pub joints: [[f64; 3]; NUM_JOINTS],
}

impl ShapedBody {
    /// The pelvis (root) joint in canonical space: where skirts and dresses hang from.
    pub fn pelvis(&self) -> [f32; 3] {
        self.joints[0].map(|x| x as f32)
    }
}

/// The body in one frame's pose.
#[derive(Debug, Clone)]
pub struct PosedBody {
    pub vertices: Vec<[f32; 3]>,
    pub joints: [[f64; 3]; NUM_JOINTS],
    /// World transform of each joint's frame (rotation about the posed joint, translation included).
    pub joint_transforms: [Matrix4<f64>; NUM_JOINTS],
    /// Skinning transforms: rest-space point to posed world point, per joint.
    pub skinning: SkinningTransforms,
}

/// Per-joint affine transforms from canonical space to one frame's world space (3x4, row-major).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkinningTransforms(pub [[f32; 12]; NUM_JOINTS]);

impl SkinningTransforms {
    pub fn identity() -> Self {
        Self([[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]; NUM_JOINTS])
    }

    /// Blends the joint transforms with `weights` and applies the result to `p`.
    #[inline]
    pub fn apply(&self, weights: &[f32; NUM_JOINTS], p: [f32; 3]) -> [f32; 3] {
        let m = self.blend(weights);
        [
            m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3],
            m[4] * p[0] + m[5] * p[1] + m[6] * p[2] + m[7],
            m[8] * p[0] + m[9] * p[1] + m[10] * p[2] + m[11],
        ]
    }

    /// `apply` to every point with its own weights (row i of `weights` for point i).
    pub fn apply_all(&self, points: &[[f32; 3]], weights: &[[f32; NUM_JOINTS]]) -> Vec<[f32; 3]> {
        points
            .iter()
            .zip(weights)
            .map(|(p, w)| self.apply(w, *p))
            .collect()
    }

    /// The weighted sum of joint transforms (skipping zero weights, which most are).
    #[inline]
    pub fn blend(&self, weights: &[f32; NUM_JOINTS]) -> [f32; 12] {
        let mut m = [0.0f32; 12];
        for (w, t) in weights.iter().zip(&self.0) {
            if *w != 0.0 {
                for k in 0..12 {
                    m[k] += w * t[k];
                }
            }
        }
        m
    }
}

impl BodyModel {
    /// The embedded open body model.
    pub fn embedded() -> Result<Self, BodyError> {
        Self::from_npz_bytes("open_body_v1.npz (embedded)", EMBEDDED_NPZ)
    }

    /// The model named by `path`, else by RECMV_BODY_MODEL, else the embedded one.
    pub fn resolve(path: Option<&Path>) -> Result<Self, BodyError> {
        let from_env = std::env::var_os(BODY_MODEL_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from);
        match path.map(Path::to_path_buf).or(from_env) {
            Some(p) => Self::load(&p),
            None => Self::embedded(),
        }
    }

    pub fn load(path: &Path) -> Result<Self, BodyError> {
        let file = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| BodyError::Io {
            file: file.clone(),
            source,
        })?;
        Self::from_npz_bytes(&file, &bytes)
    }

    /// Parses an SMPL-layout .npz: v_template, f, weights, J_regressor, kintree_table, shapedirs;
    /// posedirs optional. Every missing key, wrong shape or non-finite number is an error naming the key.
    pub fn from_npz_bytes(file: &str, bytes: &[u8]) -> Result<Self, BodyError> {
        let arrays = npy::read_npz(Cursor::new(bytes), MAX_MODEL_BYTES).map_err(|source| BodyError::Npz {
            file: file.into(),
            source,
        })?;
        Self::from_arrays(file, &arrays)
    }

    pub fn from_arrays(file: &str, arrays: &HashMap<String, Array>) -> Result<Self, BodyError> {
        let npz = |source| BodyError::Npz {
            file: file.into(),
            source,
        };
        let key_err = |key: &str, message: String| BodyError::Key {
            file: file.into(),
            key: key.into(),
            message,
        };
        let get = |key: &str| arrays.get(key).ok_or_else(|| npz(NpyError::Missing(key.into())));

        let vt = get("v_template")?;
        vt.expect_shape("v_template", &[None, Some(3)]).map_err(npz)?;
        let n = vt.shape[0];
        if n < 4 {
            return Err(key_err("v_template", format!("{n} vertices is not a body")));
        }
        let v_template = to_vec3(&vt.to_f32_finite("v_template").map_err(npz)?);

        let f = get("f").or_else(|_| get("faces"))?;
        f.expect_shape("f", &[None, Some(3)]).map_err(npz)?;
        let fi = f.to_i64("f").map_err(npz)?;
        if let Some(bad) = fi.iter().find(|&&i| i < 0 || i as usize >= n) {
            return Err(key_err("f", format!("vertex index {bad} outside 0..{n}")));
        }
        let faces: Vec<[u32; 3]> = fi
            .chunks_exact(3)
            .map(|c| [c[0] as u32, c[1] as u32, c[2] as u32])
            .collect();

        let w = get("weights")?;
        w.expect_shape("weights", &[Some(n), Some(NUM_JOINTS)])
            .map_err(npz)?;
        let wv = w.to_f32_finite("weights").map_err(npz)?;
        let mut weights = Vec::with_capacity(n);
        for (i, row) in wv.chunks_exact(NUM_JOINTS).enumerate() {
            let sum: f32 = row.iter().sum();
            if row.iter().any(|&x| x < -1e-4) || (sum - 1.0).abs() > 1e-3 {
                return Err(key_err(
                    "weights",
                    format!("row {i} is not a partition of unity (sum {sum})"),
                ));
            }
            let mut r = [0.0f32; NUM_JOINTS];
            for (k, x) in row.iter().enumerate() {
                r[k] = x.max(0.0) / sum;
            }
            weights.push(r);
        }

        let jr = get("J_regressor")?;
        jr.expect_shape("J_regressor", &[Some(NUM_JOINTS), Some(n)])
            .map_err(npz)?;
        let jrv = jr.to_f32_finite("J_regressor").map_err(npz)?;
        let j_regressor: Vec<Vec<(u32, f32)>> = jrv
            .chunks_exact(n)
            .map(|row| {
                row.iter()
                    .enumerate()
                    .filter(|(_, w)| **w != 0.0)
                    .map(|(i, w)| (i as u32, *w))
                    .collect()
            })
            .collect();
        if let Some(j) = j_regressor.iter().position(|r| r.is_empty()) {
            return Err(key_err("J_regressor", format!("row {j} is all zeros")));
        }

        let kt = get("kintree_table")?;
        kt.expect_shape("kintree_table", &[Some(2), Some(NUM_JOINTS)])
            .map_err(npz)?;
        let ktv = kt.to_i64("kintree_table").map_err(npz)?;
        let mut parents = [None; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let p = ktv[j];
            // SMPL stores the root's parent as -1 or as u32::MAX.
            if p < 0 || p >= NUM_JOINTS as i64 {
                if j != 0 {
                    return Err(key_err(
                        "kintree_table",
                        format!("joint {j} has no valid parent ({p})"),
                    ));
                }
            } else if p as usize >= j {
                return Err(key_err(
                    "kintree_table",
                    format!("joint {j} has parent {p}; parents come first"),
                ));
            } else {
                parents[j] = Some(p as usize);
            }
        }
        if ktv[0] >= 0 && ktv[0] < NUM_JOINTS as i64 {
            return Err(key_err("kintree_table", "joint 0 must be the root".into()));
        }

        let sd = get("shapedirs")?;
        sd.expect_shape("shapedirs", &[Some(n), Some(3), None])
            .map_err(npz)?;
        let total_betas = sd.shape[2];
        if total_betas == 0 {
            return Err(key_err("shapedirs", "no shape directions".into()));
        }
        let num_betas = total_betas.min(NUM_BETAS);
        let sdv = sd.to_f32_finite("shapedirs").map_err(npz)?;
        let shapedirs: Vec<f32> = sdv
            .chunks_exact(total_betas)
            .flat_map(|c| c[..num_betas].iter().copied())
            .collect();

        let posedirs = match arrays.get("posedirs") {
            None => None,
            Some(pd) => {
                pd.expect_shape("posedirs", &[Some(n), Some(3), Some(207)])
                    .map_err(npz)?;
                Some(pd.to_f32_finite("posedirs").map_err(npz)?)
            }
        };

        Ok(Self {
            name: file.to_string(),
            v_template,
            faces,
            weights,
            j_regressor,
            parents,
            shapedirs,
            num_betas,
            posedirs,
        })
    }

    pub fn vertex_count(&self) -> usize {
        self.v_template.len()
    }

    /// Rest vertices and joints for shape coefficients `betas` (missing ones are 0).
    pub fn shaped(&self, betas: &[f32]) -> Result<ShapedBody, BodyError> {
        if betas.len() > NUM_BETAS || betas.iter().any(|b| !b.is_finite()) {
            return Err(BodyError::Betas {
                max: NUM_BETAS,
                found: format!("{betas:?}"),
            });
        }
        let nb = self.num_betas;
        let used = &betas[..betas.len().min(nb)];
        let vertices: Vec<[f32; 3]> = self
            .v_template
            .par_iter()
            .enumerate()
            .map(|(i, v)| {
                let mut out = *v;
                for (axis, o) in out.iter_mut().enumerate() {
                    let dirs = &self.shapedirs[(i * 3 + axis) * nb..(i * 3 + axis) * nb + nb];
                    *o += used.iter().zip(dirs).map(|(b, d)| b * d).sum::<f32>();
                }
                out
            })
            .collect();
        let joints = self.regress_joints(&vertices);
        Ok(ShapedBody { vertices, joints })
    }

    pub fn regress_joints(&self, vertices: &[[f32; 3]]) -> [[f64; 3]; NUM_JOINTS] {
        let mut joints = [[0.0f64; 3]; NUM_JOINTS];
        for (j, row) in self.j_regressor.iter().enumerate() {
            for &(i, w) in row {
                for k in 0..3 {
                    joints[j][k] += w as f64 * vertices[i as usize][k] as f64;
                }
            }
        }
        joints
    }

    /// Poses a shaped body: 72 axis-angle numbers (SMPL joint order) and a translation.
    pub fn pose(&self, shaped: &ShapedBody, pose: &[f32; POSE_LEN], trans: [f32; 3]) -> PosedBody {
        let (joint_transforms, skinning, rotations) = self.joint_transforms(&shaped.joints, pose, trans);
        let rest = match &self.posedirs {
            Some(pd) => {
                let mut feature = [0.0f32; 207];
                for j in 1..NUM_JOINTS {
                    let r = rotations[j];
                    for a in 0..3 {
                        for b in 0..3 {
                            let id = if a == b { 1.0 } else { 0.0 };
                            feature[(j - 1) * 9 + a * 3 + b] = (r[(a, b)] - id) as f32;
                        }
                    }
                }
                shaped
                    .vertices
                    .par_iter()
                    .enumerate()
                    .map(|(i, v)| {
                        let mut out = *v;
                        for (axis, o) in out.iter_mut().enumerate() {
                            let dirs = &pd[(i * 3 + axis) * 207..(i * 3 + axis) * 207 + 207];
                            *o += dirs.iter().zip(&feature).map(|(d, f)| d * f).sum::<f32>();
                        }
                        out
                    })
                    .collect()
            }
            None => shaped.vertices.clone(),
        };
        let vertices = rest
            .par_iter()
            .zip(&self.weights)
            .map(|(v, w)| skinning.apply(w, *v))
            .collect::<Vec<_>>();
        let mut joints = [[0.0f64; 3]; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            joints[j] = [
                joint_transforms[j][(0, 3)],
                joint_transforms[j][(1, 3)],
                joint_transforms[j][(2, 3)],
            ];
        }
        PosedBody {
            vertices,
            joints,
            joint_transforms,
            skinning,
        }
    }

    /// World transforms of the joints (f64, since errors compound down the chain), the skinning
    /// transforms derived from them, and each joint's local rotation.
    pub fn joint_transforms(
        &self,
        rest_joints: &[[f64; 3]; NUM_JOINTS],
        pose: &[f32; POSE_LEN],
        trans: [f32; 3],
    ) -> (
        [Matrix4<f64>; NUM_JOINTS],
        SkinningTransforms,
        [Matrix3<f64>; NUM_JOINTS],
    ) {
        let mut world = [Matrix4::<f64>::identity(); NUM_JOINTS];
        let mut rotations = [Matrix3::<f64>::identity(); NUM_JOINTS];
        let t = Vector3::new(trans[0] as f64, trans[1] as f64, trans[2] as f64);
        for j in 0..NUM_JOINTS {
            let aa = Vector3::new(pose[3 * j] as f64, pose[3 * j + 1] as f64, pose[3 * j + 2] as f64);
            let r = *Rotation3::new(aa).matrix();
            rotations[j] = r;
            let jpos = Vector3::from(rest_joints[j]);
            let offset = match self.parents[j] {
                Some(p) => jpos - Vector3::from(rest_joints[p]),
                None => jpos + t,
            };
            let mut local = Matrix4::<f64>::identity();
            local.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
            local.fixed_view_mut::<3, 1>(0, 3).copy_from(&offset);
            world[j] = match self.parents[j] {
                Some(p) => world[p] * local,
                None => local,
            };
        }
        let mut skin = SkinningTransforms::identity();
        for j in 0..NUM_JOINTS {
            // A = G * [I | -J]: moves a rest point into the joint's frame first.
            let mut undo = Matrix4::<f64>::identity();
            undo.fixed_view_mut::<3, 1>(0, 3)
                .copy_from(&(-Vector3::from(rest_joints[j])));
            let a = world[j] * undo;
            for r in 0..3 {
                for c in 0..4 {
                    skin.0[j][r * 4 + c] = a[(r, c)] as f32;
                }
            }
        }
        (world, skin, rotations)
    }

    /// Joints that `joint` moves: itself and all its descendants.
    pub fn descendants(&self, joint: usize) -> Vec<usize> {
        let mut out = vec![joint];
        for j in 0..NUM_JOINTS {
            if let Some(p) = self.parents[j]
                && out.contains(&p)
                && !out.contains(&j)
            {
                out.push(j);
            }
        }
        out
    }
}

fn to_vec3(v: &[f32]) -> Vec<[f32; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// The index of a joint by SMPL name.
pub fn joint_index(name: &str) -> Option<usize> {
    JOINT_NAMES.iter().position(|n| *n == name)
}
