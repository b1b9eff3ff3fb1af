//! Captures: the recmv capture bundle (folder, .zip, .tar.gz) and REC-MV's dataset layout, validated.
//! Every problem is reported at once, each with the file and field it concerns.

mod bundle;
mod decode;
pub mod labels;
mod recmv;
mod source;
mod summary;

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use image::{GrayImage, RgbImage};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::garment::GarmentType;

pub use bundle::write_bundle;
pub use labels::{BodyPart, LabelScheme};
pub use summary::{CaptureSummary, GarmentSuggestion, LabelStat, summarize};

/// One video with everything the pipeline needs per frame, decoded and validated.
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    pub fps: f32,
    /// [width, height] in pixels, shared by every image, parsing map and mask.
    pub image_size: [u32; 2],
    pub camera: Camera,
    pub body: BodySpec,
    pub scheme: LabelScheme,
    /// The garments the uploader says are worn (a hint; a job names its own). Empty for REC-MV's layout,
    /// which does not record them; `summarize` suggests some from the parsing maps.
    pub garments: Vec<GarmentType>,
    pub frames: Vec<Frame>,
    pub format: CaptureFormat,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CaptureFormat {
    /// capture.json with format "recmv-capture/1".
    Bundle,
    /// REC-MV's dataset folder: imgs/, parsing_SCH_ATR/, smpl_rec.npz, camera.npz.
    RecMv,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodySpec {
    pub model: BodyModelId,
    pub betas: [f32; 10],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum BodyModelId {
    /// The open body model embedded in recmv.
    #[serde(rename = "open-body-v1")]
    OpenBodyV1,
    #[serde(rename = "smpl-neutral")]
    SmplNeutral,
    #[serde(rename = "smpl-male")]
    SmplMale,
    #[serde(rename = "smpl-female")]
    SmplFemale,
}

impl BodyModelId {
    pub const ALL: [BodyModelId; 4] = [
        BodyModelId::OpenBodyV1,
        BodyModelId::SmplNeutral,
        BodyModelId::SmplMale,
        BodyModelId::SmplFemale,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            BodyModelId::OpenBodyV1 => "open-body-v1",
            BodyModelId::SmplNeutral => "smpl-neutral",
            BodyModelId::SmplMale => "smpl-male",
            BodyModelId::SmplFemale => "smpl-female",
        }
    }
}

impl fmt::Display for BodyModelId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("unknown body model {0:?}; known models: open-body-v1, smpl-neutral, smpl-male, smpl-female")]
pub struct UnknownBodyModel(pub String);

impl FromStr for BodyModelId {
    type Err = UnknownBodyModel;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        BodyModelId::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| UnknownBodyModel(s.to_string()))
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Position in the video (REC-MV's file number, which it requires to equal the position).
    pub index: usize,
    pub image: RgbImage,
    /// One label of `Capture::scheme` per pixel.
    pub parsing: GrayImage,
    /// Foreground matte; non-zero is foreground.
    pub mask: Option<GrayImage>,
    /// SMPL pose: 24 joints x axis-angle, SMPL joint order.
    pub pose: [f32; 72],
    /// Root translation in metres.
    pub trans: [f32; 3],
    /// Hand-labelled 2D feature-curve points (REC-MV's featurelines/*.json), empty when not a keyframe.
    pub curve_labels: Vec<CurveLabel>,
}

/// One LabelMe shape: a curve name (REC-MV's: neck, left_cuff, ...) and its points in pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveLabel {
    pub label: String,
    pub points: Vec<[f32; 2]>,
}

/// Caps that keep a hostile or mistaken upload from exhausting the machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Uncompressed bytes read from the capture (archive entries or folder files), counted as read.
    pub max_total_bytes: u64,
    /// Archive entries, directories included.
    pub max_entries: usize,
    pub max_frames: usize,
    /// Decoded pixels in memory (RGB + parsing + mask bytes, all frames): a 100-byte PNG can declare a
    /// huge image, so compressed size alone does not bound memory.
    pub max_decoded_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_total_bytes: 16 << 30,
            max_entries: 200_000,
            max_frames: 5000,
            max_decoded_bytes: 8 << 30,
        }
    }
}

/// One thing wrong with a capture: the file it is in, the field when there is one, and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Problem {
    pub file: String,
    pub field: Option<String>,
    pub message: String,
}

impl Problem {
    pub fn file(file: &str, message: impl Into<String>) -> Self {
        Problem {
            file: file.to_string(),
            field: None,
            message: message.into(),
        }
    }

