//! Software rasterizer: triangle meshes into a z-buffer with face ids and barycentrics.
//! Shared by visibility tests, synthetic captures, metrics and the differentiable renderer.

mod raster;
pub mod splat;
mod visibility;

pub use raster::{
    Attribute, Fragment, MAX_SIDE, MeshView, Raster, RasterOptions, RenderError, rasterize, rasterize_many,
    rasterize_world,
};
pub use visibility::{
    DepthSampling, Occluders, mesh_vertices_visible, point_visible, point_visible_with, points_visible,
    sample_depth,
};
