//! What the dynamics stage optimizes, as one burn module: the non-rigid deformation network shared by the
//! garments, each garment's latent code per frame, and each frame's pose and translation corrections.
//!
//! The network reads a canonical point (positional encoding, in a unit box around all garments) with a
//! garment's code for a frame and returns an offset in metres; its last layer starts near zero (REC-MV's
//! N(0, 1e-3)), so the optimization starts from the skinned registered meshes.

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::TensorData;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use crate::body::POSE_LEN;
use crate::metrics::SplitMix64;
use crate::recon::surface::net::{Dense, ENCODED, Normalization, encode, normals};

/// Sizes of the deformation network and its codes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FieldConfig {
    pub width: usize,
    pub hidden_layers: usize,
    pub code_size: usize,
}

impl Default for FieldConfig {
    fn default() -> Self {
        // Width 64 took the loop 97 -> 68 s on a top and pants (20 frames, 256 px) at about the same CD
        // (pants 0.392 -> 0.431 cm, top 0.368 -> 0.348).
        Self {
            width: 64,
            hidden_layers: 3,
            code_size: 32,
        }
    }
}

/// Offsets the network's output is scaled by, metres: a unit of output is a few centimetres, the size of
/// the motion it models, so Adam's steps mean the same for the network as for the codes.
pub const OFFSET_SCALE: f32 = 0.05;
/// Radians of pose correction per unit of its parameter: a step of the shared rate moves a joint by a
/// quarter of a degree, so a few visits of a frame can undo a capture's degree-sized pose error.
pub const POSE_SCALE: f32 = 4.0;
/// Joints whose captured rotation is kept: ankles, feet, head, wrists and hands. No garment reaches far
/// past them, and the body's silhouette there is hair, shoes and fingers, which the body mesh does not
/// have: at noise 0 (exact poses) they drifted 1.5-2.3 degrees where the other joints drifted 0.5-1.
pub const FIXED_JOINTS: [usize; 9] = [7, 8, 10, 11, 15, 20, 21, 22, 23];
/// Metres of translation correction per unit of its parameter.
pub const TRANS_SCALE: f32 = 2.0;

#[derive(Module, Debug)]
pub struct Motion {
    pub hidden: Vec<Dense>,
    pub output: Dense,
    /// Coefficients `[garments * k, code_size]` (garment-major) of each garment's latent codes on the
    /// lowest `k = code_frequencies(frames)` DCT frequencies over the frames: codes smooth in time by
    /// construction, so a batch's gradient moves its neighbours' codes too and no frame's code can
    /// follow its labels' frame-to-frame noise (one free code per frame did: accel rose above the truth's).
    pub codes: Param<Tensor<2>>,
    /// Coefficients `[k, 72]` and `[k, 3]` of the pose and translation corrections on the lowest `k` DCT
    /// frequencies over the frames, in units of `POSE_SCALE` and `TRANS_SCALE`: corrections smooth in
    /// time by construction, which every batch moves together. One parameter per frame, visited a few
    /// frames at a time by Adam, left the refined motion jittering (accelerations 1.8 -> 3.3 cm/frame²).
    pub pose: Param<Tensor<2>>,
    pub trans: Param<Tensor<2>>,
    pub frames: usize,
}

/// A trained motion's plain values, for the dynamics stage's checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionWeights {
    pub config: FieldConfig,
    pub frames: usize,
    /// Per layer, input to output: the weight `[inputs, outputs]` row-major, then the bias.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
    /// The codes' coefficients `[garments * code_frequencies(frames), code_size]` row-major, and the
    /// corrections' coefficients `[k, 72]`, `[k, 3]`.
    pub codes: Vec<f32>,
    pub pose: Vec<f32>,
    pub trans: Vec<f32>,
}

/// DCT frequencies the pose corrections span over `frames`: a sixth of them (REC-MV's smoothness keeps
/// the lowest third of each 30-frame window), at least four.
pub fn correction_frequencies(frames: usize) -> usize {
    (frames / 6).max(4).min(frames.max(1))
}

/// DCT frequencies the latent codes span over `frames`: the lowest sixth (60 frames at 30 fps: up to
/// 2.5 Hz, above a walk's swing), at least four. With the outline term, top and pants rotating at noise 1
/// (seed 3, 60 frames, 512 px) had accel pants / top 0.236 / 0.250 cm/frame² with a third (truth 0.193 /
/// 0.214) and 0.202 / 0.228 with a sixth, pants CD 0.640 -> 0.604 cm; walking dress (s3) and skirt (s5)
/// at noise 0 stayed within 0.012 cm of their CD.
pub fn code_frequencies(frames: usize) -> usize {
    frames.div_ceil(6).max(4).min(frames.max(1))
}

