//! A capture's keyframes as the mask-guided loop sees them: a camera and parsing labels at a working
//! size (the images scaled down by an integer factor), the posed body, and skinning by the templates.

use rayon::prelude::*;

use super::consistency::Views;
use crate::body::{BodyModel, NUM_JOINTS, ShapedBody, SkinningTransforms};
use crate::camera::Camera;
use crate::capture::{BodyPart, Capture};
use crate::garment::GarmentType;
use crate::garment::Template;
use crate::geometry::PointGrid;
use crate::recon::report::garment_mask;
use crate::render::splat::dilate;

pub struct CaptureViews {
    size: (usize, usize),
    camera: Camera,
    /// Per view, per garment.
    targets: Vec<Vec<Vec<bool>>>,
    bodies: Vec<Vec<[f32; 3]>>,
    body_faces: Vec<[u32; 3]>,
    skins: Vec<SkinningTransforms>,
    /// Per garment: its template's vertices to look weights up by, and their weights.
    templates: Vec<(PointGrid, Vec<[f32; NUM_JOINTS]>)>,
}

/// Pixels of the working size a label is widened by: the splat's disks reach past the outline.
pub const DILATION: usize = 1;

/// The integer factor that brings the longer image side to at most `side`.
fn factor(size: [u32; 2], side: usize) -> usize {
    (size[0].max(size[1]) as usize).div_ceil(side.max(1)).max(1)
}

/// The camera for an image scaled down by `f` (pixel centres at integer coordinates in both).
fn scaled_camera(camera: &Camera, f: usize) -> Camera {
    let f = f as f64;
    Camera {
        fx: camera.fx / f,
        fy: camera.fy / f,
        cx: (camera.cx + 0.5) / f - 0.5,
        cy: (camera.cy + 0.5) / f - 0.5,
        ..*camera
    }
}

/// A mask scaled down by `f`: a pixel is set when at least half of its block is.
fn downsample(mask: &[bool], width: usize, height: usize, f: usize) -> (Vec<bool>, usize, usize) {
    let (w, h) = (width / f, height / f);
    let out = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let set = (0..f * f)
                .filter(|k| mask[(y * f + k / f) * width + x * f + k % f])
                .count();
            2 * set >= f * f
        })
        .collect();
    (out, w, h)
}

impl CaptureViews {
    pub fn new(
        capture: &Capture,
        body: &BodyModel,
        shaped: &ShapedBody,
        keyframes: &[usize],
        templates: &[Template],
        weights: &[Vec<[f32; NUM_JOINTS]>],
        working_side: usize,
    ) -> Self {
        let f = factor(capture.image_size, working_side);
        let (width, height) = (capture.image_size[0] as usize, capture.image_size[1] as usize);
        let keyframes: Vec<usize> = keyframes
            .iter()
            .copied()
            .filter(|&k| k < capture.frames.len())
            .collect();
        let size = (width / f, height / f);
        let targets = keyframes
            .iter()
            .map(|&k| {
                templates
                    .iter()
                    .map(|t| {
                        let full = garment_mask(capture, k, t.garment_type)
                            .unwrap_or_else(|| vec![false; width * height]);
                        let (small, w, h) = downsample(&full, width, height, f);
                        dilate(&small, w, h, DILATION).unwrap_or(small)
                    })
                    .collect()
            })
            .collect();
        let (mut bodies, mut skins) = (Vec::new(), Vec::new());
        for &k in &keyframes {
            let frame = &capture.frames[k];
            let (_, skin, _) = body.joint_transforms(&shaped.joints, &frame.pose, frame.trans);
            bodies.push(skin.apply_all(&shaped.vertices, &body.weights));
            skins.push(skin);
        }
        Self {
            size,
            camera: scaled_camera(&capture.camera, f),
            targets,
            bodies,
            body_faces: body.faces.clone(),
            skins,
            templates: templates
                .iter()
                .zip(weights)
                .map(|(t, w)| (PointGrid::new(&t.mesh.vertices, None), w.clone()))
                .collect(),
        }
    }
}

