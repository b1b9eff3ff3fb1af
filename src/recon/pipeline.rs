//! The pipeline's one entry point: a capture, options, a progress sink, a cancel token and a checkpoint
//! store in; one open mesh per garment over all frames out, with the job's quality report.
//!
//! `run` is the list of stages (modules of `stages/`); the runner restores, times and reports them.
//! The implicit surfaces and their registration (`stages::surface`, `stages::register`) run between
//! `curves` and `pose` when the options give them sizes (see `Preset::surface`).

use serde::{Deserialize, Serialize};

use super::curves::Curve3d;
pub use super::curves::stage::CurveTrack;
use super::progress::{CancelToken, CheckpointStore, ProgressEvent, ProgressSink};
use super::report::Report;
use super::runner::{RunContext, Runner, StageInfo};
use super::stages::curves::Curves;
use super::stages::curves2d::Curves2d;
use super::stages::dynamics::{Dynamics, Moved};
use super::stages::evaluate::Evaluate;
use super::stages::pose::Pose;
use super::stages::register::{Register, Registered};
use super::stages::surface::Surface;
use super::stages::templates::Templates;
use crate::body::BodyModel;
use crate::capture::{BodyModelId, Capture};
use crate::export::{BodyTrack, Sequence};
use crate::garment::{GarmentType, Template, TemplateError};

pub use super::preset::Preset;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReconOptions {
    /// The garments to reconstruct; empty means the capture's own list.
    pub garments: Vec<GarmentType>,
    #[serde(default)]
    pub preset: Preset,
    /// Skip the curve stages: every garment keeps its template outline (the baseline, for comparisons
    /// and the quickest preview).
    #[serde(default)]
    pub template_only: bool,
    /// The surface stages' sizes instead of the preset's (tests and benchmarks; never from a request).
    #[serde(skip)]
    pub sizes: Option<super::surface::SurfaceOptions>,
    /// The dynamics stage's sizes instead of the preset's (tests and benchmarks; never from a request).
    #[serde(skip)]
    pub dynamics_sizes: Option<super::dynamics::DynamicsOptions>,
}

impl ReconOptions {
    /// The surface stages' sizes: the explicit ones, else the preset's (`None`: curve stages only).
    pub fn surface(&self) -> Option<super::surface::SurfaceOptions> {
        if self.template_only {
            return None;
        }
        self.sizes.or_else(|| self.preset.surface())
    }

