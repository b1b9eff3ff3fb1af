//! Feature curves: canonical 3D curves in REC-MV's intersection-free form, fitted to 2D visible curves with
//! surface-aware visibility, and the curve-aware alignment of the garment templates to them.

pub mod fit;
pub mod model;
pub mod stage;

pub use model::{CURVE_POINTS, Curve3d, Rigid, resample_closed};
