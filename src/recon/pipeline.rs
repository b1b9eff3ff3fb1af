//! The pipeline's one entry point: a capture, options, a progress sink, a cancel token and a checkpoint
//! store in; one open mesh per garment over all frames out, with the job's quality report.
//!
//! Stages today: `templates` (subject's shaped body, skinning field, one template per garment),
//! `curves2d` (visible feature curves of the keyframes), `curves` (3D curves fitted to them, the
//! templates aligned to the curves, and the job's mask check on each curve) and `pose` (each garment
//! skinned to every frame's SMPL parameters). Surface and registration stages slot in between.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::curves::Curve3d;
use super::curves::fit::FitOptions;
pub use super::curves::stage::CurveTrack;
use super::curves::stage::{
    Aligned, CurveContext, CurveFit, FrameCurves, align_templates, curve_tracks, curves_from_templates,
    fit_curves, solve_warnings,
};
use super::curves2d::{ExtractOptions, frame_curves, project_joints, template_prior};
use super::progress::{CancelToken, CheckpointStore, ProgressEvent, ProgressSink};
use super::report::{Report, StageTiming, mask_iou_per_frame};
use crate::body::{BodyModel, NUM_JOINTS, SkinningField, skinning};
use crate::capture::{BodyModelId, Capture};
use crate::export::{GarmentTrack, Sequence};
use crate::garment::{GarmentType, Skin, Template, TemplateError, make_template};

/// Named trade-offs between time and accuracy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    Preview,
    #[default]
    Standard,
    High,
}

impl Preset {
    /// Cells on the long side of the skinning grid.
    pub fn skinning_resolution(self) -> usize {
        match self {
            Preset::Preview => 48,
            Preset::Standard => skinning::DEFAULT_RESOLUTION,
            Preset::High => 96,
        }
    }
    /// Keyframes the curve stages fit to.
    pub fn curve_keyframes(self) -> usize {
        match self {
            Preset::Preview => 10,
            Preset::Standard => 20,
            Preset::High => 40,
        }
    }
    pub fn curve_fit(self) -> FitOptions {
        let (rigid_steps, nonrigid_steps) = match self {
            Preset::Preview => (60, 80),
            Preset::Standard => (150, 200),
            Preset::High => (300, 400),
        };
        FitOptions {
            rigid_steps,
            nonrigid_steps,
            ..FitOptions::default()
        }
    }
    /// Evaluate mask IoU on every k-th frame.
    pub fn report_stride(self) -> usize {
        match self {
            Preset::Preview => 10,
            Preset::Standard => 3,
            Preset::High => 1,
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "preview" => Ok(Preset::Preview),
            "standard" => Ok(Preset::Standard),
            "high" => Ok(Preset::High),
            _ => Err(format!(
                "unknown preset {s:?}; known presets: preview, standard, high"
            )),
        }
    }
}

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
    #[error("cancelled")]
    Cancelled,
}

/// What a run produces.
#[derive(Debug, Clone)]
pub struct ReconResult {
    pub sequence: Sequence,
    /// The garments' canonical meshes (aligned templates when the curve stages ran).
    pub templates: Vec<Template>,
    /// The fitted canonical feature curves (empty when no curves were observed).
    pub curves: Vec<Curve3d>,
    pub curve_tracks: Vec<CurveTrack>,
    pub report: Report,
}

/// Garments (with their skinning weights) and the body skinned to one frame's SMPL parameters.
fn pose_frame(
    body: &BodyModel,
    shaped: &crate::body::ShapedBody,
    templates: &[Template],
    weights: &[Vec<[f32; NUM_JOINTS]>],
    frame: &crate::capture::Frame,
) -> (Vec<Positions>, Positions) {
    let (_, skin, _) = body.joint_transforms(&shaped.joints, &frame.pose, frame.trans);
    let garments = templates
        .iter()
        .zip(weights)
        .map(|(t, w)| skin.apply_all(&t.mesh.vertices, w))
        .collect();
    (garments, skin.apply_all(&shaped.vertices, &body.weights))
}

