//! recmv: dynamic 3D garments with open boundaries from a monocular video (REC-MV, CVPR 2023) on CPUs.
//! Layers, lowest first: data model and math, then render/export/metrics, then the pipeline, then the service.

// Index loops over small fixed arrays (joints, axes) read like the maths they implement.
#![allow(clippy::needless_range_loop)]

pub mod body;
pub mod camera;
pub mod capture;
pub mod check;
pub mod export;
pub mod garment;
pub mod geometry;
pub mod jobs;
pub mod metrics;
pub mod npy;
pub mod recon;
pub mod render;
pub mod service;
pub mod store;
pub mod synth;