    pub fn field(file: &str, field: impl Into<String>, message: impl Into<String>) -> Self {
        Problem {
            file: file.to_string(),
            field: Some(field.into()),
            message: message.into(),
        }
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.field {
            Some(field) => write!(f, "{}: {}: {}", self.file, field, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

fn list_problems(problems: &[Problem]) -> String {
    let mut out = format!(
        "the capture has {} problem{}:",
        problems.len(),
        if problems.len() == 1 { "" } else { "s" }
    );
    for p in problems {
        out.push_str("\n  ");
        out.push_str(&p.to_string());
    }
    out
}

#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The capture was read but its content is wrong; every problem found is listed.
    #[error("{}", list_problems(.0))]
    Invalid(Vec<Problem>),
    /// The capture path itself cannot be opened.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// Not a folder, zip or tar.gz, or a corrupt one.
    #[error("{path}: not a readable capture archive: {reason}")]
    UnreadableArchive { path: String, reason: String },
    /// An archive entry that escapes the bundle or is a link or special file.
    #[error("archive entry {entry:?} is refused: {reason}")]
    UnsafeEntry { entry: String, reason: String },
    #[error("the capture's {what} exceeds the limit of {limit} bytes")]
    TooLarge { what: String, limit: u64 },
    #[error("the archive has more than {limit} entries")]
    TooManyEntries { limit: usize },
    /// write_bundle could not write a file.
    #[error("writing {path}: {source}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

impl CaptureError {
    /// The problems of an Invalid error (empty for the other kinds).
    pub fn problems(&self) -> &[Problem] {
        match self {
            CaptureError::Invalid(p) => p,
            _ => &[],
        }
    }
}

/// Loads and validates a capture: a bundle (capture.json) or REC-MV's layout (smpl_rec.npz), as a
/// folder, .zip or .tar.gz. Frames decode in parallel on the caller's rayon pool.
pub fn load(path: &Path, limits: &Limits) -> Result<Capture, CaptureError> {
    let source = source::Source::open(path, limits)?;
    if source.exists("capture.json") {
        bundle::load(&source, limits)
    } else if source.exists("smpl_rec.npz") {
        recmv::load(&source, limits)
    } else {
        Err(CaptureError::Invalid(vec![Problem::file(
            "capture.json",
            "missing: a capture needs capture.json (recmv bundle) or smpl_rec.npz (REC-MV's layout)",
        )]))
    }
}

/// Refuses captures whose decoded frames would not fit the memory cap, before decoding any of them.
fn check_decoded_size(
    frames: usize,
    size: [u32; 2],
    masks: bool,
    limits: &Limits,
) -> Result<(), CaptureError> {
    let per_pixel = if masks { 5 } else { 4 };
    let bytes = (frames as u64)
        .saturating_mul(size[0] as u64)
        .saturating_mul(size[1] as u64)
        .saturating_mul(per_pixel);
    if bytes > limits.max_decoded_bytes {
        return Err(CaptureError::TooLarge {
            what: format!(
                "decoded size ({frames} frames of {}x{} = {bytes} bytes)",
                size[0], size[1]
            ),
            limit: limits.max_decoded_bytes,
        });
    }
    Ok(())
}

/// A camera error's text without its leading field name, which a Problem carries on its own.
fn camera_message(e: &crate::camera::CameraError) -> String {
    let text = e.to_string();
    let prefix = format!("{}: ", e.field());
    text.strip_prefix(&prefix).map(str::to_string).unwrap_or(text)
}

/// Largest image side accepted: bigger is certainly a mistake, and the product must stay far from overflow.
const MAX_IMAGE_SIDE: u32 = 16384;
/// Translations beyond this are not a person in front of a camera.
const MAX_TRANS_METRES: f32 = 100.0;

fn trans_problem(trans: [f32; 3]) -> Option<String> {
    let n = (trans[0] * trans[0] + trans[1] * trans[1] + trans[2] * trans[2]).sqrt();
    (n > MAX_TRANS_METRES).then(|| format!("|trans| = {n:.1} m is over {MAX_TRANS_METRES} m"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn problems_display_with_file_and_field() {
        let e = CaptureError::Invalid(vec![
            Problem::field("capture.json", "frames[12].pose", "expected 72 numbers, found 69"),
            Problem::file("parsing/000012.png", "missing"),
        ]);
        assert_eq!(
            e.to_string(),
            "the capture has 2 problems:\n  capture.json: frames[12].pose: expected 72 numbers, found 69\n  \
             parsing/000012.png: missing"
        );
        assert_eq!(e.problems().len(), 2);
    }

    #[test]
    fn body_model_names() {
        for m in BodyModelId::ALL {
            assert_eq!(m.as_str().parse::<BodyModelId>(), Ok(m));
            assert_eq!(serde_json::to_string(&m).unwrap(), format!("\"{m}\""));
        }
        assert!(
            "smplx"
                .parse::<BodyModelId>()
                .unwrap_err()
                .to_string()
                .contains("open-body-v1")
        );
    }

    #[test]
    fn decoded_size_cap() {
        let limits = Limits {
            max_decoded_bytes: 1000,
            ..Limits::default()
        };
        assert!(check_decoded_size(2, [10, 10], true, &limits).is_ok());
        assert!(matches!(
            check_decoded_size(3, [10, 10], true, &limits),
            Err(CaptureError::TooLarge { limit: 1000, .. })
        ));
        assert_eq!(trans_problem([0.0, 0.0, 99.0]), None);
        assert!(trans_problem([0.0, 101.0, 0.0]).is_some());
    }
}
