//! The capture check: are a capture's numbers plausible, and does its posed body agree with the video?
//! Refuses what cannot be right (with the file, field and likely cause) and draws what looks wrong.

mod agreement;
mod fields;
mod ranges;
mod sheet;

use std::fmt;

use serde::Serialize;

use crate::body::{BodyError, BodyModel};
use crate::camera::Camera;
use crate::capture::{Capture, Problem};
use crate::render::RenderError;

pub use agreement::FrameAgreement;
pub use ranges::{
    MAX_ABS_BETA, MAX_AXIS_ANGLE, MAX_FOCAL_ASPECT, MAX_FOV_DEG, MIN_FOV_DEG, PRINCIPAL_POINT_SLACK,
    number_problems,
};
pub use sheet::{SheetOptions, contact_sheet, png_bytes, save_png, sheet_frames};

use agreement::View;
use fields::Fields;

/// A frame disagrees when its body-to-person IoU is under this. The person's mask holds clothes and hair
/// over the body, so a correct fit is not 1: correct synthetic captures (8 frames of 128 px, three outfits,
/// tests/check/agreement.rs) measure 0.70-0.86 per frame, the dress the lowest; the mistakes the diagnosis
/// names measure 0.32-0.52 (poses of another video) and 0.41-0.42 (upside down). 0.6 sits between.
pub const MIN_FRAME_IOU: f64 = 0.6;
/// A capture is refused when more than this share of its frames disagree.
pub const MAX_DISAGREEING_SHARE: f64 = 0.5;
/// Frames the diagnosis re-renders under each alternative reading (evenly spaced).
const DIAGNOSIS_FRAMES: usize = 12;
/// An alternative reading explains the disagreement when its mean IoU reaches this.
const EXPLAINS_IOU: f64 = MIN_FRAME_IOU;
/// Problems of one kind listed before the rest are counted in one line.
const MAX_LISTED: usize = 20;

/// What a check measures against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckOptions {
    pub min_frame_iou: f64,
    pub max_disagreeing_share: f64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions {
            min_frame_iou: MIN_FRAME_IOU,
            max_disagreeing_share: MAX_DISAGREEING_SHARE,
        }
    }
}

/// The body's agreement with the video over all frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BodyAgreement {
    /// The IoU under which a frame disagrees.
    pub min_frame_iou: f64,
    pub mean_iou: f64,
    pub frames: Vec<FrameAgreement>,
    /// Frames whose IoU is under `min_frame_iou`, in order.
    pub disagreeing_frames: Vec<usize>,
    /// What is likely wrong, when most frames disagree.
    pub diagnosis: Option<Diagnosis>,
}

/// The likely cause of a capture whose body disagrees with the video in most frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Diagnosis {
    /// The body is behind the camera, or fits once y and z are negated: the extrinsics are in OpenGL's
    /// (Blender's, pytorch3d's NDC) convention of y up and z backward where OpenCV's is expected.
    FlippedCameraConvention {
        frames_behind_camera: usize,
        mean_iou_if_flipped: f64,
    },
    /// The body fits once turned upside down about its pelvis: a y-up root orientation in a y-down camera.
    UpsideDown { mean_iou_if_flipped: f64 },
    /// No reading of the camera makes the body fit: the poses (or shape, or translations) belong to
    /// another person or another video, or are in the wrong frame order.
    OtherPoses { mean_iou: f64 },
}

impl Diagnosis {
    pub fn kind(&self) -> &'static str {
        match self {
            Diagnosis::FlippedCameraConvention { .. } => "flipped_camera_convention",
            Diagnosis::UpsideDown { .. } => "upside_down",
            Diagnosis::OtherPoses { .. } => "other_poses",
        }
    }
}

impl fmt::Display for Diagnosis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Diagnosis::FlippedCameraConvention {
                frames_behind_camera,
                mean_iou_if_flipped,
            } => write!(
                f,
                "likely a flipped camera convention: the body is behind the camera in {frames_behind_camera} \
                 frames, and with y and z negated (OpenGL's y up, z backward read as OpenCV's y down, z forward) \
                 it fits with mean IoU {mean_iou_if_flipped:.2}; convert world_to_camera to OpenCV axes"
            ),
            Diagnosis::UpsideDown { mean_iou_if_flipped } => write!(
                f,
                "likely a y-down/y-up mix-up: the body is upside down, and turned a half turn about the \
                 camera's x axis it fits with mean IoU {mean_iou_if_flipped:.2}; the root orientation \
                 (pose[0..3]) or the camera assumes y up where OpenCV's y is down"
            ),
            Diagnosis::OtherPoses { mean_iou } => write!(
                f,
                "likely poses of another person or another video (mean IoU {mean_iou:.2}, and no reading of \
                 the camera fits better): check that the SMPL parameters were estimated on these frames, in \
                 this order"
            ),
        }
    }
}

