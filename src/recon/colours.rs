//! Garment colours from the video: each vertex's colour is the per-channel median of the pixels it lands on
//! in the frames where the z-buffer (all garments and the body) shows it and the parsing map labels it.
//!
//! The median keeps a few wrong samples (a sleeve's edge sliding over the background, a parsing map's
//! ragged border) from tinting the colour, as a mean would. Vertices never seen (the inside of a garment,
//! the back when the person never turns) take their seen neighbours' colour, spread along the mesh edges.

use rayon::prelude::*;

use super::pipeline::ReconError;
use super::progress::CancelToken;
use crate::capture::Capture;
use crate::export::Sequence;
use crate::render::{MeshView, RasterOptions, rasterize_many};

/// Frames sampled at most, spread over the video: past a few dozen views the median no longer moves.
pub const MAX_FRAMES: usize = 60;
/// How much nearer than a vertex (metres) the drawn surface at its pixel may be and still count as the
/// vertex itself: the surface's sag across one pixel, far less than a sleeve's distance to the torso.
const DEPTH_TOLERANCE: f32 = 0.01;
/// Frames rendered between progress reports and cancel checks.
const CHUNK: usize = 8;
/// The colour of a garment no frame shows at all: a neutral mid grey.
const UNSEEN: [u8; 3] = [160, 160, 160];

/// One observation: garment, vertex, the pixel's colour.
type Sample = (u32, u32, [u8; 3]);

/// Each garment's sRGB colour per vertex, from `frames` of `capture` with the garments posed as in
/// `sequence` and the body as in `bodies` (it occludes). `progress` gets the fraction done.
pub fn vertex_colours(
    capture: &Capture,
    sequence: &Sequence,
    bodies: &[Vec<[f32; 3]>],
    body_faces: &[[u32; 3]],
    frames: &[usize],
    cancel: &CancelToken,
    progress: &dyn Fn(f64),
) -> Result<Vec<Vec<[u8; 3]>>, ReconError> {
    let mut samples: Vec<Vec<Vec<[u8; 3]>>> = sequence
        .garments
        .iter()
        .map(|g| vec![Vec::new(); g.canonical.len()])
        .collect();
    let usable: Vec<usize> = frames
        .iter()
        .copied()
        .filter(|&f| f < capture.frames.len() && f < bodies.len() && f < sequence.frame_count())
        .collect();
    for (done, chunk) in usable.chunks(CHUNK).enumerate() {
        if cancel.is_cancelled() {
            return Err(ReconError::Cancelled);
        }
        let seen: Vec<Vec<Sample>> = chunk
            .par_iter()
            .map(|&f| frame_samples(capture, sequence, &bodies[f], body_faces, f))
            .collect();
        for (g, v, rgb) in seen.into_iter().flatten() {
            samples[g as usize][v as usize].push(rgb);
        }
        progress(((done + 1) * CHUNK).min(usable.len()) as f64 / usable.len().max(1) as f64);
    }
    Ok(sequence
        .garments
        .iter()
        .zip(samples)
        .map(|(g, s)| {
            let known: Vec<Option<[u8; 3]>> = s.into_iter().map(median).collect();
            fill_unseen(known, &g.faces)
        })
        .collect())
}