/// Mask IoU of canonical garments skinned with the body, on a set of frames: the job's own measure of
/// whether a stage made a garment explain the parsing maps better.
struct MaskCheck<'a> {
    capture: &'a Capture,
    body: &'a BodyModel,
    shaped: &'a crate::body::ShapedBody,
    /// Skinning weights per garment vertex, the templates' (alignment keeps the topology).
    weights: &'a [Vec<[f32; NUM_JOINTS]>],
    skin: &'a Skin,
    frames: &'a [usize],
}

impl MaskCheck<'_> {
    /// Mean IoU per garment over the check's frames.
    fn ious(&self, templates: &[Template]) -> Vec<f64> {
        let per_frame: Vec<Vec<f64>> = self
            .frames
            .par_iter()
            .filter_map(|&fi| {
                let f = self.capture.frames.get(fi)?;
                let (posed, body_vertices) = pose_frame(self.body, self.shaped, templates, self.weights, f);
                let views: Vec<super::report::GarmentView> = templates
                    .iter()
                    .zip(&posed)
                    .map(|(t, p)| (t.garment_type, t.mesh.faces.as_slice(), p.as_slice()))
                    .collect();
                super::report::frame_ious(self.capture, fi, &views, &body_vertices, &self.body.faces)
            })
            .collect();
        (0..templates.len())
            .map(|g| per_frame.iter().map(|v| v[g]).sum::<f64>() / per_frame.len().max(1) as f64)
            .collect()
    }
}

/// An IoU change smaller than this is noise of the rasterization, not evidence.
const IOU_SLACK: f64 = 0.005;

