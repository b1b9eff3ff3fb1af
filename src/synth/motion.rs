//! Motions of a synthetic subject (self-rotation in A-pose, walking, dancing) as SMPL poses, the
//! hanging-cloth swing they drive, and the smooth pose jitter a real pose estimator would add.

// Joint rotations are composed as matrices in the body's rest axes (y up, faces +z, left at +x) and
// written as SMPL axis-angle. The root carries a 180-degree turn about x that maps the y-up body into
// the y-down OpenCV camera frame, facing the camera, followed by the subject's yaw about its own axis.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::rng::Rng;
use crate::body::{NUM_JOINTS, POSE_LEN};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// PeopleSnapshot: A-pose, one full turn about the vertical axis, static camera.
    Rotate,
    /// Walking on a curved path: leg and arm swing, torso counter-twist, a turn.
    Walk,
    /// Dancing: arms raised, side steps and knee lifts, torso twist, turns.
    Dance,
}

impl Motion {
    pub fn as_str(self) -> &'static str {
        match self {
            Motion::Rotate => "rotate",
            Motion::Walk => "walk",
            Motion::Dance => "dance",
        }
    }
}

/// One frame of a motion before placement: joint rotations, the root's yaw and the root's
/// displacement in world (camera) axes.
#[derive(Debug, Clone)]
pub(crate) struct MotionFrame {
    pub rotations: [Rotation3<f64>; NUM_JOINTS],
    pub yaw: f64,
    pub displacement: [f64; 3],
}

const PELVIS: usize = 0;
const L_HIP: usize = 1;
const R_HIP: usize = 2;
const SPINE1: usize = 3;
const L_KNEE: usize = 4;
const R_KNEE: usize = 5;
const SPINE2: usize = 6;
const L_ANKLE: usize = 7;
const R_ANKLE: usize = 8;
const SPINE3: usize = 9;
const NECK: usize = 12;
const HEAD: usize = 15;
const L_SHOULDER: usize = 16;
const R_SHOULDER: usize = 17;
const L_ELBOW: usize = 18;
const R_ELBOW: usize = 19;

fn rx(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::x_axis(), a)
}
fn ry(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::y_axis(), a)
}
fn rz(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), a)
}

/// The root rotation: the subject's yaw about its own vertical axis, then the turn into camera axes.
pub(crate) fn root_rotation(yaw: f64) -> Rotation3<f64> {
    rx(std::f64::consts::PI) * ry(yaw)
}

/// The yaw of a root rotation written by `root_rotation` (inverse of it, up to jitter).
pub fn root_yaw(root_axis_angle: [f32; 3]) -> f64 {
    let r = Rotation3::new(Vector3::new(
        root_axis_angle[0] as f64,
        root_axis_angle[1] as f64,
        root_axis_angle[2] as f64,
    ));
    let m = (rx(std::f64::consts::PI).inverse() * r).into_inner();
    m[(0, 2)].atan2(m[(0, 0)])
}

/// Axis-angle of a rotation. Through the quaternion, because every root here is a half turn (the flip
/// into camera axes), where the matrix's skew part vanishes and reading the axis from it fails.
fn log_map(r: &Rotation3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_rotation_matrix(r).scaled_axis()
}

fn identity_frame() -> [Rotation3<f64>; NUM_JOINTS] {
    [Rotation3::identity(); NUM_JOINTS]
}

/// The A-pose of PeopleSnapshot: arms lowered by `arm_drop` radians, legs slightly apart.
fn a_pose(arm_drop: f64, legs_apart: f64) -> [Rotation3<f64>; NUM_JOINTS] {
    let mut r = identity_frame();
    // Negative z at the left shoulder lowers the left arm; positive z at the left hip moves the left
    // foot outward (+x). The right side mirrors both.
    r[L_SHOULDER] = rz(-arm_drop);
    r[R_SHOULDER] = rz(arm_drop);
    r[L_HIP] = rz(legs_apart);
    r[R_HIP] = rz(-legs_apart);
    r[L_ELBOW] = ry(-0.08);
    r[R_ELBOW] = ry(0.08);
    r
}

