//! Export of garment sequences: animated glTF (.glb), canonical OBJ, per-frame OBJ in REC-MV's layout.
//! One mesh per garment, one topology across frames.
//!
//! # glTF encoding: one morph target per frame
//!
//! Each garment is one mesh with one triangle primitive. Its base positions and normals are frame 0; target
//! `k` holds frame `k` minus the base (POSITION and NORMAL deltas), and the animation "garments" sets the
//! weights to the one-hot vector of target `k` at time `k / fps` with STEP interpolation. We chose this over
//! a 24-joint skin with residual morphs because it is exact (frame `k` decodes to `base + delta_k`, an f32
//! rounding away from the input, far below 0.1 mm), needs no skinning weights from later stages, and every
//! viewer implements it the same way; a skin would only shrink the file, at the cost of a fit and its error.
//! Cost: 24 bytes per vertex per frame (300 frames of 10k vertices is 72 MB per garment) and an N x N weights
//! track. three.js (r133+) and Babylon.js (5+, WebGL2) keep targets in a texture, so they are not capped at
//! 8 like older WebGL paths; only one weight is non-zero at a time, which both skip cheaply, but three.js
//! still keeps one uniform per target, so sequences of thousands of frames should be split.
//!
//! Positions stay in our world axes (OpenCV: x right, y down, z forward, metres) inside the accessors; the
//! root node rotates 180 degrees about x (quaternion `[1, 0, 0, 0]`) so y-up viewers show the person
//! upright and node-local positions decode to exactly our coordinates.

mod decode;
mod frames_zip;
mod glb;
mod obj;

use std::fmt;

use rayon::prelude::*;

use crate::garment::GarmentType;
use crate::geometry::mesh;

pub use decode::{DecodedGarment, DecodedGlb, read_glb};
pub use frames_zip::{frame_entry_name, write_frames_zip};
pub use glb::{BODY_NODE_NAME, write_garment_glb, write_glb, write_glb_with_body};
pub use obj::{read_obj, write_coloured_obj, write_obj};

/// One garment over a sequence: a fixed topology, its canonical (rest) positions and its positions per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GarmentTrack {
    /// File-name-safe name (`[A-Za-z0-9_.-]`, not starting with '.'); names artifacts and glTF nodes.
    pub name: String,
    pub garment_type: GarmentType,
    /// Counter-clockwise seen from outside, as everywhere in `geometry`.
    pub faces: Vec<[u32; 3]>,
    pub canonical: Vec<[f32; 3]>,
    /// Positions per frame, each as long as `canonical`, in world coordinates (metres, OpenCV axes).
    pub frames: Vec<Vec<[f32; 3]>>,
    /// One sRGB colour per vertex, as long as `canonical` (taken from the video); `None` leaves the
    /// exports uncoloured.
    pub colours: Option<Vec<[u8; 3]>>,
}

/// All garments of one job over the same frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    pub fps: f32,
    pub garments: Vec<GarmentTrack>,
}

/// The posed body over a sequence's frames (one topology), exported beside the garments on request.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyTrack {
    pub faces: Vec<[u32; 3]>,
    /// Positions per frame, world coordinates as the garments'.
    pub frames: Vec<Vec<[f32; 3]>>,
}

impl BodyTrack {
    /// Checks what the writer relies on: the sequence's frame count, one vertex count, faces in range.
    fn validate(&self, frames: usize) -> Result<(), ExportError> {
        let garment = || BODY_NODE_NAME.to_string();
        if self.frames.len() != frames {
            return Err(ExportError::FrameCount {
                garment: garment(),
                first: "the garments".into(),
                expected: frames,
                found: self.frames.len(),
            });
        }
        let vertices = self.frames.first().map_or(0, Vec::len);
        if vertices == 0 || self.faces.is_empty() {
            return Err(ExportError::EmptyMesh { garment: garment() });
        }
        check_faces(&self.faces, vertices, At::Garment { garment: garment() })?;
        for (frame, positions) in self.frames.iter().enumerate() {
            let at = || At::Frame {
                garment: garment(),
                frame,
            };
            if positions.len() != vertices {
                return Err(ExportError::VertexCount {
                    at: at(),
                    expected: vertices,
                    found: positions.len(),
                });
            }
            check_finite(positions, at())?;
        }
        Ok(())
    }
}

