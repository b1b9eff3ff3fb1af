//! Stage `report`: the job's own quality signals without ground truth, each garment's mask IoU against
//! its parsing labels on every k-th frame, rendered with the body as occluder.

use super::super::pipeline::ReconError;
use super::super::report::mask_iou_per_frame;
use super::super::runner::{Stage, StageCx, StageInfo};
use super::pose::Posed;

pub struct Evaluate;

/// Per garment, (frame, mask IoU) on the evaluated frames.
pub type MaskIous = Vec<Vec<(usize, f64)>>;

impl StageInfo for Evaluate {
    fn name(&self) -> &'static str {
        "report"
    }
}

impl Stage for Evaluate {
    type Input<'i> = &'i Posed;
    type Output = MaskIous;
    const CHECKPOINT_VERSION: Option<u32> = None;

    fn run(&self, cx: &StageCx, posed: &&Posed) -> Result<MaskIous, ReconError> {
        let run = cx.run;
        mask_iou_per_frame(
            run.capture,
            &posed.sequence,
            &posed.bodies,
            &run.body.faces,
            run.options.preset.report_stride(),
            cx.cancel_token(),
        )
    }
}