/// The frames of `motion` at `fps`. Randomness (A-pose angles, speeds, phases) comes from `rng`.
pub(crate) fn frames(motion: Motion, count: usize, fps: f64, rng: &mut Rng) -> Vec<MotionFrame> {
    let two_pi = std::f64::consts::TAU;
    match motion {
        Motion::Rotate => {
            let arm_drop = rng.range(50.0, 60.0).to_radians() as f64;
            let legs = rng.range(4.0, 8.0).to_radians() as f64;
            let start = rng.range(-0.2, 0.2) as f64;
            let rotations = a_pose(arm_drop, legs);
            (0..count)
                .map(|i| {
                    // The last frame completes the full turn, as PeopleSnapshot's loop does.
                    let t = if count > 1 {
                        i as f64 / (count - 1) as f64
                    } else {
                        0.0
                    };
                    MotionFrame {
                        rotations,
                        yaw: start + two_pi * t,
                        displacement: [0.0; 3],
                    }
                })
                .collect()
        }
        Motion::Walk => {
            let period = rng.range(1.0, 1.2) as f64;
            let phase0 = rng.range(0.0, std::f32::consts::TAU) as f64;
            let stride = rng.range(0.38, 0.5) as f64;
            let arm_swing = rng.range(0.3, 0.45) as f64;
            let turn = rng.range(0.9, 1.4) as f64 * if rng.unit() < 0.5 { 1.0 } else { -1.0 };
            let speed = rng.range(0.2, 0.3) as f64;
            let duration = (count.max(2) - 1) as f64 / fps;
            // Short captures turn less, so the turning speed stays a walker's.
            let turn = turn * (duration / 2.5).min(1.0);
            let mut position = [0.0f64; 3];
            let mut out = Vec::with_capacity(count);
            for i in 0..count {
                let time = i as f64 / fps;
                let p = two_pi * time / period + phase0;
                let s = (time / duration).clamp(0.0, 1.0);
                let heading = -0.5 * turn + turn * s * s * (3.0 - 2.0 * s);
                let mut r = identity_frame();
                r[L_HIP] = rx(-stride * p.sin()) * rz(0.04);
                r[R_HIP] = rx(stride * p.sin()) * rz(-0.04);
                // The knee bends most in mid-swing, when the thigh moves forward.
                r[L_KNEE] = rx(0.1 + 0.32 * (1.0 + p.cos()));
                r[R_KNEE] = rx(0.1 + 0.32 * (1.0 - p.cos()));
                r[L_ANKLE] = rx(0.15 * (p + 0.5).sin());
                r[R_ANKLE] = rx(-0.15 * (p + 0.5).sin());
                // Arms hang, then swing opposite to the same side's leg.
                r[L_SHOULDER] = rx(arm_swing * p.sin()) * rz(-1.25);
                r[R_SHOULDER] = rx(-arm_swing * p.sin()) * rz(1.25);
                r[L_ELBOW] = ry(-(0.3 + 0.2 * (1.0 - p.sin())));
                r[R_ELBOW] = ry(0.3 + 0.2 * (1.0 + p.sin()));
                for j in [SPINE1, SPINE2, SPINE3] {
                    r[j] = ry(-0.06 * p.sin());
                }
                r[NECK] = ry(0.1 * p.sin());
                r[PELVIS] = Rotation3::identity();
                // Walk along the heading (facing the camera at yaw 0 means moving towards -z), with the
                // pelvis's sway and bob.
                if i > 0 {
                    let dt = 1.0 / fps;
                    position[0] += speed * dt * heading.sin();
                    position[2] -= speed * dt * heading.cos();
                }
                let sway = 0.02 * p.sin();
                let bob = 0.015 * (2.0 * p).cos();
                out.push(MotionFrame {
                    rotations: r,
                    yaw: heading + 0.08 * p.sin(),
                    displacement: [
                        position[0] + sway * heading.cos(),
                        bob,
                        position[2] + sway * heading.sin(),
                    ],
                });
            }
            out
        }
        Motion::Dance => {
            let period = rng.range(1.6, 2.2) as f64;
            let phase0 = rng.range(0.0, std::f32::consts::TAU) as f64;
            let raise = rng.range(0.6, 0.9) as f64;
            let twist = rng.range(0.12, 0.18) as f64;
            let duration = (count.max(2) - 1) as f64 / fps;
            let turn = rng.range(0.6, 1.0) as f64 * (duration / 2.5).min(1.0);
            (0..count)
                .map(|i| {
                    let time = i as f64 / fps;
                    let p = two_pi * time / period + phase0;
                    let s = (time / duration).clamp(0.0, 1.0);
                    let mut r = identity_frame();
                    // Arms swing high: positive z at the left shoulder raises the left arm above the
                    // horizontal.
                    r[L_SHOULDER] = rx(0.3 * p.cos()) * rz(0.25 + raise * p.sin());
                    r[R_SHOULDER] = rx(-0.3 * p.sin()) * rz(-(0.25 + raise * (p + 1.6).sin()));
                    r[L_ELBOW] = ry(-(0.5 + 0.4 * (2.0 * p).sin()));
                    r[R_ELBOW] = ry(0.5 + 0.4 * (2.0 * p + 1.0).sin());
                    // Side steps and knee lifts.
                    let lift_l = 0.5 + 0.5 * (2.0 * p).sin();
                    let lift_r = 0.5 - 0.5 * (2.0 * p).sin();
                    r[L_HIP] = rx(-0.45 * lift_l) * rz(0.12 + 0.1 * p.sin());
                    r[R_HIP] = rx(-0.45 * lift_r) * rz(-(0.12 - 0.1 * p.sin()));
                    r[L_KNEE] = rx(0.15 + 0.7 * lift_l);
                    r[R_KNEE] = rx(0.15 + 0.7 * lift_r);
                    r[L_ANKLE] = rx(0.2 * lift_l);
                    r[R_ANKLE] = rx(0.2 * lift_r);
                    for j in [SPINE1, SPINE2, SPINE3] {
                        r[j] = ry(twist * p.sin()) * rz(0.05 * (2.0 * p).sin());
                    }
                    r[HEAD] = rx(0.15 * (2.0 * p).sin());
                    MotionFrame {
                        rotations: r,
                        yaw: turn * (std::f64::consts::PI * s).sin() + 0.3 * (0.5 * p).sin(),
                        displacement: [0.12 * p.sin(), 0.03 * (lift_l.min(lift_r)), 0.0],
                    }
                })
                .collect()
        }
    }
}