/// Per frame the person's pixels that none of `garments` carries (face, hair, bare limbs, shoes and any
/// garment not reconstructed), at the working size and dilated as the garment targets are: what the posed
/// body's own silhouette should cover where the garments do not hide it.
pub fn body_targets(
    capture: &Capture,
    frames: &[usize],
    garments: &[GarmentType],
    working_side: usize,
) -> Vec<Vec<bool>> {
    let f = factor(capture.image_size, working_side);
    let (width, height) = (capture.image_size[0] as usize, capture.image_size[1] as usize);
    let background = capture.scheme.label_of(BodyPart::Background);
    let clothed: Vec<u8> = garments
        .iter()
        .flat_map(|&g| capture.scheme.garment_labels(g))
        .collect();
    frames
        .iter()
        .filter_map(|&k| capture.frames.get(k))
        .map(|frame| {
            let full: Vec<bool> = frame
                .parsing
                .as_raw()
                .iter()
                .map(|l| Some(*l) != background && !clothed.contains(l))
                .collect();
            let (small, w, h) = downsample(&full, width, height, f);
            dilate(&small, w, h, DILATION).unwrap_or(small)
        })
        .collect()
}

/// Per frame its colours at the working size (each pixel the mean of its block, 0..1 as stored).
pub fn working_images(capture: &Capture, frames: &[usize], working_side: usize) -> Vec<Vec<[f32; 3]>> {
    let f = factor(capture.image_size, working_side);
    let width = capture.image_size[0] as usize;
    let (w, h) = (width / f, capture.image_size[1] as usize / f);
    let scale = 1.0 / (255.0 * (f * f) as f32);
    frames
        .iter()
        .filter_map(|&k| capture.frames.get(k))
        .map(|frame| {
            let rgb = frame.image.as_raw();
            (0..w * h)
                .into_par_iter()
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let mut sum = [0.0f32; 3];
                    for k in 0..f * f {
                        let p = 3 * ((y * f + k / f) * width + x * f + k % f);
                        for c in 0..3 {
                            sum[c] += rgb.get(p + c).copied().unwrap_or(0) as f32;
                        }
                    }
                    sum.map(|s| s * scale)
                })
                .collect()
        })
        .collect()
}

impl Views for CaptureViews {
    fn count(&self) -> usize {
        self.skins.len()
    }
    fn size(&self) -> (usize, usize) {
        self.size
    }
    fn camera(&self, _view: usize) -> &Camera {
        &self.camera
    }
    fn target(&self, view: usize, garment: usize) -> &[bool] {
        &self.targets[view][garment]
    }
    fn body(&self, view: usize) -> (&[[f32; 3]], &[[u32; 3]]) {
        (&self.bodies[view], &self.body_faces)
    }
    /// The weights of the nearest template vertex: the pose stage skins the template with the same ones.
    fn weights(&self, garment: usize, points: &[[f32; 3]]) -> Vec<[f32; NUM_JOINTS]> {
        let (grid, weights) = &self.templates[garment];
        points
            .par_iter()
            .map(|&p| {
                grid.nearest(p)
                    .map_or([0.0; NUM_JOINTS], |(i, _)| weights[i as usize])
            })
            .collect()
    }
    fn pose(
        &self,
        view: usize,
        points: &[[f32; 3]],
        weights: &[[f32; NUM_JOINTS]],
    ) -> (Vec<[f32; 3]>, Vec<[f32; 9]>) {
        let skin = &self.skins[view];
        points
            .par_iter()
            .zip(weights)
            .map(|(p, w)| {
                let m = skin.blend(w);
                let world = [0, 1, 2]
                    .map(|r| m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3]);
                (world, [m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]])
            })
            .unzip()
    }
}