    /// The dynamics stage's sizes (`None`: every frame is the registered mesh skinned to the captured
    /// pose). It needs the surface stages' registered meshes.
    pub fn dynamics(&self) -> Option<super::dynamics::DynamicsOptions> {
        self.surface()?;
        self.dynamics_sizes.or_else(|| self.preset.dynamics())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ReconError {
    #[error("no garments to reconstruct: name them in the job or in the capture")]
    NoGarments,
    #[error("{first} and {second} cannot be worn together: {reason}")]
    Outfit {
        first: GarmentType,
        second: GarmentType,
        reason: &'static str,
    },
    #[error("body: {0}")]
    Body(#[from] crate::body::BodyError),
    #[error("template: {0}")]
    Template(#[from] TemplateError),
    /// A garment's implicit surface could not be built or registered (a degenerate mesh or fit).
    #[error("surface of {garment}: {message}")]
    Surface { garment: GarmentType, message: String },
    /// The per-frame motion could not be fitted (a degenerate frame).
    #[error("dynamics: {0}")]
    Dynamics(String),
    #[error("cancelled")]
    Cancelled,
}

/// What a run produces.
#[derive(Debug, Clone)]
pub struct ReconResult {
    pub sequence: Sequence,
    /// The garments' canonical meshes: registered to their implicit surfaces, or curve-aligned templates.
    pub templates: Vec<Template>,
    /// The fitted canonical feature curves (empty when no curves were observed).
    pub curves: Vec<Curve3d>,
    pub curve_tracks: Vec<CurveTrack>,
    pub report: Report,
    /// The posed body in every frame (exported on request, beside the garments).
    pub body: BodyTrack,
}

/// `count` frame indices spread evenly over `frames` (all of them when there are fewer).
pub fn keyframe_indices(frames: usize, count: usize) -> Vec<usize> {
    if frames <= count.max(1) {
        return (0..frames).collect();
    }
    let mut out: Vec<usize> = (0..count).map(|k| k * frames / count).collect();
    out.dedup();
    out
}

/// The pipeline's stages under `options`, in order: what overall progress is laid out over.
pub fn stages(options: &ReconOptions) -> Vec<&'static dyn StageInfo> {
    let mut list: Vec<&'static dyn StageInfo> = vec![&Templates, &Curves2d, &Curves];
    if options.surface().is_some() {
        list.extend([&Surface as &dyn StageInfo, &Register]);
    }
    if options.dynamics().is_some() {
        list.push(&Dynamics);
    }
    list.extend([&Pose as &dyn StageInfo, &Evaluate]);
    list
}

/// Stage names in the order a run under `options` reports them.
pub fn stage_names(options: &ReconOptions) -> Vec<&'static str> {
    stages(options).iter().map(|s| s.name()).collect()
}

/// Runs the pipeline. Everything parallel runs on the caller's rayon pool (`pool.install(|| run(..))`),
/// so the caller's thread budget holds.
pub fn run(
    capture: &Capture,
    body: &BodyModel,
    options: &ReconOptions,
    progress: &dyn ProgressSink,
    cancel: &CancelToken,
    checkpoints: &dyn CheckpointStore,
) -> Result<ReconResult, ReconError> {
    let garments = outfit(capture, body, options, progress)?;
    let cx = RunContext {
        capture,
        body,
        options,
    };
    let mut runner = Runner::new(cx, &stages(options), progress, cancel, checkpoints);
    let prepared = runner.run(&Templates, &garments)?;
    let observed = runner.run(&Curves2d, &&prepared)?;
    let fitted = runner.run(&Curves, &(&prepared, &observed))?;
    let registered = if options.surface().is_some() {
        let surfaces = runner.run(&Surface, &(&prepared, &fitted))?;
        runner.run(&Register, &(&prepared, &fitted, &surfaces))?
    } else {
        Registered {
            templates: fitted.templates.clone(),
            weights: prepared.weights.clone(),
        }
    };
    let moved = if options.dynamics().is_some() {
        runner.run(&Dynamics, &(&prepared, &observed, &registered))?
    } else {
        Moved { motions: None }
    };
    let posed = runner.run(&Pose, &(&prepared, &fitted, &registered, &moved))?;
    let iou = runner.run(&Evaluate, &&posed)?;
    let mut report = Report::new(
        capture,
        &posed.sequence,
        options,
        iou,
        runner.timings(),
        fitted.reports,
        fitted.solves,
    );
    let refined = options.dynamics().is_some_and(|d| d.refine_pose);
    report.refined_poses = moved
        .motions
        .filter(|_| refined)
        .map(|m| refined_poses(capture, &m));
    Ok(ReconResult {
        body: BodyTrack {
            faces: body.faces.clone(),
            frames: posed.bodies,
        },
        sequence: posed.sequence,
        templates: registered.templates,
        curves: fitted.curves,
        curve_tracks: posed.curve_tracks,
        report,
    })
}

/// The refined poses as report.json lists them, with their change from the capture's.
fn refined_poses(capture: &Capture, motions: &super::dynamics::Motions) -> Vec<super::report::RefinedPose> {
    capture
        .frames
        .iter()
        .zip(&motions.poses)
        .map(|(f, (pose, trans))| {
            let rms = |a: &[f32], b: &[f32]| {
                (a.iter()
                    .zip(b)
                    .map(|(x, y)| ((x - y) as f64).powi(2))
                    .sum::<f64>()
                    / a.len().max(1) as f64)
                    .sqrt()
            };
            super::report::RefinedPose {
                frame: f.index,
                pose: pose.to_vec(),
                trans: *trans,
                pose_change_deg: rms(pose, &f.pose).to_degrees(),
                trans_change_m: rms(trans, &f.trans),
            }
        })
        .collect()
}

/// The garments to reconstruct, checked as an outfit, with a warning when the body model is not the one
/// the capture's parameters were made for.
fn outfit(
    capture: &Capture,
    body: &BodyModel,
    options: &ReconOptions,
    progress: &dyn ProgressSink,
) -> Result<Vec<GarmentType>, ReconError> {
    let mut garments = if options.garments.is_empty() {
        capture.garments.clone()
    } else {
        options.garments.clone()
    };
    check_outfit(&garments)?;
    // The curve stage's mask check settles one garment at a time against the others as they stand, and
    // the top occludes the pants' waist: its order changes the result (a top and pants rotating, seed 3,
    // noise 1, held other curves with the pants listed first). The occluder goes first, always.
    garments.sort_by_key(|g| (g.is_bottom(), *g));
    if capture.body.model != BodyModelId::OpenBodyV1 && body.name.contains("embedded") {
        progress.report(ProgressEvent::Warning {
            message: format!(
                "the capture's SMPL parameters are for {} but the server uses the embedded open body; \
                 betas and joint positions differ between the two models",
                capture.body.model
            ),
        });
    }
    Ok(garments)
}

/// At most one upper garment (or a dress, which is both) and one bottom.
fn check_outfit(garments: &[GarmentType]) -> Result<(), ReconError> {
    if garments.is_empty() {
        return Err(ReconError::NoGarments);
    }
    for (i, &a) in garments.iter().enumerate() {
        for &b in &garments[i + 1..] {
            if a == b {
                return Err(ReconError::Outfit {
                    first: a,
                    second: b,
                    reason: "the same garment twice",
                });
            }
            let dress = |g: GarmentType| g == GarmentType::Dress;
            if dress(a) || dress(b) {
                return Err(ReconError::Outfit {
                    first: a,
                    second: b,
                    reason: "a dress is worn alone",
                });
            }
            if a.is_bottom() == b.is_bottom() {
                return Err(ReconError::Outfit {
                    first: a,
                    second: b,
                    reason: "one upper garment and one bottom at most",
                });
            }
        }
    }
    Ok(())
}
