//! SMPL's forward kinematics and linear blend skinning as burn tensors, so a loss on posed garment points
//! reaches each frame's pose and translation (the refinement REC-MV runs with its garments).
//!
//! The same chain as `BodyModel::joint_transforms` (no pose blend shapes, which garments do not use), in
//! f32: Rodrigues per joint, composed down the parents, then each joint's rest position undone.

use burn::prelude::*;
use burn::tensor::TensorData;

use crate::body::NUM_JOINTS;

/// What the chain needs of the body: its parents and the shaped rest joints.
#[derive(Debug, Clone)]
pub struct Skeleton {
    pub parents: [Option<usize>; NUM_JOINTS],
    pub rest_joints: [[f32; 3]; NUM_JOINTS],
}

/// Rotation matrices `[m, 3, 3]` of axis-angle rows `[m, 3]`: `I + sin θ/θ K + 2 sin²(θ/2)/θ² K²`, whose
/// second coefficient keeps its precision at small angles where `1 - cos θ` would not.
pub fn rodrigues(axis_angle: Tensor<2>) -> Tensor<3> {
    let [m, _] = axis_angle.dims();
    let device = axis_angle.device();
    let theta2 = axis_angle.clone().powi_scalar(2).sum_dim(1).add_scalar(1e-12);
    let theta = theta2.clone().sqrt();
    let first = theta.clone().sin() / theta.clone();
    let half_sin = theta.div_scalar(2.0).sin();
    let second = half_sin.powi_scalar(2).mul_scalar(2.0) / theta2;
    let [x, y, z] = [0, 1, 2].map(|k| axis_angle.clone().narrow(1, k, 1));
    let zero = Tensor::<2>::zeros([m, 1], &device);
    let skew = Tensor::cat(
        vec![
            zero.clone(),
            z.clone().neg(),
            y.clone(),
            z,
            zero.clone(),
            x.clone().neg(),
            y.neg(),
            x,
            zero,
        ],
        1,
    )
    .reshape([m, 3, 3]);
    let skew2 = skew.clone().matmul(skew.clone());
    let identity = Tensor::<3>::from_data(
        TensorData::new(
            [1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0].to_vec(),
            [1, 3, 3],
        ),
        &device,
    );
    identity + skew * first.reshape([m, 1, 1]) + skew2 * second.reshape([m, 1, 1])
}

impl Skeleton {
    /// Skinning transforms `[frames, NUM_JOINTS, 12]` (3x4 row-major per joint, rest point to world) of
    /// poses `[frames, 72]` and translations `[frames, 3]`.
    pub fn skinning(&self, pose: Tensor<2>, trans: Tensor<2>) -> Tensor<3> {
        let [frames, _] = pose.dims();
        let device = pose.device();
        let local = rodrigues(pose.reshape([frames * NUM_JOINTS, 3])).reshape([frames, NUM_JOINTS, 3, 3]);
        let column = |p: [f32; 3]| Tensor::<3>::from_data(TensorData::new(p.to_vec(), [1, 3, 1]), &device);
        let mut rotations: Vec<Tensor<3>> = Vec::with_capacity(NUM_JOINTS);
        let mut origins: Vec<Tensor<3>> = Vec::with_capacity(NUM_JOINTS);
        for j in 0..NUM_JOINTS {
            let r = local.clone().narrow(1, j, 1).reshape([frames, 3, 3]);
            let joint = self.rest_joints[j];
            let (rotation, origin) = match self.parents[j] {
                Some(p) => {
                    let offset = [0, 1, 2].map(|k| joint[k] - self.rest_joints[p][k]);
                    let parent = rotations[p].clone();
                    let origin = parent.clone().matmul(column(offset)) + origins[p].clone();
                    (parent.matmul(r), origin)
                }
                None => (r, trans.clone().reshape([frames, 3, 1]) + column(joint)),
            };
            rotations.push(rotation);
            origins.push(origin);
        }
        let transforms: Vec<Tensor<3>> = (0..NUM_JOINTS)
            .map(|j| {
                let r = rotations[j].clone();
                let t = origins[j].clone() - r.clone().matmul(column(self.rest_joints[j]));
                Tensor::cat(vec![r, t], 2).reshape([frames, 1, 12])
            })
            .collect();
        Tensor::cat(transforms, 1)
    }
}

