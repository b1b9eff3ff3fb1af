//! Mask sources for evaluation from a capture: each frame's camera projection, the garments' parsing
//! labels and the posed body as occluder, so `metrics::eval` can score mask IoU as the report does.

use crate::body::{BodyModel, ShapedBody};
use crate::capture::Capture;
use crate::geometry::Mesh;
use crate::metrics::MaskSource;

/// A capture seen as masks: garments are named by their type, as the pipeline names them.
pub struct CaptureMasks<'a> {
    pub capture: &'a Capture,
    pub body: &'a BodyModel,
    pub shaped: ShapedBody,
}

impl<'a> CaptureMasks<'a> {
    pub fn new(capture: &'a Capture, body: &'a BodyModel) -> Result<Self, crate::body::BodyError> {
        let shaped = body.shaped(&capture.body.betas)?;
        Ok(Self {
            capture,
            body,
            shaped,
        })
    }
}

impl MaskSource for CaptureMasks<'_> {
    fn image_size(&self, _frame: usize) -> (usize, usize) {
        (
            self.capture.image_size[0] as usize,
            self.capture.image_size[1] as usize,
        )
    }

    fn project(&self, _frame: usize, point: [f32; 3]) -> [f32; 3] {
        self.capture.camera.screen(point)
    }

    fn label_mask(&self, frame: usize, garment: &str) -> Option<Vec<bool>> {
        super::report::garment_mask(self.capture, frame, garment.parse().ok()?)
    }

    fn occluders(&self, frame: usize) -> Vec<Mesh> {
        let Some(f) = self.capture.frames.get(frame) else {
            return Vec::new();
        };
        let posed = self.body.pose(&self.shaped, &f.pose, f.trans);
        vec![Mesh::new(posed.vertices, self.body.faces.clone())]
    }
}
