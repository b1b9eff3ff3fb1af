//! The contact sheet: a few frames with their parsing labels coloured and the posed body's outline over
//! them, so a person sees at a glance whether the SMPL parameters fit the video.

use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};

use super::CheckError;
use super::agreement::{View, body_silhouette};
use crate::body::BodyModel;
use crate::capture::Capture;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SheetOptions {
    /// Frames shown, evenly spaced over the video (fewer when the capture has fewer).
    pub frames: usize,
    /// Longest side of one tile in pixels; frames are scaled down to it, never up.
    pub tile: u32,
    pub columns: usize,
}

impl Default for SheetOptions {
    fn default() -> Self {
        SheetOptions {
            frames: 6,
            tile: 256,
            columns: 3,
        }
    }
}

/// Pixels between tiles and around the sheet.
const GAP: u32 = 4;
const GAP_COLOUR: Rgb<u8> = Rgb([32, 32, 32]);
/// The body's outline: white with a black outer line, visible over any label colour.
const OUTLINE: Rgb<u8> = Rgb([255, 255, 255]);
const OUTLINE_EDGE: Rgb<u8> = Rgb([0, 0, 0]);
/// Share of the label colour over the frame's own pixels, so the picture stays recognisable.
const LABEL_OPACITY: f32 = 0.6;

/// One colour per label index of both schemes (ATR's 18, LIP's 20), far apart in hue and lightness.
const PALETTE: [[u8; 3]; 20] = [
    [0, 0, 0],
    [128, 0, 0],
    [255, 85, 0],
    [0, 85, 85],
    [0, 0, 255],
    [255, 170, 0],
    [0, 128, 0],
    [170, 0, 170],
    [85, 85, 0],
    [0, 170, 255],
    [255, 0, 85],
    [255, 210, 170],
    [0, 255, 0],
    [170, 255, 0],
    [85, 0, 255],
    [0, 255, 170],
    [170, 170, 85],
    [255, 0, 255],
    [85, 170, 170],
    [170, 85, 0],
];

/// The frames a sheet shows: `count` evenly spaced indices of `n`.
pub fn sheet_frames(n: usize, count: usize) -> Vec<usize> {
    let k = n.min(count.max(1));
    (0..k).map(|i| i * n / k).collect()
}

/// Draws the sheet. The outline is left out of frames whose body cannot be posed (shape coefficients
/// the body model refuses); everything else a loaded capture holds can be drawn.
pub fn contact_sheet(
    capture: &Capture,
    body: &BodyModel,
    options: &SheetOptions,
) -> Result<RgbImage, CheckError> {
    let [w, h] = capture.image_size;
    let scale = (f64::from(options.tile.max(1)) / f64::from(w.max(h).max(1))).min(1.0);
    let (tw, th) = (
        ((f64::from(w) * scale).round() as u32).max(1),
        ((f64::from(h) * scale).round() as u32).max(1),
    );
    let shown = sheet_frames(capture.frames.len(), options.frames);
    let shaped = body.shaped(&capture.body.betas).ok();
    let tiles: Vec<RgbImage> = {
        use rayon::prelude::*;
        shown
            .par_iter()
            .map(|&fi| -> Result<RgbImage, CheckError> {
                let frame = &capture.frames[fi];
                let image = imageops::resize(&frame.image, tw, th, FilterType::Triangle);
                let labels = imageops::resize(&frame.parsing, tw, th, FilterType::Nearest);
                let mut tile = RgbImage::from_fn(tw, th, |x, y| {
                    let base = image.get_pixel(x, y).0;
                    let label = labels.get_pixel(x, y).0[0] as usize;
                    if label == 0 {
                        // Background dimmed, so the person stands out.
                        Rgb(base.map(|c| c / 2))
                    } else {
                        let colour = PALETTE[label % PALETTE.len()];
                        Rgb(std::array::from_fn(|k| {
                            (LABEL_OPACITY * colour[k] as f32 + (1.0 - LABEL_OPACITY) * base[k] as f32) as u8
                        }))
                    }
                });
                if let Some(shaped) = &shaped {
                    let (silhouette, _) =
                        body_silhouette(body, shaped, capture, &capture.camera, fi, View::AsGiven, scale)?;
                    draw_outline(&mut tile, &silhouette);
                }
                Ok(tile)
            })
            .collect::<Result<_, _>>()?
    };
    let columns = options.columns.clamp(1, tiles.len().max(1)) as u32;
    let rows = (tiles.len() as u32).div_ceil(columns).max(1);
    let mut sheet = RgbImage::from_pixel(GAP + columns * (tw + GAP), GAP + rows * (th + GAP), GAP_COLOUR);
    for (i, tile) in tiles.iter().enumerate() {
        let (c, r) = (i as u32 % columns, i as u32 / columns);
        imageops::replace(
            &mut sheet,
            tile,
            i64::from(GAP + c * (tw + GAP)),
            i64::from(GAP + r * (th + GAP)),
        );
    }
    Ok(sheet)
}

/// Marks the silhouette's boundary: its pixels with a 4-neighbour outside it in white, and those
/// outside neighbours in black.
fn draw_outline(tile: &mut RgbImage, silhouette: &[bool]) {
    let (w, h) = (tile.width() as i64, tile.height() as i64);
    if silhouette.len() as i64 != w * h {
        return;
    }
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && silhouette[(y * w + x) as usize];
    for y in 0..h {
        for x in 0..w {
            let neighbours = [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)];
            if inside(x, y) {
                if neighbours.iter().any(|&(a, b)| !inside(a, b)) {
                    tile.put_pixel(x as u32, y as u32, OUTLINE);
                }
            } else if neighbours.iter().any(|&(a, b)| inside(a, b)) {
                tile.put_pixel(x as u32, y as u32, OUTLINE_EDGE);
            }
        }
    }
}

/// Writes the sheet to `path` as PNG (the command line's `--out`).
pub fn save_png(sheet: &RgbImage, path: &std::path::Path) -> Result<(), CheckError> {
    Ok(sheet.save_with_format(path, image::ImageFormat::Png)?)
}

/// The sheet as PNG bytes.
pub fn png_bytes(sheet: &RgbImage) -> Result<Vec<u8>, CheckError> {
    let mut out = std::io::Cursor::new(Vec::new());
    sheet.write_to(&mut out, image::ImageFormat::Png)?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_evenly_spaced() {
        assert_eq!(sheet_frames(60, 6), vec![0, 10, 20, 30, 40, 50]);
        assert_eq!(sheet_frames(2, 6), vec![0, 1]);
        assert_eq!(sheet_frames(0, 6), Vec::<usize>::new());
    }

    #[test]
    fn outline_marks_both_sides_of_the_boundary() {
        let mut tile = RgbImage::new(5, 5);
        let mut s = vec![false; 25];
        for y in 1..4 {
            for x in 1..4 {
                s[y * 5 + x] = true;
            }
        }
        draw_outline(&mut tile, &s);
        assert_eq!(*tile.get_pixel(1, 1), OUTLINE);
        assert_eq!(*tile.get_pixel(2, 2), Rgb([0, 0, 0])); // inside, untouched
        assert_eq!(*tile.get_pixel(0, 2), OUTLINE_EDGE);
        assert_eq!(*tile.get_pixel(0, 0), Rgb([0, 0, 0])); // diagonal only: untouched (black anyway)
        let whites = tile.pixels().filter(|p| **p == OUTLINE).count();
        assert_eq!(whites, 8);
    }
}