/// SMPL axis-angle of a frame's rotations, the root's from its yaw.
pub(crate) fn to_pose(frame: &MotionFrame) -> [f32; POSE_LEN] {
    let mut pose = [0.0f32; POSE_LEN];
    for j in 0..NUM_JOINTS {
        let r = if j == 0 {
            root_rotation(frame.yaw) * frame.rotations[0]
        } else {
            frame.rotations[j]
        };
        let aa = log_map(&r);
        for k in 0..3 {
            pose[3 * j + k] = aa[k] as f32;
        }
    }
    pose
}

/// The swing of hanging cloth per frame: a twist about the vertical axis (radians) and a sideways
/// offset (x, z in canonical axes, metres), each a damped spring driven by the root's yaw rate and the
/// pelvis's acceleration, so the hem lags and overshoots the body's motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Swing {
    pub twist: f32,
    pub offset: [f32; 2],
}

/// Natural frequency and damping ratio of the hem's swing.
const SWING_HZ: f64 = 1.3;
const SWING_DAMPING: f64 = 0.3;
/// Twist target per rad/s of yaw rate, and offset target per m/s² of acceleration.
const TWIST_GAIN: f64 = 0.06;
const OFFSET_GAIN: f64 = 0.05;

pub(crate) fn swing(yaw: &[f64], trans: &[[f64; 3]], fps: f64) -> Vec<Swing> {
    let n = yaw.len();
    let k = (std::f64::consts::TAU * SWING_HZ).powi(2);
    let c = 2.0 * SWING_DAMPING * k.sqrt();
    let rate = |i: usize| -> f64 {
        if n < 2 {
            return 0.0;
        }
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
        (yaw[b] - yaw[a]) * fps / (b - a) as f64
    };
    // World acceleration of the root, turned into canonical axes (the root maps canonical x to world x
    // and canonical z to world -z at yaw 0).
    let accel = |i: usize| -> [f64; 2] {
        if n < 3 {
            return [0.0; 2];
        }
        let i = i.clamp(1, n - 2);
        let a: [f64; 3] =
            std::array::from_fn(|d| (trans[i + 1][d] - 2.0 * trans[i][d] + trans[i - 1][d]) * fps * fps);
        let (s, co) = yaw[i].sin_cos();
        [a[0] * co + a[2] * s, a[0] * s - a[2] * co]
    };
    let target = |i: usize| -> [f64; 3] {
        let a = accel(i);
        [
            (-TWIST_GAIN * rate(i)).clamp(-0.3, 0.3),
            (-OFFSET_GAIN * a[0]).clamp(-0.08, 0.08),
            (-OFFSET_GAIN * a[1]).clamp(-0.08, 0.08),
        ]
    };
    let mut x = if n > 0 { target(0) } else { [0.0; 3] };
    let mut v = [0.0f64; 3];
    let substeps = 8;
    let dt = 1.0 / (fps * substeps as f64);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        if i > 0 {
            let (t0, t1) = (target(i - 1), target(i));
            for s in 0..substeps {
                let f = (s as f64 + 0.5) / substeps as f64;
                for d in 0..3 {
                    let goal = t0[d] + f * (t1[d] - t0[d]);
                    v[d] += dt * (-k * (x[d] - goal) - c * v[d]);
                    x[d] += dt * v[d];
                }
            }
        }
        out.push(Swing {
            twist: x[0] as f32,
            offset: [x[1] as f32, x[2] as f32],
        });
    }
    out
}

