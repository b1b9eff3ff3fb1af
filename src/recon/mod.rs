//! The reconstruction pipeline: stages from a capture to garment sequences, with progress and cancel.
//! Knows nothing of HTTP or SQL; the service drives it through one call, `run`.

pub mod artifacts;
pub mod colours;
pub mod curves;
pub mod curves2d;
pub mod dynamics;
pub mod evaluate;
pub mod ops;
pub mod pipeline;
pub mod preset;
pub mod progress;
pub mod report;
pub mod runner;
pub mod stages;
pub mod surface;

pub use artifacts::{Artifact, ArtifactError, ArtifactOptions, write_artifacts, write_artifacts_with};
pub use pipeline::{
    CurveTrack, Preset, ReconError, ReconOptions, ReconResult, keyframe_indices, run, stage_names, stages,
};
pub use progress::{
    CancelToken, CheckpointStore, CollectProgress, DirCheckpoints, MemoryCheckpoints, NoProgress,
    ProgressEvent, ProgressSink,
};
pub use report::Report;
