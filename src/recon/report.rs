//! The job's own quality signals, computed without ground truth: per-frame mask IoU of each rendered
//! garment against its parsing label, plus sizes and stage timings; written as report.json.

use rayon::prelude::*;
use serde::Serialize;

use super::curves::stage::CurveReport;
use super::pipeline::{ReconError, ReconOptions};
use super::progress::CancelToken;
use crate::capture::Capture;
use crate::export::Sequence;
use crate::garment::GarmentType;
use crate::geometry::laplacian::Solve;
use crate::metrics::{iou, visible_silhouettes};
use crate::render::MeshView;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageTiming {
    pub stage: String,
    pub seconds: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GarmentReport {
    pub name: String,
    pub garment_type: String,
    pub vertices: usize,
    pub faces: usize,
    /// Mask IoU per evaluated frame (index, IoU), rendered with the body as occluder.
    pub mask_iou: Vec<(usize, f64)>,
    pub mask_iou_mean: f64,
    /// How the Laplacian solve that aligned this garment to its curves went; absent when it kept its
    /// template outline.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alignment: Option<Solve>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub method: String,
    pub preset: String,
    pub frames: usize,
    pub fps: f32,
    pub garments: Vec<GarmentReport>,
    /// Per fitted curve: keyframes it was seen in, and its reprojection error (px) after each stage.
    pub curves: Vec<CurveReport>,
    pub stages: Vec<StageTiming>,
    /// Each frame's SMPL pose and translation as the dynamics stage refined them and every output frame
    /// is posed with; absent when no pose was refined.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refined_poses: Option<Vec<RefinedPose>>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RefinedPose {
    pub frame: usize,
    pub pose: Vec<f32>,
    pub trans: [f32; 3],
    /// Root-mean-square change of the pose's axis-angle numbers, degrees, and of the translation, metres.
    pub pose_change_deg: f64,
    pub trans_change_m: f64,
}

impl Report {
    pub fn new(
        capture: &Capture,
        sequence: &Sequence,
        options: &ReconOptions,
        iou: Vec<Vec<(usize, f64)>>,
        stages: Vec<StageTiming>,
        curves: Vec<CurveReport>,
        solves: Vec<Option<Solve>>,
    ) -> Self {
        let garments = sequence
            .garments
            .iter()
            .zip(iou)
            .enumerate()
            .map(|(i, (g, iou))| GarmentReport {
                name: g.name.clone(),
                garment_type: g.garment_type.to_string(),
                vertices: g.canonical.len(),
                faces: g.faces.len(),
                mask_iou_mean: if iou.is_empty() {
                    0.0
                } else {
                    iou.iter().map(|x| x.1).sum::<f64>() / iou.len() as f64
                },
                mask_iou: iou,
                alignment: solves.get(i).copied().flatten(),
            })
            .collect();
        Report {
            method: if curves.is_empty() {
                "template baseline (skinned templates)".into()
            } else if options.dynamics().is_some() {
                "implicit garment surfaces with per-frame deformation (REC-MV curves, mask-guided SDFs, \
                 registered templates, a non-rigid field fitted to every frame)"
                    .into()
            } else if options.surface().is_some() {
                "implicit garment surfaces (REC-MV curves, mask-guided SDFs, registered templates)".into()
            } else {
                "curve-aware template alignment (REC-MV curves, Laplacian handles)".into()
            },
            preset: format!("{:?}", options.preset).to_lowercase(),
            frames: capture.frames.len(),
            fps: capture.fps,
            garments,
            curves,
            stages,
            refined_poses: None,
        }
    }
}

/// One garment posed in one frame: its type, faces and world positions.
pub type GarmentView<'a> = (GarmentType, &'a [[u32; 3]], &'a [[f32; 3]]);

/// Mask IoU of each garment in frame `fi`: garments and body rendered into one z-buffer, each garment's
/// visible silhouette against its parsing labels. None when the frame cannot be rendered.
pub fn frame_ious(
    capture: &Capture,
    fi: usize,
    garments: &[GarmentView],
    body_vertices: &[[f32; 3]],
    body_faces: &[[u32; 3]],
) -> Option<Vec<f64>> {
    let [w, h] = capture.image_size;
    let mut meshes: Vec<MeshView> = garments
        .iter()
        .map(|(_, faces, verts)| (*verts, *faces))
        .collect();
    meshes.push((body_vertices, body_faces));
    let rendered = visible_silhouettes(&meshes, |p| capture.camera.screen(p), w as usize, h as usize).ok()?;
    garments
        .iter()
        .zip(&rendered)
        .map(|((g, _, _), mask)| iou(mask, &garment_mask(capture, fi, *g)?).ok())
        .collect()
}

/// The pixels of frame `fi`'s parsing map that carry one of `garment`'s labels, row-major.
pub fn garment_mask(capture: &Capture, fi: usize, garment: GarmentType) -> Option<Vec<bool>> {
    let labels = capture.scheme.garment_labels(garment);
    let parsing = &capture.frames.get(fi)?.parsing;
    Some(parsing.as_raw().iter().map(|l| labels.contains(l)).collect())
}

/// Renders body and garments into one z-buffer per evaluated frame and compares each garment's visible
/// silhouette with its parsing labels. Returns per garment the (frame, IoU) list.
pub fn mask_iou_per_frame(
    capture: &Capture,
    sequence: &Sequence,
    body_frames: &[Vec<[f32; 3]>],
    body_faces: &[[u32; 3]],
    stride: usize,
    cancel: &CancelToken,
) -> Result<Vec<Vec<(usize, f64)>>, ReconError> {
    let frames: Vec<usize> = (0..capture.frames.len()).step_by(stride.max(1)).collect();
    let per_frame: Vec<Option<Vec<f64>>> = frames
        .par_iter()
        .map(|&fi| {
            if cancel.is_cancelled() {
                return None;
            }
            let garments: Vec<GarmentView> = sequence
                .garments
                .iter()
                .map(|g| (g.garment_type, g.faces.as_slice(), g.frames[fi].as_slice()))
                .collect();
            frame_ious(capture, fi, &garments, &body_frames[fi], body_faces)
        })
        .collect();
    if cancel.is_cancelled() {
        return Err(ReconError::Cancelled);
    }
    let mut out = vec![Vec::new(); sequence.garments.len()];
    for (&fi, ious) in frames.iter().zip(per_frame) {
        if let Some(ious) = ious {
            for (gi, iou) in ious.into_iter().enumerate() {
                out[gi].push((fi, iou));
            }
        }
    }
    Ok(out)
}
