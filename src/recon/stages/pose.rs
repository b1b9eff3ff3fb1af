//! Stage `pose`: every garment (and the body, for the report's occlusion) skinned to each frame's SMPL
//! parameters, displaced first by the frame's non-rigid offsets and posed with the refined parameters when
//! the dynamics stage ran, then moved out of the posed body where skinning left them inside it; each fitted
//! feature curve is read off the posed meshes, at their boundary loops.
//! Each garment's vertex colours are then sampled from the frames it is seen in (`recon::colours`).

use rayon::prelude::*;

use super::super::colours::{MAX_FRAMES, vertex_colours};
use super::super::curves::stage::{CurveTrack, curve_tracks};
use super::super::dynamics::fit::pose_moved;
use super::super::pipeline::ReconError;
use super::super::pipeline::keyframe_indices;
use super::super::report::{GarmentView, frame_ious};
use super::super::runner::{Stage, StageCx, StageInfo};
use super::curves::Fitted;
use super::dynamics::Moved;
use super::register::Registered;
use super::templates::Prepared;
use crate::body::WeightSource;
use crate::body::{BodyModel, NUM_JOINTS, ShapedBody};
use crate::capture::{Capture, Frame};
use crate::export::{GarmentTrack, Sequence};
use crate::garment::{GarmentWeights, Hanging, POSED_CLEARANCE, Skin, Template};
use crate::geometry::Mesh;

pub struct Pose;

/// Positions of one mesh in one frame.
pub type Positions = Vec<[f32; 3]>;

pub struct Posed {
    pub sequence: Sequence,
    /// The posed body per frame.
    pub bodies: Vec<Positions>,
    pub curve_tracks: Vec<CurveTrack>,
}

/// Frames posed between progress reports and cancel checks.
const CHUNK: usize = 16;
/// The part of the stage's progress that posing takes; sampling the colours takes the rest.
const POSING_SHARE: f64 = 0.5;

/// Garments (with their skinning weights, kept outside the body) and the body skinned to one frame's SMPL
/// parameters.
pub fn pose_frame(
    body: &BodyModel,
    shaped: &ShapedBody,
    templates: &[Template],
    weights: &[Vec<[f32; NUM_JOINTS]>],
    frame: &Frame,
) -> (Vec<Positions>, Positions) {
    let (_, skin, _) = body.joint_transforms(&shaped.joints, &frame.pose, frame.trans);
    let mut garments: Vec<Positions> = templates
        .iter()
        .zip(weights)
        .map(|(t, w)| skin.apply_all(&t.mesh.vertices, w))
        .collect();
    let posed_body = skin.apply_all(&shaped.vertices, &body.weights);
    Skin::push_garments_out(&posed_body, &body.faces, &mut garments, POSED_CLEARANCE);
    (garments, posed_body)
}

/// Each garment's skinning weights as a function of the canonical point (the field, leaning to the pelvis
/// down a hanging skirt's or dress's tube): what displaced points are weighted by.
pub fn weight_sources<'a>(prepared: &'a Prepared, templates: &[Template]) -> Vec<GarmentWeights<'a>> {
    templates
        .iter()
        .map(|t| GarmentWeights {
            field: &prepared.field,
            hanging: Hanging::of(t, &prepared.field, prepared.shaped.pelvis()),
        })
        .collect()
}

/// Mean mask IoU per garment over `frames` of `capture`, the garments posed with their weights.
pub fn mean_mask_ious(
    capture: &Capture,
    body: &BodyModel,
    shaped: &ShapedBody,
    (templates, weights): (&[Template], &[Vec<[f32; NUM_JOINTS]>]),
    frames: &[usize],
) -> Vec<f64> {
    let per_frame: Vec<Vec<f64>> = frames
        .par_iter()
        .filter_map(|&fi| {
            let f = capture.frames.get(fi)?;
            let (posed, body_vertices) = pose_frame(body, shaped, templates, weights, f);
            let views: Vec<GarmentView> = templates
                .iter()
                .zip(&posed)
                .map(|(t, p)| (t.garment_type, t.mesh.faces.as_slice(), p.as_slice()))
                .collect();
            frame_ious(capture, fi, &views, &body_vertices, &body.faces)
        })
        .collect();
    (0..templates.len())
        .map(|g| per_frame.iter().map(|v| v[g]).sum::<f64>() / per_frame.len().max(1) as f64)
        .collect()
}

impl StageInfo for Pose {
    fn name(&self) -> &'static str {
        "pose"
    }
}

impl Stage for Pose {
    type Input<'i> = (&'i Prepared, &'i Fitted, &'i Registered, &'i Moved);
    type Output = Posed;
    const CHECKPOINT_VERSION: Option<u32> = None;

    fn run(
        &self,
        cx: &StageCx,
        &(prepared, fitted, garments, moved): &Self::Input<'_>,
    ) -> Result<Posed, ReconError> {
        let (capture, body) = (cx.run.capture, cx.run.body);
        let frames = capture.frames.len();
        let mut per_frame: Vec<Vec<Positions>> = Vec::with_capacity(frames);
        let mut bodies = Vec::with_capacity(frames);
        let sources = weight_sources(prepared, &garments.templates);
        let moving: Vec<(&Mesh, &dyn WeightSource)> = garments
            .templates
            .iter()
            .zip(&sources)
            .map(|(t, w)| (&t.mesh, w as &dyn WeightSource))
            .collect();
        for start in (0..frames).step_by(CHUNK) {
            cx.check_cancel()?;
            let end = (start + CHUNK).min(frames);
            let posed: Vec<(Vec<Positions>, Positions)> = (start..end)
                .into_par_iter()
                .map(|t| match &moved.motions {
                    Some(m) => pose_moved(body, &prepared.shaped, &moving, m, t),
                    None => pose_frame(
                        body,
                        &prepared.shaped,
                        &garments.templates,
                        &garments.weights,
                        &capture.frames[t],
                    ),
                })
                .collect();
            for (g, b) in posed {
                per_frame.push(g);
                bodies.push(b);
            }
            cx.progress(POSING_SHARE * end as f64 / frames as f64, &[]);
        }
        let curve_tracks = curve_tracks(&fitted.curves, &garments.templates, &per_frame);
        let tracks = garments
            .templates
            .iter()
            .enumerate()
            .map(|(gi, t)| GarmentTrack {
                name: t.garment_type.as_str().to_string(),
                garment_type: t.garment_type,
                faces: t.mesh.faces.clone(),
                canonical: t.mesh.vertices.clone(),
                frames: per_frame.iter().map(|f| f[gi].clone()).collect(),
                colours: None,
            })
            .collect();
        let mut sequence = Sequence {
            fps: capture.fps,
            garments: tracks,
        };
        let colours = vertex_colours(
            capture,
            &sequence,
            &bodies,
            &body.faces,
            &keyframe_indices(frames, MAX_FRAMES),
            cx.cancel_token(),
            &|f| cx.progress(POSING_SHARE + (1.0 - POSING_SHARE) * f, &[]),
        )?;
        for (g, c) in sequence.garments.iter_mut().zip(colours) {
            g.colours = Some(c);
        }
        Ok(Posed {
            sequence,
            bodies,
            curve_tracks,
        })
    }
}