/// Points `[n, 3]` skinned by one frame's transforms `[NUM_JOINTS, 12]` with weights `[n, NUM_JOINTS]`.
pub fn skin(points: Tensor<2>, weights: Tensor<2>, transforms: Tensor<2>) -> Tensor<2> {
    let [n, _] = points.dims();
    let blended = weights.matmul(transforms).reshape([n, 3, 4]);
    let ones = Tensor::<2>::ones([n, 1], &points.device());
    let homogeneous = Tensor::cat(vec![points, ones], 1).reshape([n, 4, 1]);
    blended.matmul(homogeneous).reshape([n, 3])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::BodyModel;
    use burn::prelude::Device;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// The tensor chain against the body model's own f64 chain, on poses well away from the rest pose.
    #[test]
    fn the_tensor_chain_matches_the_body_models_f64_one() {
        let body = BodyModel::embedded().unwrap();
        let shaped = body.shaped(&[0.5, -0.3, 0.0, 0.2]).unwrap();
        let skeleton = Skeleton {
            parents: body.parents,
            rest_joints: shaped.joints.map(|j| j.map(|x| x as f32)),
        };
        let device = Device::flex();
        let poses: Vec<[f32; 72]> = (0..3)
            .map(|f| std::array::from_fn(|i| 0.6 * ((i * 7 + f * 13) as f32 * 0.37).sin()))
            .collect();
        let trans = [[0.1, -0.2, 2.5], [0.0, 0.0, 3.0], [-0.3, 0.1, 2.0]];
        let pose_t = Tensor::<2>::from_data(TensorData::new(poses.concat(), [3, 72]), &device);
        let trans_t = Tensor::<2>::from_data(TensorData::new(trans.concat(), [3, 3]), &device);
        let got = values(skeleton.skinning(pose_t, trans_t));
        for f in 0..3 {
            let (_, want, _) = body.joint_transforms(&shaped.joints, &poses[f], trans[f]);
            for j in 0..NUM_JOINTS {
                for k in 0..12 {
                    let g = got[(f * NUM_JOINTS + j) * 12 + k];
                    assert!(
                        (g - want.0[j][k]).abs() < 2e-5,
                        "frame {f} joint {j} entry {k}: {g} vs {}",
                        want.0[j][k]
                    );
                }
            }
        }
    }

    /// Rodrigues at a tiny angle is the identity plus the skew matrix, to first order.
    #[test]
    fn rodrigues_is_exact_near_zero() {
        let device = Device::flex();
        let aa = Tensor::<2>::from_data(TensorData::new(vec![1e-4f32, -2e-4, 3e-4], [1, 3]), &device);
        let r = values(rodrigues(aa));
        let want = [1.0, -3e-4, -2e-4, 3e-4, 1.0, -1e-4, 2e-4, 1e-4, 1.0];
        for (g, w) in r.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{r:?}");
        }
    }

    /// One joint's transform applied by `skin` moves a point as `SkinningTransforms::apply` does.
    #[test]
    fn skin_applies_the_blended_transform() {
        let device = Device::flex();
        let body = BodyModel::embedded().unwrap();
        let shaped = body.shaped(&[]).unwrap();
        let pose: [f32; 72] = std::array::from_fn(|i| 0.3 * (i as f32 * 0.91).cos());
        let (_, want, _) = body.joint_transforms(&shaped.joints, &pose, [0.2, 0.1, 2.0]);
        let transforms = Tensor::<2>::from_data(TensorData::new(want.0.concat(), [NUM_JOINTS, 12]), &device);
        let points = [[0.1f32, 0.2, 0.05], [-0.2, -0.4, 0.1]];
        let weights: Vec<[f32; NUM_JOINTS]> = (0..2)
            .map(|p| std::array::from_fn(|j| if j == 1 + p || j == 3 { 0.5 } else { 0.0 }))
            .collect();
        let got = values(skin(
            Tensor::<2>::from_data(TensorData::new(points.concat(), [2, 3]), &device),
            Tensor::<2>::from_data(TensorData::new(weights.concat(), [2, NUM_JOINTS]), &device),
            transforms,
        ));
        for p in 0..2 {
            let w = want.apply(&weights[p], points[p]);
            for k in 0..3 {
                assert!((got[3 * p + k] - w[k]).abs() < 1e-5);
            }
        }
    }
}
