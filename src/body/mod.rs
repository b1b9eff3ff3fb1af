//! Body model: SMPL-layout linear blend skinning and the diffused skinning field of canonical space.
//! Loads any SMPL-layout .npz, the embedded open body by default.
