//! Triangle meshes and the geometric algorithms the pipeline shares.
//! One algorithm a file; everything works on plain `[f32; 3]` points.

pub mod caps;
pub mod clip;
pub mod laplacian;
pub mod marching_cubes;
pub mod mesh;
pub mod nearest;
pub mod nricp;
pub mod shapes;
pub mod subdivide;
pub mod sums;

pub use mesh::{Mesh, MeshError};
pub use nearest::PointGrid;