/// The job's own check on the alignment: per garment, fitted curves are held where the template had
/// them, one at a time, while holding one explains the parsing masks better (a wrong 2D curve must
/// not make a garment worse, and one bad hem must not cost the good neckline); a garment that still
/// matches its masks worse than its template did keeps the template.
fn select_curves(check: &MaskCheck, templates: &[Template], fit: &mut CurveFit, progress: &dyn ProgressSink) {
    // The fit starts from these, in the same order, so curve i's template loop is originals[i].
    let originals = curves_from_templates(templates);
    // Loops with no curve among the handles stay exactly where the template has them.
    let fitted = |fit: &CurveFit, g: GarmentType, without: usize| -> Vec<Curve3d> {
        (0..fit.curves.len())
            .filter(|&i| fit.curves[i].garment == g && !fit.per_curve[i].held && i != without)
            .map(|i| fit.curves[i].clone())
            .collect()
    };
    let before = check.ious(templates);
    let mut iou = check.ious(&fit.templates);
    for (g, template) in templates.iter().enumerate() {
        let mine: Vec<usize> = (0..fit.curves.len())
            .filter(|&i| fit.curves[i].garment == template.garment_type)
            .collect();
        loop {
            let mut best: Option<(usize, f64, Aligned)> = None;
            for &i in mine.iter().filter(|&&i| !fit.per_curve[i].held) {
                let Aligned {
                    template: moved,
                    solve,
                } = align_templates(
                    std::slice::from_ref(template),
                    &fitted(fit, template.garment_type, i),
                    check.skin,
                    check.shaped.pelvis(),
                )
                .swap_remove(0);
                let mut trial = fit.templates.clone();
                trial[g] = moved;
                let v = check.ious(&trial)[g];
                if v > iou[g] + IOU_SLACK && best.as_ref().is_none_or(|b| v > b.1) {
                    let template = trial.swap_remove(g);
                    best = Some((i, v, Aligned { template, solve }));
                }
            }
            let Some((i, v, aligned)) = best else { break };
            progress.report(ProgressEvent::Warning {
                message: format!(
                    "{} {}: held at the template's outline (mask IoU {:.3} -> {v:.3} without it)",
                    template.garment_type, fit.curves[i].name, iou[g]
                ),
            });
            fit.curves[i] = originals[i].clone();
            fit.per_curve[i].held = true;
            fit.templates[g] = aligned.template;
            fit.solves[g] = aligned.solve;
            iou[g] = v;
        }
        if iou[g] + IOU_SLACK < before[g] {
            progress.report(ProgressEvent::Warning {
                message: format!(
                    "{}: the curve-aligned mesh matched the parsing masks worse (IoU {:.3} vs {:.3}); \
                     keeping the template",
                    template.garment_type, iou[g], before[g]
                ),
            });
            fit.templates[g] = template.clone();
            fit.solves[g] = None;
            for &i in &mine {
                fit.curves[i] = originals[i].clone();
                fit.per_curve[i].held = true;
            }
        }
    }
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

/// Which code wrote a checkpoint: a stage restores only its own version's work, so a re-run after an
/// upgrade (or into an old output folder) fits again. Bump the suffix when a stage's output changes.
const WRITTEN_BY: &str = concat!(env!("CARGO_PKG_VERSION"), "/stages-5");

#[derive(Serialize, Deserialize)]
struct SavedTemplate {
    vertices: Vec<[f32; 3]>,
    faces: Vec<[u32; 3]>,
    curves: Vec<(crate::garment::CurveName, Vec<u32>)>,
}

impl SavedTemplate {
    fn of(t: &Template) -> Self {
        SavedTemplate {
            vertices: t.mesh.vertices.clone(),
            faces: t.mesh.faces.clone(),
            curves: t.curves.clone(),
        }
    }
}

/// The curve stage's output, so a re-run after a crash skips the fit.
#[derive(Serialize, Deserialize)]
struct CurvesCheckpoint {
    #[serde(default)]
    written_by: String,
    garments: Vec<GarmentType>,
    betas: [f32; 10],
    preset: Preset,
    templates: Vec<SavedTemplate>,
    curves: Vec<Curve3d>,
    reports: Vec<super::curves::stage::CurveReport>,
    solves: Vec<Option<crate::geometry::laplacian::Solve>>,
}

/// Positions of one mesh in one frame.
type Positions = Vec<[f32; 3]>;

#[derive(Serialize, Deserialize)]
struct TemplatesCheckpoint {
    #[serde(default)]
    written_by: String,
    garments: Vec<GarmentType>,
    betas: [f32; 10],
    meshes: Vec<SavedTemplate>,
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
    let garments = if options.garments.is_empty() {
        capture.garments.clone()
    } else {
        options.garments.clone()
    };
    check_outfit(&garments)?;
    if capture.body.model != BodyModelId::OpenBodyV1 && body.name.contains("embedded") {
        progress.report(ProgressEvent::Warning {
            message: format!(
                "the capture's SMPL parameters are for {} but the server uses the embedded open body; \
                 betas and joint positions differ between the two models",
                capture.body.model
            ),
        });
    }
    let mut timings = Vec::new();
    let stage = |name: &str| {
        progress.report(ProgressEvent::StageStarted {
            stage: name.to_string(),
        });
        (name.to_string(), Instant::now())
    };
    let finish = |(name, t0): (String, Instant), timings: &mut Vec<StageTiming>| {
        let seconds = t0.elapsed().as_secs_f64();
        progress.report(ProgressEvent::StageFinished {
            stage: name.clone(),
            seconds,
        });
        timings.push(StageTiming { stage: name, seconds });
    };

    // Stage 1: templates on the subject's body.
    let s = stage("templates");
    let shaped = body.shaped(&capture.body.betas)?;
    let field = SkinningField::build(
        &shaped.vertices,
        &body.weights,
        options.preset.skinning_resolution(),
        skinning::DEFAULT_MARGIN,
    );
    if cancel.is_cancelled() {
        return Err(ReconError::Cancelled);
    }
    let restored = checkpoints
        .load("templates")
        .and_then(|b| serde_json::from_slice::<TemplatesCheckpoint>(&b).ok())
        .filter(|c| c.written_by == WRITTEN_BY && c.garments == garments && c.betas == capture.body.betas);
    let templates: Vec<Template> = match restored {
        Some(c) => garments
            .iter()
            .zip(c.meshes)
            .map(|(&g, t)| Template {
                garment_type: g,
                mesh: crate::geometry::Mesh::new(t.vertices, t.faces),
                curves: t.curves,
            })
            .collect(),
        None => {
            let mut out = Vec::new();
            for (i, &g) in garments.iter().enumerate() {
                out.push(make_template(body, &shaped, g)?);
                progress.report(ProgressEvent::Progress {
                    stage: "templates".into(),
                    fraction: (i + 1) as f64 / garments.len() as f64,
                    losses: vec![],
                });
                if cancel.is_cancelled() {
                    return Err(ReconError::Cancelled);
                }
            }
            let ckpt = TemplatesCheckpoint {
                written_by: WRITTEN_BY.into(),
                garments: garments.clone(),
                betas: capture.body.betas,
                meshes: out.iter().map(SavedTemplate::of).collect(),
            };
            if let Ok(bytes) = serde_json::to_vec(&ckpt)
                && let Err(e) = checkpoints.save("templates", &bytes)
            {
                progress.report(ProgressEvent::Warning {
                    message: format!("could not save a checkpoint: {e}"),
                });
            }
            out
        }
    };
    finish(s, &mut timings);

    // Alignment moves vertices, not what they hang from: every stage poses garments with these.
    let pelvis = shaped.pelvis();
    let weights: Vec<Vec<[f32; NUM_JOINTS]>> = templates
        .iter()
        .map(|t| crate::garment::garment_weights(t, &field, pelvis))
        .collect();

    // Stages 2-3: 2D visible curves on keyframes, then 3D curves fitted to them and the templates aligned.
    let s = stage("curves2d");
    // The baseline looks for no curves.
    let keyframes = if options.template_only {
        Vec::new()
    } else {
        keyframe_indices(capture.frames.len(), options.preset.curve_keyframes())
    };
    let observed: Vec<FrameCurves> = keyframes
        .par_iter()
        .map(|&i| {
            let frame = &capture.frames[i];
            let joints = project_joints(body, &shaped, &capture.camera, frame);
            let prior = template_prior(&templates, &weights, body, &shaped, &capture.camera, frame);
            let mut fc = frame_curves(
                frame,
                capture.scheme,
                &garments,
                &joints,
                &prior,
                &ExtractOptions::default(),
            );
            fc.frame = i;
            fc
        })
        .collect();
    let pieces: usize = observed
        .iter()
        .map(|f| f.curves.iter().map(|(_, p)| p.len()).sum::<usize>())
        .sum();
    progress.report(ProgressEvent::Progress {
        stage: "curves2d".into(),
        fraction: 1.0,
        losses: vec![("visible_pieces".into(), pieces as f64)],
    });
    finish(s, &mut timings);
    if cancel.is_cancelled() {
        return Err(ReconError::Cancelled);
    }
    let (templates, curves, curve_reports, solves) = if options.template_only {
        (templates, Vec::new(), Vec::new(), Vec::new())
    } else if pieces == 0 {
        progress.report(ProgressEvent::Warning {
            message:
                "no feature curves were found in the parsing maps; the garments keep their template outlines"
                    .into(),
        });
        (templates, Vec::new(), Vec::new(), Vec::new())
    } else {
        let s = stage("curves");
        let skin = Skin::new(&shaped.vertices, &body.faces);
        let ctx = CurveContext {
            body,
            shaped: &shaped,
            field: &field,
            skin: &skin,
            camera: &capture.camera,
            image_size: capture.image_size,
            poses: capture.frames.iter().map(|f| (f.pose, f.trans)).collect(),
        };
        let report = |fraction: f64, losses: &[(String, f64)]| {
            progress.report(ProgressEvent::Progress {
                stage: "curves".into(),
                fraction,
                losses: losses.to_vec(),
            })
        };
        let restored = checkpoints
            .load("curves")
            .and_then(|b| serde_json::from_slice::<CurvesCheckpoint>(&b).ok())
            .filter(|c| {
                c.written_by == WRITTEN_BY
                    && c.garments == garments
                    && c.betas == capture.body.betas
                    && c.preset == options.preset
            });
        let (aligned, curves, reports, solves) = match restored {
            Some(c) => (
                garments
                    .iter()
                    .zip(c.templates)
                    .map(|(&g, t)| Template {
                        garment_type: g,
                        mesh: crate::geometry::Mesh::new(t.vertices, t.faces),
                        curves: t.curves,
                    })
                    .collect::<Vec<_>>(),
                c.curves,
                c.reports,
                c.solves,
            ),
            None => {
                let fit = fit_curves(
                    &ctx,
                    &templates,
                    &observed,
                    &options.preset.curve_fit(),
                    &report,
                    &|| cancel.is_cancelled(),
                );
                if cancel.is_cancelled() {
                    return Err(ReconError::Cancelled);
                }
                let mut fit = fit;
                select_curves(
                    &MaskCheck {
                        capture,
                        body,
                        shaped: &shaped,
                        weights: &weights,
                        skin: &skin,
                        frames: &keyframes,
                    },
                    &templates,
                    &mut fit,
                    progress,
                );
                let ckpt = CurvesCheckpoint {
                    written_by: WRITTEN_BY.into(),
                    garments: garments.clone(),
                    betas: capture.body.betas,
                    preset: options.preset,
                    templates: fit.templates.iter().map(SavedTemplate::of).collect(),
                    curves: fit.curves.clone(),
                    reports: fit.per_curve.clone(),
                    solves: fit.solves.clone(),
                };
                if let Ok(bytes) = serde_json::to_vec(&ckpt)
                    && let Err(e) = checkpoints.save("curves", &bytes)
                {
                    progress.report(ProgressEvent::Warning {
                        message: format!("could not save a checkpoint: {e}"),
                    });
                }
                (fit.templates, fit.curves, fit.per_curve, fit.solves)
            }
        };
        for message in solve_warnings(&aligned, &solves) {
            progress.report(ProgressEvent::Warning { message });
        }
        finish(s, &mut timings);
        (aligned, curves, reports, solves)
    };

    // Stage 4: pose every template in every frame.
    let s = stage("pose");
    let frames = capture.frames.len();
    let mut per_frame: Vec<Vec<Vec<[f32; 3]>>> = Vec::with_capacity(frames);
    let mut bodies = Vec::with_capacity(frames);
    let chunk = 16;
    for start in (0..frames).step_by(chunk) {
        if cancel.is_cancelled() {
            return Err(ReconError::Cancelled);
        }
        let end = (start + chunk).min(frames);
        let posed: Vec<(Vec<Positions>, Positions)> = capture.frames[start..end]
            .par_iter()
            .map(|f| pose_frame(body, &shaped, &templates, &weights, f))
            .collect();
        for (g, b) in posed {
            per_frame.push(g);
            bodies.push(b);
        }
        progress.report(ProgressEvent::Progress {
            stage: "pose".into(),
            fraction: end as f64 / frames as f64,
            losses: vec![],
        });
    }
    let curve_tracks = curve_tracks(&curves, &templates, &per_frame);
    let tracks: Vec<GarmentTrack> = templates
        .iter()
        .enumerate()
        .map(|(gi, t)| GarmentTrack {
            name: t.garment_type.as_str().to_string(),
            garment_type: t.garment_type,
            faces: t.mesh.faces.clone(),
            canonical: t.mesh.vertices.clone(),
            frames: per_frame.iter().map(|f| f[gi].clone()).collect(),
        })
        .collect();
    finish(s, &mut timings);

    // Stage 3: the job's own quality signals.
    let s = stage("report");
    let sequence = Sequence {
        fps: capture.fps,
        garments: tracks,
    };
    let iou = mask_iou_per_frame(
        capture,
        &sequence,
        &bodies,
        &body.faces,
        options.preset.report_stride(),
        cancel,
    )?;
    finish(s, &mut timings);
    let report = Report::new(capture, &sequence, options, iou, timings, curve_reports, solves);
    Ok(ReconResult {
        sequence,
        templates,
        curves,
        curve_tracks,
        report,
    })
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
