//! Stage `dynamics`: the registered garments' per-frame non-rigid deformation and the refined poses,
//! fitted to every frame's parsing masks and the keyframes' 2D curves (`recon::dynamics`).
//!
//! A motion that explains the frames' masks worse than the skinned meshes at the captured poses did is
//! dropped with a warning, as `register` drops a surface: the loop's gradients are a few frames' at a time.

use burn::prelude::Device;
use rayon::prelude::*;

use super::super::curves::stage::{observed_name, targets};
use super::super::dynamics::field::Motion;
use super::super::dynamics::{
    DynamicsError, GarmentInput, MotionWeights, Motions, Scene, evaluate, optimize,
};
use super::super::pipeline::ReconError;
use super::super::report::{GarmentView, frame_ious};
use super::super::runner::{Stage, StageCx, StageInfo};
use super::super::surface::views::{CaptureViews, body_targets, working_images};
use super::curves::IOU_SLACK;
use super::curves2d::Observed;
use super::pose::weight_sources;
use super::register::Registered;
use super::templates::Prepared;
use crate::garment::CurveName;

pub struct Dynamics;

/// The frames' motion: `None` when the preset runs no dynamics or the fit was dropped.
pub struct Moved {
    pub motions: Option<Motions>,
}

impl StageInfo for Dynamics {
    fn name(&self) -> &'static str {
        "dynamics"
    }
}

/// Frames between those the acceptance check scores: a sample of the video, not every frame.
const CHECK_STRIDE: usize = 3;

/// The distinct observed curve names of the outfit, and each garment loop's index among them.
fn curve_index(prepared: &Prepared, registered: &Registered) -> (Vec<CurveName>, Vec<Vec<Option<usize>>>) {
    let mut names: Vec<CurveName> = Vec::new();
    let loops = registered
        .templates
        .iter()
        .map(|t| {
            t.curves
                .iter()
                .map(|(name, _)| {
                    let observed = observed_name(t.garment_type, *name, &prepared.garments)?;
                    Some(names.iter().position(|n| *n == observed).unwrap_or_else(|| {
                        names.push(observed);
                        names.len() - 1
                    }))
                })
                .collect()
        })
        .collect();
    (names, loops)
}

impl Stage for Dynamics {
    type Input<'i> = (&'i Prepared, &'i Observed, &'i Registered);
    type Output = Moved;
    // 2: the codes are DCT coefficients; 3: on a sixth of the frequencies.
    const CHECKPOINT_VERSION: Option<u32> = Some(3);

    fn run(
        &self,
        cx: &StageCx,
        &(prepared, observed, registered): &Self::Input<'_>,
    ) -> Result<Moved, ReconError> {
        let (Some(options), Some(surface)) = (cx.run.options.dynamics(), cx.run.options.surface()) else {
            return Ok(Moved { motions: None });
        };
        let (capture, body) = (cx.run.capture, cx.run.body);
        let frames: Vec<usize> = (0..capture.frames.len()).collect();
        let views = CaptureViews::new(
            capture,
            body,
            &prepared.shaped,
            &frames,
            &registered.templates,
            &registered.weights,
            surface.working_side,
        );
        let sources = weight_sources(prepared, &registered.templates);
        let (names, loop_index) = curve_index(prepared, registered);
        let mut curves = vec![vec![Vec::new(); names.len()]; frames.len()];
        for fc in &observed.frames {
            for (i, name) in names.iter().enumerate() {
                if let (Some(row), Some(lines)) = (curves.get_mut(fc.frame), fc.get(*name)) {
                    row[i] = targets(lines).into_iter().map(|p| p.map(|c| c as f32)).collect();
                }
            }
        }
        let scene = Scene {
            views: &views,
            downscale: capture.image_size[0] as f32 / views_width(&views) as f32,
            body,
            shaped: &prepared.shaped,
            captured: capture.frames.iter().map(|f| (f.pose, f.trans)).collect(),
            garments: registered
                .templates
                .iter()
                .zip(&sources)
                .zip(&loop_index)
                .map(|((t, w), index)| GarmentInput {
                    mesh: &t.mesh,
                    weights: w,
                    loops: index
                        .iter()
                        .zip(&t.curves)
                        .map(|(i, (_, l))| (*i, l.clone()))
                        .collect(),
                })
                .collect(),
            curves,
            body_targets: body_targets(capture, &frames, &prepared.garments, surface.working_side),
            images: if options.photometric.weight > 0.0 {
                working_images(capture, &frames, surface.working_side)
            } else {
                Vec::new()
            },
        };
        let iterations = options.iterations.max(1) as f64;
        let device = Device::flex().autodiff();
        let motions = optimize(&scene, &options, &device, |it, loss| {
            cx.progress(0.9 * (it + 1) as f64 / iterations, &[("mask".to_string(), loss)]);
            !cx.is_cancelled()
        })
        .map_err(|e| match e {
            DynamicsError::Cancelled => ReconError::Cancelled,
            other => ReconError::Dynamics(other.to_string()),
        })?;
        Ok(Moved {
            motions: self.checked(cx, &scene, registered, motions),
        })
    }

    fn checkpoint_key(&self, cx: &StageCx, (prepared, _, registered): &Self::Input<'_>) -> serde_json::Value {
        serde_json::json!({
            "garments": prepared.garments,
            "options": format!("{:?}", cx.run.options.dynamics()),
            "surface": format!("{:?}", cx.run.options.surface()),
            "registered": meshes_digest(registered),
        })
    }
    /// The trained network, codes and corrections (a few hundred kilobytes), not the offsets they give:
    /// those are every vertex in every frame.
    fn encode(&self, out: &Moved) -> Option<serde_json::Value> {
        let weights = out.motions.as_ref().map(|m| (&m.weights, &m.history));
        serde_json::to_value(SavedMotion {
            kept: weights.is_some(),
            weights: weights.and_then(|(w, _)| w.clone()),
            history: weights.map(|(_, h)| h.clone()).unwrap_or_default(),
        })
        .ok()
    }
    fn decode(
        &self,
        cx: &StageCx,
        (_, _, registered): &Self::Input<'_>,
        saved: serde_json::Value,
    ) -> Option<Result<Moved, ReconError>> {
        let saved: SavedMotion = serde_json::from_value(saved).ok()?;
        if !saved.kept {
            return Some(Ok(Moved { motions: None }));
        }
        let weights = saved.weights?;
        let garments = registered.templates.len();
        let motion = Motion::from_weights(&weights, garments, &Device::flex())?;
        let meshes: Vec<&crate::geometry::Mesh> = registered.templates.iter().map(|t| &t.mesh).collect();
        let captured: Vec<_> = cx.run.capture.frames.iter().map(|f| (f.pose, f.trans)).collect();
        if captured.len() != weights.frames {
            return None;
        }
        let refine = cx.run.options.dynamics().is_some_and(|o| o.refine_pose);
        let mut motions = evaluate(&meshes, &captured, &motion, refine);
        motions.history = saved.history;
        motions.weights = Some(weights);
        Some(Ok(Moved {
            motions: Some(motions),
        }))
    }
}

