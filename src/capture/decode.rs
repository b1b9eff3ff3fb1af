//! Decoding and checking one frame's files: the RGB image, the parsing map (PNG or REC-MV's .npy), the mask.
//! Sizes are checked from the header before pixels are allocated.

use std::io::Cursor;

use image::{ColorType, DynamicImage, GrayImage, ImageDecoder, ImageFormat, ImageReader, RgbImage};

use super::labels::LabelScheme;
use super::source::{ReadError, Source};
use super::{CaptureError, Problem};

/// What became of one file: its content, a problem with it, or a fatal error for the whole load.
pub(crate) type Decoded<T> = Result<Result<T, Problem>, CaptureError>;

/// A file's bytes, or a problem (missing, unreadable) to report; Err only when the size cap is hit.
pub(crate) fn read_file<'a>(source: &'a Source, rel: &str) -> Decoded<std::borrow::Cow<'a, [u8]>> {
    match source.read(rel) {
        Ok(bytes) => Ok(Ok(bytes)),
        Err(ReadError::Missing) => Ok(Err(Problem::file(rel, "missing"))),
        Err(ReadError::Unreadable(reason)) => Ok(Err(Problem::file(rel, format!("unreadable: {reason}")))),
        Err(ReadError::TooLarge(e)) => Err(e),
    }
}

/// Opens an image, checks its format and size, and returns its decoder.
fn open<'b>(
    rel: &str,
    bytes: &'b [u8],
    allowed: &[ImageFormat],
    size: Option<[u32; 2]>,
) -> Result<impl ImageDecoder + 'b, Problem> {
    let reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Problem::file(rel, format!("unreadable: {e}")))?;
    let format = reader.format();
    if !format.is_some_and(|f| allowed.contains(&f)) {
        let names: Vec<&str> = allowed.iter().map(|f| format_name(*f)).collect();
        let found = format.map_or("an unknown format", format_name);
        return Err(Problem::file(
            rel,
            format!("expected {}, found {found}", names.join(" or ")),
        ));
    }
    let decoder = reader
        .into_decoder()
        .map_err(|e| Problem::file(rel, format!("not a readable image: {e}")))?;
    let (w, h) = decoder.dimensions();
    if let Some([sw, sh]) = size
        && (w, h) != (sw, sh)
    {
        return Err(Problem::file(
            rel,
            format!("size {w}x{h} differs from image_size {sw}x{sh}"),
        ));
    }
    Ok(decoder)
}

fn format_name(f: ImageFormat) -> &'static str {
    match f {
        ImageFormat::Png => "PNG",
        ImageFormat::Jpeg => "JPEG",
        _ => f
            .extensions_str()
            .first()
            .copied()
            .unwrap_or("an unsupported format"),
    }
}

fn decode_all(rel: &str, decoder: impl ImageDecoder) -> Result<DynamicImage, Problem> {
    DynamicImage::from_decoder(decoder).map_err(|e| Problem::file(rel, format!("not a readable image: {e}")))
}

/// A PNG or JPEG frame as RGB (grey or alpha images are converted: only colour matters downstream).
pub(crate) fn rgb_image(rel: &str, bytes: &[u8], size: Option<[u32; 2]>) -> Result<RgbImage, Problem> {
    let decoder = open(rel, bytes, &[ImageFormat::Png, ImageFormat::Jpeg], size)?;
    Ok(match decode_all(rel, decoder)? {
        DynamicImage::ImageRgb8(img) => img,
        other => other.to_rgb8(),
    })
}

/// An 8-bit single-channel PNG parsing map whose values are labels of `scheme`.
pub(crate) fn parsing_png(
    rel: &str,
    bytes: &[u8],
    size: Option<[u32; 2]>,
    scheme: Option<LabelScheme>,
) -> Result<GrayImage, Problem> {
    let decoder = open(rel, bytes, &[ImageFormat::Png], size)?;
    let color = decoder.color_type();
    if color != ColorType::L8 {
        return Err(Problem::file(
            rel,
            format!("a parsing map must be an 8-bit single-channel PNG, found {color:?}"),
        ));
    }
    let DynamicImage::ImageLuma8(map) = decode_all(rel, decoder)? else {
        return Err(Problem::file(
            rel,
            "a parsing map must be an 8-bit single-channel PNG",
        ));
    };
    if let Some(scheme) = scheme {
        check_labels(rel, &map, scheme)?;
    }
    Ok(map)
}