/// Everything the check found. `refused()` says whether the service would take the capture.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckReport {
    /// Implausible numbers and frames, and the diagnosis when most frames disagree, each naming a field.
    pub problems: Vec<Problem>,
    /// `None` when the numbers are too far out to pose a body with.
    pub body_agreement: Option<BodyAgreement>,
}

impl CheckReport {
    pub fn refused(&self) -> bool {
        !self.problems.is_empty()
    }

    /// The problems as lines of text under one heading.
    pub fn describe(&self) -> String {
        let mut out = format!(
            "the capture is implausible ({} problem{}):",
            self.problems.len(),
            if self.problems.len() == 1 { "" } else { "s" }
        );
        for p in &self.problems {
            out.push_str("\n  ");
            out.push_str(&p.to_string());
        }
        out
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// The capture cannot be right; the report says where and why.
    #[error("{}", .0.describe())]
    Refused(Box<CheckReport>),
    #[error(transparent)]
    Body(#[from] BodyError),
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error("the contact sheet: {0}")]
    Png(#[from] image::ImageError),
}

/// Checks `capture` against `body`: numbers in range, every frame's body in front of the camera and in
/// the image, and the body's agreement with the person's mask. Frames run in parallel on the caller's
/// rayon pool. Refused captures are `Err(CheckError::Refused)`; the report of an accepted one still
/// names the frames that disagree.
pub fn check(capture: &Capture, body: &BodyModel, options: &CheckOptions) -> Result<CheckReport, CheckError> {
    let report = measure(capture, body, options)?;
    if report.refused() {
        Err(CheckError::Refused(Box::new(report)))
    } else {
        Ok(report)
    }
}

/// `check` without the verdict: the report, refused or not (for the command line's summary).
pub fn measure(
    capture: &Capture,
    body: &BodyModel,
    options: &CheckOptions,
) -> Result<CheckReport, CheckError> {
    let names = Fields::of(capture.format);
    let problems = ranges::number_problems(capture);
    if !problems.is_empty() {
        return Ok(CheckReport {
            problems: cap_listed(problems),
            body_agreement: None,
        });
    }
    let shaped = body.shaped(&capture.body.betas)?;
    let all: Vec<usize> = (0..capture.frames.len()).collect();
    let measured = agreement::frames(body, &shaped, capture, &capture.camera, &all, View::AsGiven)?;
    let [w, h] = capture.image_size.map(|s| s as f32);
    let mut problems = Vec::new();
    let mut behind = 0usize;
    for (a, p) in &measured {
        if p.pelvis_depth <= 0.0 {
            behind += 1;
            problems.push(names.trans(
                a.frame,
                format!(
                    "the posed body is behind the camera (pelvis at depth {:.2} m; {:.0}% of the body in front)",
                    p.pelvis_depth,
                    100.0 * p.in_front
                ),
            ));
        } else if let Some(b) = p.bounds
            && (b[2] < -0.5 || b[0] > w - 0.5 || b[3] < -0.5 || b[1] > h - 0.5)
        {
            problems.push(names.trans(
                a.frame,
                format!(
                    "the posed body projects entirely outside the {w}x{h} image (u {:.0}..{:.0}, v {:.0}..{:.0} px)",
                    b[0], b[2], b[1], b[3]
                ),
            ));
        }
    }
    let mut problems = cap_listed(problems);
    let frames: Vec<FrameAgreement> = measured.into_iter().map(|(a, _)| a).collect();
    let disagreeing: Vec<usize> = frames
        .iter()
        .filter(|a| a.iou < options.min_frame_iou)
        .map(|a| a.frame)
        .collect();
    let mean_iou = frames.iter().map(|a| a.iou).sum::<f64>() / frames.len().max(1) as f64;
    let most =
        !frames.is_empty() && disagreeing.len() as f64 > options.max_disagreeing_share * frames.len() as f64;
    let diagnosis = if most {
        Some(diagnose(capture, body, &shaped, behind, mean_iou)?)
    } else {
        None
    };
    if let Some(d) = &diagnosis {
        let message = format!(
            "the posed body disagrees with the person's mask (IoU under {}) in {} of {} frames; {d}",
            options.min_frame_iou,
            disagreeing.len(),
            frames.len()
        );
        let problem = match d {
            Diagnosis::FlippedCameraConvention { .. } => names.extrinsics(message),
            Diagnosis::UpsideDown { .. } | Diagnosis::OtherPoses { .. } => names.poses(message),
        };
        // The likely cause first: it explains the per-frame problems that follow.
        problems.insert(0, problem);
    }
    Ok(CheckReport {
        problems,
        body_agreement: Some(BodyAgreement {
            min_frame_iou: options.min_frame_iou,
            mean_iou,
            frames,
            disagreeing_frames: disagreeing,
            diagnosis,
        }),
    })
}

/// Tries each alternative reading on a few frames and names the one that makes the body fit.
fn diagnose(
    capture: &Capture,
    body: &BodyModel,
    shaped: &crate::body::ShapedBody,
    behind: usize,
    mean_iou: f64,
) -> Result<Diagnosis, CheckError> {
    let n = capture.frames.len();
    let k = n.min(DIAGNOSIS_FRAMES);
    let sample: Vec<usize> = (0..k).map(|i| i * n / k).collect();
    let mean = |view: View, camera: &Camera| -> Result<f64, CheckError> {
        let m = agreement::frames(body, shaped, capture, camera, &sample, view)?;
        Ok(m.iter().map(|(a, _)| a.iou).sum::<f64>() / m.len().max(1) as f64)
    };
    let flipped = mean(View::OpenGlCamera, &capture.camera)?;
    if behind * 2 > n || flipped >= EXPLAINS_IOU {
        return Ok(Diagnosis::FlippedCameraConvention {
            frames_behind_camera: behind,
            mean_iou_if_flipped: flipped,
        });
    }
    let upside_down = mean(View::UpsideDown, &capture.camera)?;
    if upside_down >= EXPLAINS_IOU {
        return Ok(Diagnosis::UpsideDown {
            mean_iou_if_flipped: upside_down,
        });
    }
    Ok(Diagnosis::OtherPoses { mean_iou })
}

/// Keeps the first `MAX_LISTED` problems of each kind (file and field without its indices) and counts
/// the rest in one problem per kind, so 300 frames in degrees do not make a 7,200-line answer.
fn cap_listed(problems: Vec<Problem>) -> Vec<Problem> {
    let kind = |p: &Problem| -> (String, String) {
        let field = p.field.as_deref().unwrap_or("");
        (
            p.file.clone(),
            field.chars().filter(|c| !c.is_ascii_digit()).collect(),
        )
    };
    let mut counts: Vec<((String, String), usize)> = Vec::new();
    let mut out = Vec::new();
    for p in problems {
        let k = kind(&p);
        let i = match counts.iter().position(|(s, _)| *s == k) {
            Some(i) => i,
            None => {
                counts.push((k, 0));
                counts.len() - 1
            }
        };
        counts[i].1 += 1;
        if counts[i].1 <= MAX_LISTED {
            out.push(p);
        }
    }
    for ((file, field), n) in counts {
        if n > MAX_LISTED {
            out.push(Problem::field(
                &file,
                field,
                format!("and {} more like the above", n - MAX_LISTED),
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_lists_are_capped_per_kind() {
        let mut problems: Vec<Problem> = (0..30)
            .map(|i| Problem::field("capture.json", format!("frames[{i}].pose[3]"), "x"))
            .collect();
        problems.push(Problem::field("capture.json", "body.betas[1]", "y"));
        let out = cap_listed(problems);
        assert_eq!(out.len(), MAX_LISTED + 2);
        assert_eq!(out[MAX_LISTED].field.as_deref(), Some("body.betas[1]"));
        let last = out.last().unwrap();
        assert_eq!(last.field.as_deref(), Some("frames[].pose[]"));
        assert_eq!(last.message, "and 10 more like the above");
    }
}