/// The dynamics checkpoint: whether the motion was kept, and what it was computed from.
#[derive(serde::Serialize, serde::Deserialize)]
struct SavedMotion {
    kept: bool,
    weights: Option<MotionWeights>,
    history: Vec<f64>,
}

/// A digest of the registered meshes, so a checkpoint stands only for the meshes it was fitted to.
fn meshes_digest(registered: &Registered) -> String {
    use sha2::{Digest, Sha256};
    let mut hash = Sha256::new();
    for t in &registered.templates {
        for v in &t.mesh.vertices {
            for c in v {
                hash.update(c.to_le_bytes());
            }
        }
        for f in &t.mesh.faces {
            for i in f {
                hash.update(i.to_le_bytes());
            }
        }
    }
    hash.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn views_width(views: &CaptureViews) -> usize {
    use super::super::surface::consistency::Views;
    views.size().0.max(1)
}

impl Dynamics {
    /// The motion, unless the skinned meshes at the captured poses explain the sampled frames' masks
    /// better (mean IoU over garments, by more than the rasterization's noise).
    fn checked(
        &self,
        cx: &StageCx,
        scene: &Scene,
        registered: &Registered,
        motions: Motions,
    ) -> Option<Motions> {
        let unmoved = scene.unmoved();
        let (before, after) = (
            self.mean_iou(cx, scene, registered, &unmoved),
            self.mean_iou(cx, scene, registered, &motions),
        );
        if after + IOU_SLACK < before {
            cx.warn(format!(
                "the per-frame motion matched the parsing masks worse (IoU {after:.3} vs {before:.3}); keeping the \
                 skinned garments at the captured poses"
            ));
            return None;
        }
        Some(motions)
    }

    fn mean_iou(&self, cx: &StageCx, scene: &Scene, registered: &Registered, motions: &Motions) -> f64 {
        let capture = cx.run.capture;
        let frames: Vec<usize> = (0..capture.frames.len()).step_by(CHECK_STRIDE).collect();
        let per_frame: Vec<f64> = frames
            .par_iter()
            .filter_map(|&t| {
                let (posed, body) = scene.posed(motions, t);
                let views: Vec<GarmentView> = registered
                    .templates
                    .iter()
                    .zip(&posed)
                    .map(|(t, p)| (t.garment_type, t.mesh.faces.as_slice(), p.as_slice()))
                    .collect();
                let ious = frame_ious(capture, t, &views, &body, &scene.body.faces)?;
                Some(ious.iter().sum::<f64>() / ious.len().max(1) as f64)
            })
            .collect();
        per_frame.iter().sum::<f64>() / per_frame.len().max(1) as f64
    }
}
