//! Fidelity metrics against ground truth: Chamfer distance, temporal consistency (CCV, accel), mask IoU.
//! Inputs are metres, every distance reported is in centimetres; parallel work runs on the caller's pool.
//!
//! # Definitions
//!
//! All distances are Euclidean, computed in f64 from the f32 positions, and multiplied by 100 (m to cm).
//!
//! - **Samples** `S(M, n, seed)`: `n` points on mesh `M`, area-uniform. Sample `i` picks its triangle at
//!   `(i + u_i) / n` of the cumulative area (stratified: one uniform draw per `1/n` slice of the area) and a
//!   uniform point inside it (`√r1`, `r2` barycentrics). Deterministic for a seed ([`sample_surface`]).
//! - **Point-to-surface distance** `d(p, M) = min over triangles T of M of |p - T|`, the exact distance to
//!   the closest point of the (closed, filled) triangle ([`SurfaceDistance`]; no approximation by samples).
//! - **Chamfer distance** of a result `R` against the truth `G` at one frame, with `n = 10 000` by default:
//!   `CD(R→G) = mean over p in S(R, n) of d(p, G)`, `CD(G→R) = mean over q in S(G, n) of d(q, R)`, and
//!   `CD = (CD(R→G) + CD(G→R)) / 2`, the number REC-MV reports. Distances are not squared. Over a sequence
//!   each of the three is averaged over the evaluated frames ([`chamfer`], [`eval::eval`]).
//! - **CCV** of a fixed-topology sequence `x_v^t` (`V` vertices, `N` frames): for each adjacent pair
//!   `CCV_t = sqrt(1/V Σ_v |x_v^{t+1} - x_v^t|²)`, `t = 0..N-2`; the sequence's CCV is `mean_t CCV_t`
//!   ([`ccv_per_pair`]); between different meshes, as the RMS over the surface, each vertex weighing a third
//!   of its faces' area ([`ccv_per_pair_on_surface`], what eval reports). Against the truth ([`compare_ccv`]): `diff = mean_t |CCV_t(R) - CCV_t(G)|` and
//!   `signed_diff = mean_t CCV_t(R) - mean_t CCV_t(G)` (positive: the result moves more than the truth).
//! - **accel** (REC-MV's `tools/compute_CSI.py`): for each consecutive triple `(a, b, c) = (t, t+1, t+2)`,
//!   `accel_t = 1/V Σ_v |(b_v - a_v) - (c_v - b_v)|`; the sequence's accel is `mean_t accel_t`
//!   ([`accel_per_triple`]).
//! - **IoU** of two boolean masks: `|A ∩ B| / |A ∪ B|`, defined as 1 when both are empty ([`iou`]).

mod chamfer;
pub mod curves;
pub mod eval;
mod mask;
mod sample;
mod temporal;

use crate::export::ExportError;
use crate::render::RenderError;

pub use chamfer::{
    Chamfer, ChamferOptions, PreparedSurface, SurfaceDistance, chamfer, chamfer_prepared, mean_distance_cm,
    point_triangle_distance_sq,
};
pub use eval::{EvalOptions, EvalReport, GarmentReport, MaskSource, eval};
pub use mask::{iou, visible_silhouettes};
pub use sample::{SplitMix64, sample_surface, sample_surface_faces};
pub use temporal::{
    CcvComparison, accel_per_triple, ccv_per_pair, ccv_per_pair_on_surface, compare_ccv, mean,
};

/// Centimetres per metre: meshes are in metres, reports in centimetres.
pub const CM_PER_M: f64 = 100.0;

#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("face {face} refers to vertex {index}, but the mesh has {vertices} vertices")]
    FaceIndex {
        face: usize,
        index: u32,
        vertices: usize,
    },
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFinite { vertex: usize },
    #[error("the mesh has no triangle of positive area to sample or measure against")]
    EmptySurface,
    #[error("frame {frame} has {found} vertices but frame 0 has {expected}; the sequence needs one topology")]
    VertexCount {
        frame: usize,
        expected: usize,
        found: usize,
    },
    #[error("the sequence's frames have no vertices")]
    NoVertices,
    #[error("the result has {result} per-frame values but the truth has {truth}; they must match")]
    SeriesLength { result: usize, truth: usize },
    #[error("masks differ in size: {a} and {b} pixels")]
    MaskSize { a: usize, b: usize },
    #[error("frame {frame}, garment {garment:?}: the label mask has {found} pixels, the image {expected}")]
    LabelMask {
        frame: usize,
        garment: String,
        expected: usize,
        found: usize,
    },
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error("frame {frame}: {source}")]
    AtFrame { frame: usize, source: Box<MetricsError> },
    #[error("invalid option: {0}")]
    Options(String),
    #[error("{file}: {source}")]
    Obj { file: String, source: ExportError },
    #[error("{file}: {source}")]
    InFile { file: String, source: Box<MetricsError> },
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: {source}")]
    Zip {
        path: String,
        source: zip::result::ZipError,
    },
    #[error("{dir} has neither meshes.zip nor a meshes/ folder")]
    NoMeshes { dir: String },
    #[error("{location} holds no <garment>_%06d.obj meshes")]
    NoFrames { location: String },
    #[error("missing {file}")]
    MissingFile { file: String },
    #[error("{file} has no ground-truth counterpart")]
    NoGroundTruth { file: String },
    #[error(
        "{file}: topology differs from frame 0 ({vertices} vertices, {faces} faces; frame 0 has \
         {expected_vertices} and {expected_faces}, or other faces)"
    )]
    TopologyChanged {
        file: String,
        vertices: usize,
        faces: usize,
        expected_vertices: usize,
        expected_faces: usize,
    },
    #[error("encoding the report: {0}")]
    Json(#[from] serde_json::Error),
}