/// The first out-of-scheme value, where it is, and how many pixels are out.
pub(crate) fn check_labels(rel: &str, map: &GrayImage, scheme: LabelScheme) -> Result<(), Problem> {
    let w = map.width() as usize;
    let raw = map.as_raw();
    let Some(first) = raw.iter().position(|&v| !scheme.is_valid(v)) else {
        return Ok(());
    };
    let count = raw.iter().filter(|&&v| !scheme.is_valid(v)).count();
    Err(Problem::file(
        rel,
        format!(
            "value {} at ({}, {}) is not an {} label (0..{}){}",
            raw[first],
            first % w,
            first / w,
            scheme.as_str().to_uppercase(),
            scheme.max_label(),
            if count > 1 {
                format!("; {count} pixels are out of range")
            } else {
                String::new()
            }
        ),
    ))
}

/// A foreground mask PNG. Single-channel masks are kept as stored; others become 255 wherever any
/// channel is non-zero, REC-MV's reading of its RobustVideoMatting masks.
pub(crate) fn mask_png(
    rel: &str,
    bytes: &[u8],
    size: Option<[u32; 2]>,
    binarize: bool,
) -> Result<GrayImage, Problem> {
    let decoder = open(rel, bytes, &[ImageFormat::Png], size)?;
    let img = decode_all(rel, decoder)?;
    let gray = match img {
        DynamicImage::ImageLuma8(g) if !binarize => g,
        other => {
            let rgba = other.to_rgba8();
            // Alpha is ignored: a matte saved as RGBA keeps foreground in the colour channels.
            GrayImage::from_fn(rgba.width(), rgba.height(), |x, y| {
                let p = rgba.get_pixel(x, y).0;
                image::Luma([if p[0] > 0 || p[1] > 0 || p[2] > 0 { 255 } else { 0 }])
            })
        }
    };
    Ok(gray)
}

/// REC-MV's parsing map: an HxW .npy of integer labels (any integer dtype).
pub(crate) fn parsing_npy(
    rel: &str,
    bytes: &[u8],
    size: Option<[u32; 2]>,
    scheme: LabelScheme,
) -> Result<GrayImage, Problem> {
    let array = crate::npy::parse_npy(rel, bytes).map_err(|e| Problem::file(rel, e.to_string()))?;
    let (h, w) = match array.shape.as_slice() {
        [h, w] | [h, w, 1] => (*h, *w),
        other => {
            return Err(Problem::file(
                rel,
                format!("expected an HxW label map, found shape {other:?}"),
            ));
        }
    };
    if let Some([sw, sh]) = size
        && (w, h) != (sw as usize, sh as usize)
    {
        return Err(Problem::file(
            rel,
            format!("size {w}x{h} differs from the images' {sw}x{sh}"),
        ));
    }
    let (Ok(w32), Ok(h32)) = (u32::try_from(w), u32::try_from(h)) else {
        return Err(Problem::file(
            rel,
            format!("shape {:?} is too large", array.shape),
        ));
    };
    let values = array
        .to_i64(rel)
        .map_err(|_| Problem::file(rel, "expected integer labels"))?;
    if let Some(first) = values
        .iter()
        .position(|&v| !(0..scheme.label_count() as i64).contains(&v))
    {
        let count = values
            .iter()
            .filter(|&&v| !(0..scheme.label_count() as i64).contains(&v))
            .count();
        return Err(Problem::file(
            rel,
            format!(
                "value {} at ({}, {}) is not an {} label (0..{}){}",
                values[first],
                first % w.max(1),
                first / w.max(1),
                scheme.as_str().to_uppercase(),
                scheme.max_label(),
                if count > 1 {
                    format!("; {count} pixels are out of range")
                } else {
                    String::new()
                }
            ),
        ));
    }
    let raw: Vec<u8> = values.into_iter().map(|v| v as u8).collect();
    GrayImage::from_raw(w32, h32, raw).ok_or_else(|| Problem::file(rel, "label map does not match its shape"))
}
