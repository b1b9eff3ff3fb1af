//! Agreement of the posed body with the person in each frame: the body's rasterized silhouette against
//! the parsing map's person pixels (label > 0), as IoU and the offset between their centroids.

// Loose garments (skirts, dresses, coats) hang well clear of the body, so their pixels count only where the
// body is: a dress over the right body is not a disagreement, while a body part outside the person still is.
// Measured on synthetic dresses at 128 px, that lifts the worst correct frame from 0.55 to over 0.7.

use rayon::prelude::*;
use serde::Serialize;

use crate::body::{BodyModel, ShapedBody};
use crate::camera::Camera;
use crate::capture::Capture;
use crate::metrics::iou;
use crate::render::{RasterOptions, RenderError, rasterize};

/// How one frame's posed body compares with the person's mask.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameAgreement {
    pub frame: usize,
    /// IoU of the body's silhouette with the person's pixels (1 when both are empty).
    pub iou: f64,
    /// Centroid of the body's silhouette minus the centroid of the person's pixels, [dx, dy] in pixels;
    /// `None` when either is empty.
    pub offset: Option<[f64; 2]>,
    /// The offset's length in pixels.
    pub offset_px: Option<f64>,
    pub body_pixels: usize,
    pub person_pixels: usize,
}

/// Where the posed body sits relative to the camera in one frame, for the plausibility check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Placement {
    /// Camera-space depth of the pelvis (m); not positive when the body is behind the camera.
    pub pelvis_depth: f32,
    /// Share of the body's vertices in front of the camera plane.
    pub in_front: f64,
    /// Pixel bounds [u_min, v_min, u_max, v_max] of the vertices in front, in the capture's pixels;
    /// `None` when none are.
    pub bounds: Option<[f32; 4]>,
}

/// A way of reading the camera and poses, as given or with a mistake undone; the diagnosis tries each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum View {
    AsGiven,
    /// The extrinsics in OpenGL's convention (y up, z backward): camera-space y and z negated.
    OpenGlCamera,
    /// The body upside down about its pelvis (y up taken for y down in the root orientation): camera-space
    /// y and z reflected through the pelvis, which is a half turn about the camera's x axis.
    UpsideDown,
}

/// The person's pixels of a parsing map (every label but background, 0) that the body is measured
/// against: pixels of a `loose` label only where the body is too.
pub(crate) fn person_mask(parsing: &image::GrayImage, loose: &[u8], body: &[bool]) -> Vec<bool> {
    parsing
        .as_raw()
        .iter()
        .zip(body)
        .map(|(&l, &b)| l > 0 && (b || !loose.contains(&l)))
        .collect()
}

/// The labels of garments that hang clear of the body.
pub(crate) fn loose_labels(capture: &Capture) -> Vec<u8> {
    let s = capture.scheme;
    let mut out = s.skirt();
    out.extend(s.dress());
    out.extend(s.label_of(crate::capture::BodyPart::Coat));
    out
}

/// The posed body's pixels in `camera` under `view`, row-major, and where it sits.
pub(crate) fn body_silhouette(
    body: &BodyModel,
    shaped: &ShapedBody,
    capture: &Capture,
    camera: &Camera,
    frame: usize,
    view: View,
    scale: f64,
) -> Result<(Vec<bool>, Placement), RenderError> {
    let f = &capture.frames[frame];
    let posed = body.pose(shaped, &f.pose, f.trans);
    let pelvis = camera_coords(camera, posed.joints[0].map(|x| x as f32));
    let [w, h] = capture
        .image_size
        .map(|s| ((s as f64 * scale).round() as usize).max(1));
    let (fx, fy, cx, cy) = (
        camera.fx * scale,
        camera.fy * scale,
        // Pixel centres sit on integers: scaling maps the centre of pixel 0 to (scale - 1) / 2.
        (camera.cx + 0.5) * scale - 0.5,
        (camera.cy + 0.5) * scale - 0.5,
    );
    let screen: Vec<[f32; 3]> = posed
        .vertices
        .iter()
        .map(|&p| {
            // In f64 as `Camera::screen` does, so an unscaled silhouette is exactly the one it draws.
            let c = camera_coords(camera, p);
            let c = match view {
                View::AsGiven => c,
                View::OpenGlCamera => [c[0], -c[1], -c[2]],
                View::UpsideDown => [c[0], 2.0 * pelvis[1] - c[1], 2.0 * pelvis[2] - c[2]],
            };
            [
                (cx + fx * c[0] / c[2]) as f32,
                (cy + fy * c[1] / c[2]) as f32,
                c[2] as f32,
            ]
        })
        .collect();
    let mut bounds: Option<[f32; 4]> = None;
    let mut front = 0usize;
    for s in &screen {
        if s[2] > 0.0 && s[0].is_finite() && s[1].is_finite() {
            front += 1;
            let b = bounds.get_or_insert([s[0], s[1], s[0], s[1]]);
            *b = [b[0].min(s[0]), b[1].min(s[1]), b[2].max(s[0]), b[3].max(s[1])];
        }
    }
    // Bounds in the capture's own pixels, whatever the scale drawn at.
    let bounds = bounds.map(|b| b.map(|x| ((f64::from(x) + 0.5) / scale - 0.5) as f32));
    let options = RasterOptions {
        parallel: false,
        ..RasterOptions::default()
    };
    let raster = rasterize(&screen, &body.faces, w, h, &options)?;
    let pelvis_depth = match view {
        View::AsGiven | View::UpsideDown => pelvis[2],
        View::OpenGlCamera => -pelvis[2],
    } as f32;
    Ok((
        raster.silhouette(),
        Placement {
            pelvis_depth,
            in_front: front as f64 / screen.len().max(1) as f64,
            bounds,
        },
    ))
}

