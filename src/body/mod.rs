//! Body model: SMPL-layout linear blend skinning and the diffused skinning field of canonical space.
//! Loads any SMPL-layout .npz, the embedded open body by default.

pub mod model;
pub mod skinning;

pub use model::{
    BodyError, BodyModel, JOINT_NAMES, NUM_BETAS, NUM_JOINTS, POSE_LEN, PosedBody, ShapedBody,
    SkinningTransforms, joint_index,
};
pub use skinning::{SkinningField, WeightSource};

#[cfg(test)]
mod tests;
