//! Stage `curves2d`: the visible pieces of every garment's feature curves in each keyframe, found in the
//! parsing maps with the projected joints and the posed templates as the prior.

use rayon::prelude::*;

use super::super::curves::stage::FrameCurves;
use super::super::curves2d::{ExtractOptions, frame_curves, project_joints, template_prior};
use super::super::pipeline::{ReconError, keyframe_indices};
use super::super::runner::{Stage, StageCx, StageInfo};
use super::templates::Prepared;

pub struct Curves2d;

/// The keyframes and what was seen of the curves in each.
pub struct Observed {
    pub keyframes: Vec<usize>,
    pub frames: Vec<FrameCurves>,
    /// Visible pieces over all keyframes and curves.
    pub pieces: usize,
}

impl StageInfo for Curves2d {
    fn name(&self) -> &'static str {
        "curves2d"
    }
}

impl Stage for Curves2d {
    type Input<'i> = &'i Prepared;
    type Output = Observed;
    const CHECKPOINT_VERSION: Option<u32> = None;

    fn run(&self, cx: &StageCx, prepared: &&Prepared) -> Result<Observed, ReconError> {
        let run = cx.run;
        let (capture, body) = (run.capture, run.body);
        // The baseline looks for no curves.
        let keyframes = if run.options.template_only {
            Vec::new()
        } else {
            keyframe_indices(capture.frames.len(), run.options.preset.curve_keyframes())
        };
        let frames: Vec<FrameCurves> = keyframes
            .par_iter()
            .map(|&i| {
                let frame = &capture.frames[i];
                let joints = project_joints(body, &prepared.shaped, &capture.camera, frame);
                let prior = template_prior(
                    &prepared.templates,
                    &prepared.weights,
                    body,
                    &prepared.shaped,
                    &capture.camera,
                    frame,
                );
                let mut fc = frame_curves(
                    frame,
                    capture.scheme,
                    &prepared.garments,
                    &joints,
                    &prior,
                    &ExtractOptions::default(),
                );
                fc.frame = i;
                fc
            })
            .collect();
        let pieces = frames
            .iter()
            .map(|f| f.curves.iter().map(|(_, p)| p.len()).sum::<usize>())
            .sum();
        cx.progress(1.0, &[("visible_pieces".into(), pieces as f64)]);
        Ok(Observed {
            keyframes,
            frames,
            pieces,
        })
    }
}