/// The orthonormal DCT-II basis `[count, frames]`: row k is `cos(pi k (t + 1/2) / frames)`, scaled.
pub fn dct_basis(count: usize, frames: usize) -> Vec<f32> {
    (0..count)
        .flat_map(|k| (0..frames).map(move |t| dct_value(k, t, frames)))
        .collect()
}

/// Entry (k, t) of `dct_basis(_, frames)`: one frame's column needs no whole basis.
fn dct_value(k: usize, t: usize, frames: usize) -> f32 {
    let n = frames.max(1) as f64;
    let scale = if k == 0 {
        (1.0 / n).sqrt()
    } else {
        (2.0 / n).sqrt()
    };
    (scale * (std::f64::consts::PI * k as f64 * (t as f64 + 0.5) / n).cos()) as f32
}

fn param(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Param<Tensor<2>> {
    Param::from_tensor(Tensor::from_data(TensorData::new(values, shape), device))
}

fn dense(rng: &mut SplitMix64, shape: [usize; 2], std: f32, device: &Device) -> Dense {
    Dense {
        weight: param(normals(rng, shape[0] * shape[1], std), shape, device),
        bias: Param::from_tensor(Tensor::zeros([shape[1]], device)),
    }
}

/// Code coefficients of `garments` over `frames`, as REC-MV starts its codes: random on the lowest fifth
/// of the DCT frequencies, zero above.
fn smooth_codes(rng: &mut SplitMix64, garments: usize, frames: usize, size: usize) -> Vec<f32> {
    let (low, k) = ((frames / 5).max(1), code_frequencies(frames));
    let mut out = vec![0.0f32; garments * k * size];
    for g in 0..garments {
        let coefficients = normals(rng, low.min(k) * size, 0.1);
        out[g * k * size..][..coefficients.len()].copy_from_slice(&coefficients);
    }
    out
}

impl Motion {
    pub fn new(config: &FieldConfig, garments: usize, frames: usize, seed: u64, device: &Device) -> Self {
        let mut rng = SplitMix64::new(seed);
        let w = config.width;
        let hidden = (0..config.hidden_layers)
            .map(|layer| {
                let inputs = if layer == 0 { ENCODED + config.code_size } else { w };
                dense(&mut rng, [inputs, w], (2.0 / inputs as f32).sqrt(), device)
            })
            .collect();
        let output = dense(&mut rng, [w, 3], 1e-3, device);
        let codes = smooth_codes(&mut rng, garments, frames, config.code_size);
        Self {
            hidden,
            output,
            codes: param(
                codes,
                [garments * code_frequencies(frames), config.code_size],
                device,
            ),
            pose: Param::from_tensor(Tensor::zeros([correction_frequencies(frames), POSE_LEN], device)),
            trans: Param::from_tensor(Tensor::zeros([correction_frequencies(frames), 3], device)),
            frames,
        }
    }

    pub fn to_weights(&self, config: FieldConfig) -> MotionWeights {
        let plain = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
        let plain1 = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
        MotionWeights {
            config,
            frames: self.frames,
            layers: self
                .hidden
                .iter()
                .chain(std::iter::once(&self.output))
                .map(|l| (plain(l.weight.val()), plain1(l.bias.val())))
                .collect(),
            codes: plain(self.codes.val()),
            pose: plain(self.pose.val()),
            trans: plain(self.trans.val()),
        }
    }

    /// The motion `weights` hold, for `garments` garments; `None` when their sizes do not fit.
    pub fn from_weights(weights: &MotionWeights, garments: usize, device: &Device) -> Option<Self> {
        let config = &weights.config;
        let frames = weights.frames;
        let k = correction_frequencies(frames);
        let widths: Vec<usize> = std::iter::once(ENCODED + config.code_size)
            .chain(std::iter::repeat_n(config.width, config.hidden_layers))
            .chain(std::iter::once(3))
            .collect();
        let fits = weights.layers.len() == config.hidden_layers + 1
            && weights
                .layers
                .iter()
                .zip(widths.windows(2))
                .all(|((w, b), io)| w.len() == io[0] * io[1] && b.len() == io[1])
            && weights.codes.len() == garments * code_frequencies(frames) * config.code_size
            && weights.pose.len() == k * POSE_LEN
            && weights.trans.len() == k * 3;
        if !fits {
            return None;
        }
        let mut layers: Vec<Dense> = weights
            .layers
            .iter()
            .zip(widths.windows(2))
            .map(|((w, b), io)| Dense {
                weight: param(w.clone(), [io[0], io[1]], device),
                bias: Param::from_tensor(Tensor::from_data(TensorData::new(b.clone(), [io[1]]), device)),
            })
            .collect();
        let output = layers.pop()?;
        Some(Self {
            hidden: layers,
            output,
            codes: param(
                weights.codes.clone(),
                [garments * code_frequencies(frames), config.code_size],
                device,
            ),
            pose: param(weights.pose.clone(), [k, POSE_LEN], device),
            trans: param(weights.trans.clone(), [k, 3], device),
            frames,
        })
    }

    /// Offsets in metres `[n, 3]` of canonical `points` (encoded in `box_`) for one garment and frame.
    pub fn offsets(&self, points: &[[f32; 3]], box_: &Normalization, code_row: usize) -> Tensor<2> {
        let device = self.codes.val().device();
        let unit: Vec<[f32; 3]> = points.iter().map(|&p| box_.to_unit(p)).collect();
        let encoded = Tensor::<2>::from_data(
            TensorData::new(encode(&unit, false), [points.len(), ENCODED]),
            &device,
        );
        let code = self.code(code_row);
        let first = &self.hidden[0];
        let w = first.weight.val();
        let [inputs, _] = w.dims();
        let point_part = encoded.matmul(w.clone().narrow(0, 0, ENCODED));
        let code_part =
            code.matmul(w.narrow(0, ENCODED, inputs - ENCODED)) + first.bias.val().unsqueeze::<2>();
        let mut y = relu(point_part + code_part);
        for layer in &self.hidden[1..] {
            y = relu(y.matmul(layer.weight.val()) + layer.bias.val().unsqueeze::<2>());
        }
        (y.matmul(self.output.weight.val()) + self.output.bias.val().unsqueeze::<2>())
            .mul_scalar(OFFSET_SCALE)
    }

    /// The latent code `[1, code_size]` of row `garment * frames + frame`.
    pub fn code(&self, code_row: usize) -> Tensor<2> {
        let frames = self.frames.max(1);
        let (garment, frame) = (code_row / frames, code_row % frames);
        let k = code_frequencies(frames);
        let row: Vec<f32> = (0..k).map(|j| dct_value(j, frame, frames)).collect();
        let row = Tensor::<2>::from_data(TensorData::new(row, [1, k]), &self.codes.val().device());
        row.matmul(self.codes.val().narrow(0, garment * k, k))
    }

    /// Pose and translation corrections of frames `[start, start + count)`, in radians and metres; the
    /// joints in `FIXED_JOINTS` get none.
    pub fn corrections(&self, start: usize, count: usize) -> (Tensor<2>, Tensor<2>) {
        let device = self.pose.val().device();
        let free: Vec<f32> = (0..POSE_LEN)
            .map(|k| {
                if FIXED_JOINTS.contains(&(k / 3)) {
                    0.0
                } else {
                    POSE_SCALE
                }
            })
            .collect();
        let free = Tensor::<2>::from_data(TensorData::new(free, [1, POSE_LEN]), &device);
        let k = correction_frequencies(self.frames);
        let rows: Vec<f32> = (start..start + count)
            .flat_map(|t| {
                (0..k).map(move |j| {
                    if t < self.frames {
                        dct_value(j, t, self.frames)
                    } else {
                        0.0
                    }
                })
            })
            .collect();
        let rows = Tensor::<2>::from_data(TensorData::new(rows, [count, k]), &device);
        (
            rows.clone().matmul(self.pose.val()) * free,
            rows.matmul(self.trans.val()).mul_scalar(TRANS_SCALE),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The basis is orthonormal: B B^T is the identity.
    #[test]
    fn the_dct_basis_is_orthonormal() {
        let (k, n) = (7, 30);
        let b = dct_basis(k, n);
        for i in 0..k {
            for j in 0..k {
                let d: f32 = (0..n).map(|t| b[i * n + t] * b[j * n + t]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-5, "({i}, {j}): {d}");
            }
        }
    }

    /// Saved weights restore the same offsets and corrections, and weights of other sizes restore nothing.
    #[test]
    fn weights_round_trip() {
        let device = Device::flex();
        let config = FieldConfig::default();
        let mut motion = Motion::new(&config, 2, 12, 5, &device);
        // A trained-looking last layer and pose, so the comparison sees more than zeros.
        motion.output.weight = param(
            normals(&mut SplitMix64::new(9), config.width * 3, 0.1),
            [config.width, 3],
            &device,
        );
        let k = correction_frequencies(12);
        motion.pose = param(
            normals(&mut SplitMix64::new(4), k * POSE_LEN, 0.01),
            [k, POSE_LEN],
            &device,
        );
        let saved = motion.to_weights(config);
        let back = Motion::from_weights(&saved, 2, &device).unwrap();
        let box_ = Normalization {
            center: [0.0; 3],
            scale: 0.8,
        };
        let points: Vec<[f32; 3]> = (0..20).map(|i| [0.03 * i as f32 - 0.3, -0.2, 0.05]).collect();
        let values = |m: &Motion| {
            let mut v = m
                .offsets(&points, &box_, 17)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            v.extend(m.corrections(0, 12).0.into_data().try_to_vec::<f32>().unwrap());
            v
        };
        let (a, b) = (values(&motion), values(&back));
        assert!(
            a.iter().any(|x| x.abs() > 1e-3),
            "the comparison would be of zeros"
        );
        assert_eq!(a, b);
        assert!(Motion::from_weights(&saved, 3, &device).is_none());
        let mut narrower = saved.clone();
        narrower.config.width = 32;
        assert!(Motion::from_weights(&narrower, 2, &device).is_none());
    }

    /// Whatever the coefficients, a garment's code trajectory has no DCT frequency above the lowest sixth,
    /// and each frame's code is the basis row times the coefficients.
    #[test]
    fn codes_are_band_limited_whatever_their_coefficients() {
        let device = Device::flex();
        let (frames, size) = (30, FieldConfig::default().code_size);
        let mut motion = Motion::new(&FieldConfig::default(), 2, frames, 3, &device);
        let k = code_frequencies(frames);
        assert_eq!(k, 5);
        let coefficients = normals(&mut SplitMix64::new(8), 2 * k * size, 1.0);
        motion.codes = param(coefficients.clone(), [2 * k, size], &device);
        let basis = dct_basis(frames, frames);
        let trajectory = |g: usize, c: usize| -> Vec<f32> {
            (0..frames)
                .map(|t| {
                    motion
                        .code(g * frames + t)
                        .into_data()
                        .try_to_vec::<f32>()
                        .unwrap()[c]
                })
                .collect()
        };
        for (g, c) in [(0, 0), (1, 5), (1, size - 1)] {
            let codes = trajectory(g, c);
            for f in 0..frames {
                let projected: f32 = (0..frames).map(|t| basis[f * frames + t] * codes[t]).sum();
                let want = if f < k {
                    coefficients[(g * k + f) * size + c]
                } else {
                    0.0
                };
                assert!(
                    (projected - want).abs() < 1e-4,
                    "garment {g} channel {c} frequency {f}: {projected}"
                );
            }
        }
    }

    /// Fresh codes carry no frequency above the lowest fifth, and a fresh network moves points by less
    /// than a millimetre.
    #[test]
    fn fresh_codes_are_smooth_and_fresh_offsets_small() {
        let device = Device::flex();
        let frames = 40;
        let motion = Motion::new(&FieldConfig::default(), 2, frames, 3, &device);
        let codes: Vec<f32> = (0..2 * frames)
            .flat_map(|row| motion.code(row).into_data().try_to_vec::<f32>().unwrap())
            .collect();
        assert!(codes.iter().any(|c| c.abs() > 1e-2), "the codes would be zeros");
        let size = FieldConfig::default().code_size;
        let basis = dct_basis(frames, frames);
        for g in 0..2 {
            for c in 0..size {
                for k in frames / 5..frames {
                    let coefficient: f32 = (0..frames)
                        .map(|t| basis[k * frames + t] * codes[(g * frames + t) * size + c])
                        .sum();
                    assert!(
                        coefficient.abs() < 1e-5,
                        "garment {g} channel {c} frequency {k}: {coefficient}"
                    );
                }
            }
        }
        let box_ = Normalization {
            center: [0.0; 3],
            scale: 1.0,
        };
        let points: Vec<[f32; 3]> = (0..50).map(|i| [0.02 * i as f32 - 0.5, 0.1, -0.2]).collect();
        let offsets = motion
            .offsets(&points, &box_, 41)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let largest = offsets.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(largest < 1e-3, "largest fresh offset {largest} m");
    }
}