fn camera_coords(camera: &Camera, p: [f32; 3]) -> [f64; 3] {
    let (r, t) = (&camera.rotation, &camera.translation);
    let p = p.map(f64::from);
    [0, 1, 2].map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + t[i])
}

/// IoU and centroid offset of two row-major masks of one `width`.
pub(crate) fn compare(frame: usize, body: &[bool], person: &[bool], width: usize) -> FrameAgreement {
    let iou = iou(body, person).unwrap_or(0.0);
    let centroid = |m: &[bool]| {
        let (mut n, mut sx, mut sy) = (0usize, 0f64, 0f64);
        for (i, _) in m.iter().enumerate().filter(|(_, on)| **on) {
            n += 1;
            sx += (i % width.max(1)) as f64;
            sy += (i / width.max(1)) as f64;
        }
        (n, (n > 0).then(|| [sx / n as f64, sy / n as f64]))
    };
    let (body_pixels, b) = centroid(body);
    let (person_pixels, p) = centroid(person);
    let offset = b.zip(p).map(|(b, p)| [b[0] - p[0], b[1] - p[1]]);
    FrameAgreement {
        frame,
        iou,
        offset,
        offset_px: offset.map(|o| o[0].hypot(o[1])),
        body_pixels,
        person_pixels,
    }
}

/// Longest side the agreement is measured at: larger frames are compared at a reduced scale, so memory
/// stays bounded (a 16k-pixel-wide frame would need gigabytes of z-buffer) and the check stays fast (300
/// frames of 512 px: 1010 ms measured at 512, 891 ms at 256, on 2 threads). The IoU threshold was set on
/// 128 px frames, so 256 keeps edges finer than the ones it was measured on.
pub(crate) const MAX_MEASURED_SIDE: u32 = 256;

/// Every frame's agreement and placement under `view`, in frame order, on the caller's rayon pool.
/// Offsets are in the capture's pixels whatever the scale measured at.
pub(crate) fn frames(
    body: &BodyModel,
    shaped: &ShapedBody,
    capture: &Capture,
    camera: &Camera,
    frames: &[usize],
    view: View,
) -> Result<Vec<(FrameAgreement, Placement)>, RenderError> {
    let [w, h] = capture.image_size;
    let scale = (f64::from(MAX_MEASURED_SIDE) / f64::from(w.max(h).max(1))).min(1.0);
    let (sw, sh) = (
        ((f64::from(w) * scale).round() as u32).max(1),
        ((f64::from(h) * scale).round() as u32).max(1),
    );
    let loose = loose_labels(capture);
    frames
        .par_iter()
        .map(|&fi| {
            let (silhouette, placement) = body_silhouette(body, shaped, capture, camera, fi, view, scale)?;
            let parsing = &capture.frames[fi].parsing;
            let person = if scale < 1.0 {
                let small = image::imageops::resize(parsing, sw, sh, image::imageops::FilterType::Nearest);
                person_mask(&small, &loose, &silhouette)
            } else {
                person_mask(parsing, &loose, &silhouette)
            };
            let mut a = compare(fi, &silhouette, &person, sw as usize);
            if scale < 1.0 {
                a.offset = a.offset.map(|o| o.map(|x| x / scale));
                a.offset_px = a.offset_px.map(|x| x / scale);
            }
            Ok((a, placement))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compare_known_answers() {
        // 4x2 masks: body covers columns 0-1, person columns 1-2 of both rows.
        let body = [true, true, false, false, true, true, false, false];
        let person = [false, true, true, false, false, true, true, false];
        let a = compare(3, &body, &person, 4);
        assert_eq!(a.frame, 3);
        assert!((a.iou - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!(a.offset, Some([-1.0, 0.0]));
        assert_eq!(a.offset_px, Some(1.0));
        assert_eq!((a.body_pixels, a.person_pixels), (4, 4));
        let none = compare(0, &[false; 8], &person, 4);
        assert_eq!((none.iou, none.offset), (0.0, None));
    }
}
