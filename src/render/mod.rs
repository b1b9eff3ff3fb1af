//! Software rasterizer: triangle meshes into a z-buffer with face ids and barycentrics.
//! Shared by visibility tests, synthetic captures, metrics and the differentiable renderer.
//!
//! Conventions: vertices arrive already projected, `[u, v, z]` with u, v in pixels (pixel centres at
//! integer coordinates, x right, y down, as OpenCV) and z the camera-space depth (> 0 in front).
//! Coverage is decided exactly on a fixed-point grid (1/256 px) with the top-left fill rule, so meshes
//! have no cracks and no double hits on shared edges; attributes are perspective-correct.

mod raster;
mod visibility;

pub use raster::{
    Attribute, Fragment, MAX_SIDE, MeshView, Raster, RasterOptions, RenderError, rasterize, rasterize_many,
};
pub use visibility::{
    DepthSampling, Occluders, mesh_vertices_visible, point_visible, point_visible_with, points_visible,
    sample_depth,
};
