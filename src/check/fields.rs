//! Where each checked number came from, by capture format: capture.json's field paths for a bundle,
//! smpl_rec.npz's and camera.npz's array names for REC-MV's layout.

use crate::capture::{CaptureFormat, Problem};

pub(crate) struct Fields {
    format: CaptureFormat,
}

impl Fields {
    pub fn of(format: CaptureFormat) -> Self {
        Fields { format }
    }

    fn bundle(&self) -> bool {
        self.format == CaptureFormat::Bundle
    }

    pub fn beta(&self, i: usize, message: String) -> Problem {
        if self.bundle() {
            Problem::field("capture.json", format!("body.betas[{i}]"), message)
        } else {
            Problem::field("smpl_rec.npz", format!("shape[{i}]"), message)
        }
    }

    /// `key` is fx, fy, cx or cy, which both formats name alike.
    pub fn camera(&self, key: &str, message: String) -> Problem {
        if self.bundle() {
            Problem::field("capture.json", format!("camera.{key}"), message)
        } else {
            Problem::field("camera.npz", key, message)
        }
    }

    /// The camera's pose: world_to_camera, or REC-MV's quat and T.
    pub fn extrinsics(&self, message: String) -> Problem {
        if self.bundle() {
            Problem::field("capture.json", "camera.world_to_camera", message)
        } else {
            Problem::field("camera.npz", "quat, T", message)
        }
    }

    pub fn pose(&self, frame: usize, k: usize, message: String) -> Problem {
        if self.bundle() {
            Problem::field("capture.json", format!("frames[{frame}].pose[{k}]"), message)
        } else {
            Problem::field("smpl_rec.npz", format!("poses[{frame}][{k}]"), message)
        }
    }

    /// Every frame's pose at once.
    pub fn poses(&self, message: String) -> Problem {
        if self.bundle() {
            Problem::field("capture.json", "frames[*].pose", message)
        } else {
            Problem::field("smpl_rec.npz", "poses", message)
        }
    }

    pub fn trans(&self, frame: usize, message: String) -> Problem {
        if self.bundle() {
            Problem::field("capture.json", format!("frames[{frame}].trans"), message)
        } else {
            Problem::field("smpl_rec.npz", format!("trans[{frame}]"), message)
        }
    }
}
