//! Software rasterizer: triangle meshes into a z-buffer with face ids and barycentrics.
//! Shared by visibility tests, synthetic captures, metrics and the differentiable renderer.
