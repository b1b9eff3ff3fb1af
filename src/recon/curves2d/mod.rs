//! Stage 2, the 2D visible feature curves of every frame: read off the parsing map's label boundaries,
//! named with the projected body joints, or taken from REC-MV LabelMe labels snapped to the garment contour.

// REC-MV needs endpoint pairs from an unreleased landmark predictor or from hand labels. Here each curve
// is the set of label boundaries its garment makes with the labels beside it (rules.rs); the joints say
// left from right, neckline from armhole, hem from neckline. Boundary points sit on pixel cracks, midway
// between the two differing pixels, which is where the true boundary lies to within half a pixel.

mod chain;
mod clean;
mod eval;
mod labelme;
mod prior;
mod rules;
mod skeleton;

use crate::body::{BodyModel, NUM_JOINTS, ShapedBody};
use crate::camera::Camera;
use crate::capture::{Frame, LabelScheme};
use crate::garment::{CurveName, GarmentType};
use crate::recon::curves::stage::FrameCurves;

pub use eval::{CurveRuns, CurveScore, CurveStats, evaluate, truth_curves};
pub use labelme::{from_curve_labels, snap_pair};
pub use prior::{PriorCurve, TemplateGuide, template_prior};

/// Knobs of the extraction; the defaults are what the synthetic benchmark was measured with.
#[derive(Debug, Clone, PartialEq)]
pub struct ExtractOptions {
    /// Connected label regions (4-neighbour) smaller than this many pixels take their neighbours' label.
    pub min_component_px: usize,
    /// Spacing of the output polylines, pixels.
    pub spacing_px: f32,
    /// Pieces shorter than this (pixels, before resampling) are dropped.
    pub min_piece_px: f32,
    /// Half-width of the window that estimates a boundary's outward normal, pixels.
    pub normal_radius: usize,
    /// A hem or cuff boundary against another label must face within this angle (degrees) of the
    /// body's direction there: down the body for hems, towards the hand or foot for cuffs and pant hems.
    pub max_angle_deg: f32,
    /// The same for a hem or cuff seen against the background, which is stricter: silhouettes are
    /// everywhere, and only the end of a tube faces along the limb.
    pub max_background_angle_deg: f32,
    /// Left and right limbs closer than this share of the torso's length to a boundary point are
    /// told apart by which side faces the camera.
    pub side_tie_ratio: f32,
    /// A REC-MV label with an even number of points up to this many is read as endpoint pairs;
    /// longer ones are polylines.
    pub max_pair_points: usize,
    /// Endpoint pairs farther than this from the garment contour are kept as given (REC-MV: 1000 px²).
    pub snap_max_px: f32,
    /// A silhouette crack within this share of the torso's length of a garment's projected template
    /// curve continues that curve (the template's outline is a few centimetres off the garment's).
    pub prior_reach_ratio: f32,
}

impl Default for ExtractOptions {
    fn default() -> Self {
        Self {
            min_component_px: 8,
            spacing_px: 2.0,
            min_piece_px: 4.0,
            normal_radius: 3,
            max_angle_deg: 70.0,
            max_background_angle_deg: 45.0,
            side_tie_ratio: 0.08,
            max_pair_points: 8,
            snap_max_px: 1000f32.sqrt(),
            prior_reach_ratio: 0.07,
        }
    }
}

/// The curve names a frame of this outfit carries, in declaration order, each once. The upper
/// garment's hem and the bottom's waist share `upper_bottom`; which one it observes is the rules' call.
pub fn outfit_curves(outfit: &[GarmentType]) -> Vec<CurveName> {
    let mut out = Vec::new();
    for c in outfit.iter().flat_map(|g| g.curves()) {
        if !out.contains(c) {
            out.push(*c);
        }
    }
    out
}

/// The visible feature-curve pieces of one frame: REC-MV labels when the frame has them, otherwise
/// the automatic extraction from the parsing map guided by the projected template curves `prior`.
pub fn frame_curves(
    frame: &Frame,
    scheme: LabelScheme,
    outfit: &[GarmentType],
    joints_2d: &[[f32; 2]; NUM_JOINTS],
    prior: &[PriorCurve],
    options: &ExtractOptions,
) -> FrameCurves {
    from_curve_labels(frame, scheme, outfit, options)
        .unwrap_or_else(|| extract_frame(frame, scheme, outfit, joints_2d, prior, options))
}

/// Extracts every garment's visible curve pieces from the frame's parsing map, named with the projected
/// joints; the garments' projected template curves `prior` (may be empty) name the stretches of
/// silhouette that continue a curve (a neckline wider than the neck, a cuff seen edge-on). Empty, tiny
/// or unlabelled maps give empty curves.
pub fn extract_frame(
    frame: &Frame,
    scheme: LabelScheme,
    outfit: &[GarmentType],
    joints_2d: &[[f32; 2]; NUM_JOINTS],
    prior: &[PriorCurve],
    options: &ExtractOptions,
) -> FrameCurves {
    let names = outfit_curves(outfit);
    let (w, h) = (frame.parsing.width() as usize, frame.parsing.height() as usize);
    let mut curves: Vec<(CurveName, Vec<Vec<[f32; 2]>>)> = names.iter().map(|&n| (n, Vec::new())).collect();
    if w < 2 || h < 2 || outfit.is_empty() {
        return FrameCurves {
            frame: frame.index,
            curves,
        };
    }
    let mut labels = frame.parsing.as_raw().clone();
    clean::remove_specks(&mut labels, w, h, options.min_component_px);
    let skeleton = skeleton::Skeleton::new(joints_2d);
    let edges = rules::boundary_edges(
        &rules::LabelMap {
            labels: &labels,
            w,
            h,
        },
        scheme,
        outfit,
        &skeleton,
        prior,
        options,
    );
    for (name, lines) in &mut curves {
        let mine: Vec<&rules::Edge> = edges.iter().filter(|e| e.curve == *name).collect();
        *lines = chain::polylines(&mine, options);
    }
    FrameCurves {
        frame: frame.index,
        curves,
    }
}

/// The posed body joints of a frame projected into its image: what `extract_frame` needs. Joints
/// behind the camera are NaN, which the extraction treats as unknown.
pub fn project_joints(
    body: &BodyModel,
    shaped: &ShapedBody,
    camera: &Camera,
    frame: &Frame,
) -> [[f32; 2]; NUM_JOINTS] {
    let posed = body.pose(shaped, &frame.pose, frame.trans);
    posed.joints.map(|p| {
        camera
            .project_f64(p)
            .map_or([f32::NAN; 2], |q| q.map(|x| x as f32))
    })
}
