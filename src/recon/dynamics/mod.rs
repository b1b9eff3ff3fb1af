//! Per-frame garment dynamics (REC-MV section 3.2): a non-rigid deformation field with per-frame codes
//! applied before skinning, and each frame's pose and translation refined with it, fitted to every frame.

pub mod contour;
pub mod field;
pub mod fit;
pub mod kinematics;
pub mod photometric;

pub use field::MotionWeights;
pub use fit::{DynamicsError, DynamicsOptions, GarmentInput, Motions, Scene, evaluate, optimize};