/// Every garment vertex frame `f` shows, with the colour of its pixel.
fn frame_samples(
    capture: &Capture,
    sequence: &Sequence,
    body: &[[f32; 3]],
    body_faces: &[[u32; 3]],
    f: usize,
) -> Vec<Sample> {
    let [w, h] = capture.image_size.map(|s| s as usize);
    let screen =
        |points: &[[f32; 3]]| -> Vec<[f32; 3]> { points.iter().map(|&p| capture.camera.screen(p)).collect() };
    let mut screens: Vec<Vec<[f32; 3]>> = sequence.garments.iter().map(|g| screen(&g.frames[f])).collect();
    screens.push(screen(body));
    let meshes: Vec<MeshView> = screens
        .iter()
        .zip(
            sequence
                .garments
                .iter()
                .map(|g| g.faces.as_slice())
                .chain([body_faces]),
        )
        .map(|(s, faces)| (s.as_slice(), faces))
        .collect();
    // One thread per frame: frames already run in parallel.
    let options = RasterOptions {
        parallel: false,
        ..RasterOptions::default()
    };
    // A frame that cannot be rendered (too large an image) gives no samples rather than failing the run.
    let Ok(raster) = rasterize_many(&meshes, w, h, &options) else {
        return Vec::new();
    };
    let frame = &capture.frames[f];
    let mut out = Vec::new();
    for (g, garment) in sequence.garments.iter().enumerate() {
        let labels = capture.scheme.garment_labels(garment.garment_type);
        for (v, &[u, y, z]) in screens[g].iter().enumerate() {
            if !(u.is_finite() && y.is_finite() && z.is_finite() && z > options.near) {
                continue;
            }
            let (px, py) = (u.round() as i64, y.round() as i64);
            let Some(i) = raster.index(px, py) else {
                continue;
            };
            // The garment itself is drawn there, and nothing (body, another garment, its own other side)
            // lies in front of the vertex.
            if raster.mesh[i] != g as u32 || raster.depth[i] < z - DEPTH_TOLERANCE {
                continue;
            }
            // Checked reads: a capture's maps are validated to its image size, but a frame that is not
            // must cost its samples, never the run.
            let (px, py) = (px as u32, py as u32);
            let (Some(label), Some(rgb)) = (
                frame.parsing.get_pixel_checked(px, py),
                frame.image.get_pixel_checked(px, py),
            ) else {
                continue;
            };
            if !labels.contains(&label[0]) {
                continue;
            }
            out.push((g as u32, v as u32, rgb.0));
        }
    }
    out
}

/// The per-channel median of the samples (the lower middle one of an even count), `None` without any.
fn median(mut samples: Vec<[u8; 3]>) -> Option<[u8; 3]> {
    if samples.is_empty() {
        return None;
    }
    let mid = (samples.len() - 1) / 2;
    Some(std::array::from_fn(|c| {
        let (_, m, _) = samples.select_nth_unstable_by_key(mid, |s| s[c]);
        m[c]
    }))
}

/// Unseen vertices take the mean of their already coloured neighbours, ring by ring outwards from the seen
/// ones; a part no frame shows and no edge reaches takes the garment's median colour.
fn fill_unseen(mut colours: Vec<Option<[u8; 3]>>, faces: &[[u32; 3]]) -> Vec<[u8; 3]> {
    let n = colours.len();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    for f in faces {
        for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
            if (a as usize) < n && (b as usize) < n {
                neighbours[a as usize].push(b);
                neighbours[b as usize].push(a);
            }
        }
    }
    for list in &mut neighbours {
        list.sort_unstable();
        list.dedup();
    }
    loop {
        let ring: Vec<(usize, [u8; 3])> = (0..n)
            .filter(|&v| colours[v].is_none())
            .filter_map(|v| {
                let known: Vec<[u8; 3]> = neighbours[v]
                    .iter()
                    .filter_map(|&u| colours[u as usize])
                    .collect();
                (!known.is_empty()).then(|| {
                    let mean = |c: usize| {
                        let sum: u32 = known.iter().map(|k| k[c] as u32).sum();
                        ((sum + known.len() as u32 / 2) / known.len() as u32) as u8
                    };
                    (v, [mean(0), mean(1), mean(2)])
                })
            })
            .collect();
        if ring.is_empty() {
            break;
        }
        for (v, c) in ring {
            colours[v] = Some(c);
        }
    }
    let overall = median(colours.iter().flatten().copied().collect()).unwrap_or(UNSEEN);
    colours.into_iter().map(|c| c.unwrap_or(overall)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_ignores_a_minority_of_outliers() {
        let samples = vec![
            [200, 10, 10],
            [0, 255, 255],
            [198, 12, 9],
            [202, 11, 250],
            [199, 9, 11],
        ];
        assert_eq!(median(samples), Some([199, 11, 11]));
        assert_eq!(median(Vec::new()), None);
    }

    #[test]
    fn unseen_vertices_take_their_neighbours_colour() {
        // A strip 0-1-2-3-4 of triangles; vertex 5 is on no face.
        let faces = [[0, 1, 2], [1, 3, 2], [2, 3, 4]];
        let colours = vec![Some([100, 0, 0]), Some([200, 0, 0]), None, None, None, None];
        let filled = fill_unseen(colours, &faces);
        // First ring: 2 sees 0 and 1, 3 sees 1; second ring: 4 sees 2 and 3.
        assert_eq!(filled[2], [150, 0, 0]);
        assert_eq!(filled[3], [200, 0, 0]);
        assert_eq!(filled[4], [175, 0, 0]);
        // Unreachable: the median of the rest (100, 150, 175, 200, 200).
        assert_eq!(filled[5], [175, 0, 0]);
    }
}