/// Smooth per-joint rotation errors over time: for each joint and axis two sinusoids of random
/// frequency (0.2-1 Hz) and phase, scaled so the rotation angle's RMS is `sigma_degrees`.
pub(crate) fn jitter(
    poses: &[[f32; POSE_LEN]],
    sigma_degrees: f32,
    fps: f64,
    rng: &mut Rng,
) -> Vec<[f32; POSE_LEN]> {
    let per_axis = (sigma_degrees.to_radians() / 3f32.sqrt()) as f64;
    let waves: Vec<[(f64, f64); 2]> = (0..POSE_LEN)
        .map(|_| {
            std::array::from_fn(|_| {
                (
                    rng.range(0.2, 1.0) as f64 * std::f64::consts::TAU,
                    rng.range(0.0, std::f32::consts::TAU) as f64,
                )
            })
        })
        .collect();
    poses
        .iter()
        .enumerate()
        .map(|(i, pose)| {
            let t = i as f64 / fps;
            let mut out = *pose;
            for j in 0..NUM_JOINTS {
                let d: [f64; 3] = std::array::from_fn(|a| {
                    let w = &waves[3 * j + a];
                    per_axis * ((w[0].0 * t + w[0].1).sin() + (w[1].0 * t + w[1].1).sin())
                });
                let r = Rotation3::new(Vector3::new(
                    pose[3 * j] as f64,
                    pose[3 * j + 1] as f64,
                    pose[3 * j + 2] as f64,
                )) * Rotation3::new(Vector3::new(d[0], d[1], d[2]));
                let aa = log_map(&r);
                for k in 0..3 {
                    out[3 * j + k] = aa[k] as f32;
                }
            }
            out
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn root_yaw_inverts_root_rotation() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 2.9] {
            let frame = MotionFrame {
                rotations: identity_frame(),
                yaw,
                displacement: [0.0; 3],
            };
            let pose = to_pose(&frame);
            assert!(
                (root_yaw([pose[0], pose[1], pose[2]]) - yaw).abs() < 1e-5,
                "{yaw}"
            );
        }
    }

    #[test]
    fn the_flipped_root_faces_the_camera_with_y_down() {
        let r = root_rotation(0.0);
        let up = r * Vector3::new(0.0, 1.0, 0.0);
        let forward = r * Vector3::new(0.0, 0.0, 1.0);
        let left = r * Vector3::new(1.0, 0.0, 0.0);
        assert!((up - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        assert!((forward - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // The subject's left stays at +x: the image's right, as for a person facing the camera.
        assert!((left - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_steady_turn_twists_the_hem_against_the_turn() {
        let fps = 30.0;
        let yaw: Vec<f64> = (0..90).map(|i| i as f64 / fps).collect();
        let trans = vec![[0.0; 3]; 90];
        let s = swing(&yaw, &trans, fps);
        // 1 rad/s settles at -TWIST_GAIN rad.
        assert!((s[89].twist as f64 + TWIST_GAIN).abs() < 0.01, "{:?}", s[89]);
        assert!(s.iter().all(|x| x.offset == [0.0, 0.0]));
    }

    #[test]
    fn jitter_has_the_requested_size() {
        let poses = vec![[0.0f32; POSE_LEN]; 300];
        let mut rng = Rng::stream(3, "jitter", 0);
        let j = jitter(&poses, 3.0, 30.0, &mut rng);
        let mut sq = 0.0f64;
        for p in &j {
            for k in 0..NUM_JOINTS {
                let a = (p[3 * k].powi(2) + p[3 * k + 1].powi(2) + p[3 * k + 2].powi(2)) as f64;
                sq += a;
            }
        }
        let rms = (sq / (300 * NUM_JOINTS) as f64).sqrt().to_degrees();
        assert!((rms - 3.0).abs() < 0.6, "{rms}");
        // Smooth: consecutive frames differ far less than the amplitude.
        let step = (j[1][3] - j[0][3]).abs().to_degrees();
        assert!(step < 0.6, "{step}");
    }
}