/// Which vertex array an error is about.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum At {
    /// The garment's topology (its faces).
    Garment {
        garment: String,
    },
    Canonical {
        garment: String,
    },
    Frame {
        garment: String,
        frame: usize,
    },
    /// A bare mesh handed to [`write_obj`].
    Mesh,
}

impl At {
    pub fn garment(&self) -> Option<&str> {
        match self {
            At::Garment { garment } | At::Canonical { garment } | At::Frame { garment, .. } => Some(garment),
            At::Mesh => None,
        }
    }

    pub fn frame(&self) -> Option<usize> {
        match self {
            At::Frame { frame, .. } => Some(*frame),
            _ => None,
        }
    }
}

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            At::Garment { garment } => write!(f, "garment {garment:?}"),
            At::Canonical { garment } => write!(f, "garment {garment:?} canonical positions"),
            At::Frame { garment, frame } => write!(f, "garment {garment:?} frame {frame}"),
            At::Mesh => f.write_str("mesh"),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("the sequence has no garments")]
    NoGarments,
    #[error("garment {garment:?} has no frames; export needs at least one")]
    NoFrames { garment: String },
    #[error(
        "garment {garment:?} has {found} frames but garment {first:?} has {expected}; all share one timeline"
    )]
    FrameCount {
        garment: String,
        first: String,
        expected: usize,
        found: usize,
    },
    #[error("fps must be finite and positive, got {fps}")]
    InvalidFps { fps: f32 },
    #[error("{frames} frames at {fps} fps do not give finite, strictly increasing f32 keyframe times")]
    BadTimeline { fps: f32, frames: usize },
    #[error("garment {garment:?} has no vertices or no faces")]
    EmptyMesh { garment: String },
    #[error("garment name {name:?} is not usable: {reason}")]
    BadName { name: String, reason: &'static str },
    #[error("two garments are named {name:?}; names must be unique")]
    DuplicateName { name: String },
    #[error("{at} has {found} vertex colours, expected {expected} (one per vertex)")]
    ColourCount { at: At, expected: usize, found: usize },
    #[error("{at} has {found} vertices, expected {expected} (the canonical count)")]
    VertexCount { at: At, expected: usize, found: usize },
    #[error("{at}: face {face} refers to vertex {index}, but there are {vertices} vertices")]
    FaceIndex {
        at: At,
        face: usize,
        index: u32,
        vertices: usize,
    },
    #[error("{at}: vertex {vertex} has a non-finite coordinate")]
    NonFinite { at: At, vertex: usize },
    #[error("garment index {index} is out of range; the sequence has {count} garments")]
    NoSuchGarment { index: usize, count: usize },
    #[error("the .glb would be {bytes} bytes; the format's limit is 4 GiB, so split the sequence")]
    TooLarge { bytes: u64 },
    #[error("OBJ line {line}: {message}")]
    ObjParse { line: usize, message: String },
    #[error("not a .glb this module can decode: {0}")]
    Glb(String),
    #[error(transparent)]
    Gltf(#[from] gltf::Error),
    #[error(transparent)]
    Zip(#[from] zip::result::ZipError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

impl Sequence {
    /// Number of frames, taken from the first garment (validation makes all garments agree).
    pub fn frame_count(&self) -> usize {
        self.garments.first().map_or(0, |g| g.frames.len())
    }

    /// Checks everything the writers rely on, so they can index freely and never panic.
    pub fn validate(&self) -> Result<(), ExportError> {
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(ExportError::InvalidFps { fps: self.fps });
        }
        let first = self.garments.first().ok_or(ExportError::NoGarments)?;
        let mut names = std::collections::HashSet::new();
        for g in &self.garments {
            check_name(&g.name)?;
            if !names.insert(g.name.as_str()) {
                return Err(ExportError::DuplicateName { name: g.name.clone() });
            }
            if g.frames.is_empty() {
                return Err(ExportError::NoFrames {
                    garment: g.name.clone(),
                });
            }
            if g.frames.len() != first.frames.len() {
                return Err(ExportError::FrameCount {
                    garment: g.name.clone(),
                    first: first.name.clone(),
                    expected: first.frames.len(),
                    found: g.frames.len(),
                });
            }
        }
        keyframe_times(self.fps, first.frames.len())?;
        for g in &self.garments {
            g.validate()?;
        }
        Ok(())
    }
}

impl GarmentTrack {
    fn validate(&self) -> Result<(), ExportError> {
        let garment = || self.name.clone();
        if self.canonical.is_empty() || self.faces.is_empty() {
            return Err(ExportError::EmptyMesh { garment: garment() });
        }
        check_faces(
            &self.faces,
            self.canonical.len(),
            At::Garment { garment: garment() },
        )?;
        check_finite(&self.canonical, At::Canonical { garment: garment() })?;
        if let Some(c) = &self.colours
            && c.len() != self.canonical.len()
        {
            return Err(ExportError::ColourCount {
                at: At::Canonical { garment: garment() },
                expected: self.canonical.len(),
                found: c.len(),
            });
        }
        // Frames are independent; checking them in parallel matters for long sequences of large meshes.
        self.frames
            .par_iter()
            .enumerate()
            .try_for_each(|(frame, positions)| {
                let at = || At::Frame {
                    garment: garment(),
                    frame,
                };
                if positions.len() != self.canonical.len() {
                    return Err(ExportError::VertexCount {
                        at: at(),
                        expected: self.canonical.len(),
                        found: positions.len(),
                    });
                }
                check_finite(positions, at())
            })
    }
}

fn check_name(name: &str) -> Result<(), ExportError> {
    let bad = |reason| {
        Err(ExportError::BadName {
            name: name.to_owned(),
            reason,
        })
    };
    if name.is_empty() {
        return bad("it is empty");
    }
    if name.starts_with('.') {
        return bad("it starts with '.'");
    }
    if name.len() > 128 {
        return bad("it is longer than 128 bytes");
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b"_-.".contains(&b))
    {
        return bad("it names files, so only ASCII letters, digits, '_', '-' and '.' are allowed");
    }
    Ok(())
}

fn check_faces(faces: &[[u32; 3]], vertices: usize, at: At) -> Result<(), ExportError> {
    for (face, f) in faces.iter().enumerate() {
        if let Some(&index) = f.iter().find(|&&i| i as usize >= vertices) {
            return Err(ExportError::FaceIndex {
                at,
                face,
                index,
                vertices,
            });
        }
    }
    Ok(())
}

fn check_finite(points: &[[f32; 3]], at: At) -> Result<(), ExportError> {
    match points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        Some(vertex) => Err(ExportError::NonFinite { at, vertex }),
        None => Ok(()),
    }
}

/// Keyframe `k` plays at `k / fps` seconds; glTF needs these strictly increasing, which f32 can break.
fn keyframe_times(fps: f32, frames: usize) -> Result<Vec<f32>, ExportError> {
    let times: Vec<f32> = (0..frames).map(|k| k as f32 / fps).collect();
    let ok = times.iter().all(|t| t.is_finite()) && times.windows(2).all(|w| w[0] < w[1]);
    if ok {
        Ok(times)
    } else {
        Err(ExportError::BadTimeline { fps, frames })
    }
}

/// Used where a vertex has no area around it: facing the camera (-z in OpenCV axes) is a harmless guess,
/// and glTF requires unit normals everywhere.
const FALLBACK_NORMAL: [f32; 3] = [0.0, 0.0, -1.0];

/// Area-weighted unit vertex normals; indices must already be checked.
fn unit_normals(positions: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut normals = mesh::vertex_normals(positions, faces);
    for n in &mut normals {
        // Re-normalizing in f32 keeps the validator's unit-length check (tolerance 5e-4) far away.
        let len = mesh::norm(*n);
        *n = if len.is_finite() && len > 0.5 {
            mesh::scale(*n, 1.0 / len)
        } else {
            FALLBACK_NORMAL
        };
    }
    normals
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(name: &str, frames: usize) -> GarmentTrack {
        let canonical = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        GarmentTrack {
            name: name.to_owned(),
            garment_type: GarmentType::Skirt,
            faces: vec![[0, 1, 2]],
            frames: vec![canonical.clone(); frames],
            canonical,
            colours: None,
        }
    }

    #[test]
    fn valid_sequence_passes() {
        let seq = Sequence {
            fps: 30.0,
            garments: vec![track("a", 3), track("b", 3)],
        };
        seq.validate().unwrap();
        assert_eq!(seq.frame_count(), 3);
    }

    #[test]
    fn rejects_bad_fps_names_and_timelines() {
        let mut seq = Sequence {
            fps: 0.0,
            garments: vec![track("a", 2)],
        };
        assert!(matches!(seq.validate(), Err(ExportError::InvalidFps { .. })));
        seq.fps = f32::NAN;
        assert!(matches!(seq.validate(), Err(ExportError::InvalidFps { .. })));
        seq.fps = 1e-44;
        assert!(matches!(seq.validate(), Err(ExportError::BadTimeline { .. })));
        seq.fps = 30.0;
        seq.garments[0].name = "../x".into();
        assert!(matches!(seq.validate(), Err(ExportError::BadName { .. })));
        seq.garments[0].name = "a".into();
        seq.garments.push(track("a", 2));
        assert!(matches!(seq.validate(), Err(ExportError::DuplicateName { .. })));
        seq.garments[1] = track("b", 3);
        let err = seq.validate().unwrap_err();
        assert!(
            matches!(
                err,
                ExportError::FrameCount {
                    expected: 2,
                    found: 3,
                    ..
                }
            ),
            "{err}"
        );
        assert!(matches!(
            Sequence {
                fps: 30.0,
                garments: vec![]
            }
            .validate(),
            Err(ExportError::NoGarments)
        ));
        assert!(matches!(
            Sequence {
                fps: 30.0,
                garments: vec![track("a", 0)]
            }
            .validate(),
            Err(ExportError::NoFrames { .. })
        ));
    }

    #[test]
    fn errors_name_garment_and_frame() {
        let mut seq = Sequence {
            fps: 30.0,
            garments: vec![track("a", 4), track("pants", 4)],
        };
        seq.garments[1].frames[3][2][1] = f32::INFINITY;
        let err = seq.validate().unwrap_err();
        match &err {
            ExportError::NonFinite { at, vertex: 2 } => {
                assert_eq!(
                    at,
                    &At::Frame {
                        garment: "pants".into(),
                        frame: 3
                    }
                )
            }
            other => panic!("unexpected {other:?}"),
        }
        assert_eq!(
            err.to_string(),
            "garment \"pants\" frame 3: vertex 2 has a non-finite coordinate"
        );
    }

    #[test]
    fn degenerate_vertices_get_a_unit_fallback_normal() {
        let positions = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [5.0, 5.0, 5.0]];
        let n = unit_normals(&positions, &[[0, 1, 2]]);
        assert_eq!(n[0], [0.0, 0.0, 1.0]);
        assert_eq!(n[3], FALLBACK_NORMAL);
    }

    #[test]
    fn keyframe_times_are_k_over_fps() {
        assert_eq!(keyframe_times(4.0, 3).unwrap(), vec![0.0, 0.25, 0.5]);
    }
}
