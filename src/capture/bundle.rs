//! The recmv capture bundle: capture.json ("recmv-capture/1") with frames, parsing maps and masks as PNGs.
//! capture.json is walked by hand rather than by serde so that every problem is reported, not the first.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, GrayImage, ImageEncoder, RgbImage};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::{Map, Value};

use super::decode;
use super::labels::LabelScheme;
use super::source::{Source, check_relative_path, normalize};
use super::{
    BodyModelId, BodySpec, Capture, CaptureError, CaptureFormat, CurveLabel, Frame, Limits, MAX_IMAGE_SIDE,
    Problem, check_decoded_size, trans_problem,
};
use crate::camera::Camera;
use crate::garment::GarmentType;

pub(crate) const FORMAT: &str = "recmv-capture/1";
const FILE: &str = "capture.json";

const TOP_KEYS: &[&str] = &[
    "format",
    "fps",
    "image_size",
    "camera",
    "body",
    "parsing",
    "garments",
    "frames",
];
const CAMERA_KEYS: &[&str] = &["fx", "fy", "cx", "cy", "world_to_camera"];
const BODY_KEYS: &[&str] = &["model", "betas"];
const PARSING_KEYS: &[&str] = &["scheme"];
const FRAME_KEYS: &[&str] = &["image", "parsing", "mask", "pose", "trans", "curve_labels"];
const CURVE_KEYS: &[&str] = &["label", "points"];

/// Collects capture.json problems while walking the document; every accessor returns None on a problem.
pub(super) struct Walker {
    file: String,
    pub(super) problems: Vec<Problem>,
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

impl Walker {
    pub(super) fn new(file: &str) -> Self {
        Walker {
            file: file.to_string(),
            problems: Vec::new(),
        }
    }

    /// A problem at `field`; the empty field is the document itself.
    fn problem(&mut self, field: &str, message: impl Into<String>) {
        if field.is_empty() {
            self.problems.push(Problem::file(&self.file, message));
        } else {
            self.problems.push(Problem::field(&self.file, field, message));
        }
    }

    /// An object, with unknown keys reported (a misspelt optional key would otherwise be silently ignored).
    pub(super) fn object<'a>(
        &mut self,
        v: &'a Value,
        field: &str,
        allowed: Option<&[&str]>,
    ) -> Option<&'a Map<String, Value>> {
        let Some(map) = v.as_object() else {
            self.problem(field, format!("expected an object, found {}", kind(v)));
            return None;
        };
        for key in map.keys() {
            if let Some(allowed) = allowed
                && !allowed.contains(&key.as_str())
            {
                self.problem(
                    &join(field, key),
                    format!("unknown field; expected one of {}", allowed.join(", ")),
                );
            }
        }
        Some(map)
    }

    pub(super) fn required<'a>(
        &mut self,
        map: &'a Map<String, Value>,
        prefix: &str,
        key: &str,
    ) -> Option<&'a Value> {
        let v = map.get(key);
        if v.is_none() {
            self.problem(&join(prefix, key), "missing");
        }
        v
    }

    fn string<'a>(&mut self, v: &'a Value, field: &str) -> Option<&'a str> {
        let s = v.as_str();
        if s.is_none() {
            self.problem(field, format!("expected a string, found {}", kind(v)));
        }
        s
    }

    fn path(&mut self, v: &Value, field: &str) -> Option<String> {
        let s = self.string(v, field)?;
        match check_relative_path(s) {
            Ok(()) => Some(normalize(s)),
            Err(message) => {
                self.problem(field, message);
                None
            }
        }
    }

    fn number(&mut self, v: &Value, field: &str) -> Option<f64> {
        let n = v.as_f64();
        if n.is_none() {
            self.problem(field, format!("expected a number, found {}", kind(v)));
        }
        n
    }

    /// A number that must be finite once stored as f32 (JSON's 1e39 is finite as f64, infinite as f32).
    fn f32(&mut self, v: &Value, field: &str) -> Option<f32> {
        let n = self.number(v, field)?;
        let x = n as f32;
        if !x.is_finite() {
            self.problem(field, format!("{v} is not a finite 32-bit number"));
            return None;
        }
        Some(x)
    }

    fn finite_f64(&mut self, v: &Value, field: &str) -> Option<f64> {
        // serde_json refuses NaN, infinities and out-of-range literals, so any f64 it gives is finite.
        self.number(v, field)
    }

    fn f32_array<const N: usize>(&mut self, v: &Value, field: &str) -> Option<[f32; N]> {
        let Some(items) = v.as_array() else {
            self.problem(
                field,
                format!("expected an array of {N} numbers, found {}", kind(v)),
            );
            return None;
        };
        if items.len() != N {
            self.problem(field, format!("expected {N} numbers, found {}", items.len()));
            return None;
        }
        let mut out = [0.0f32; N];
        let mut ok = true;
        for (i, item) in items.iter().enumerate() {
            match self.f32(item, &format!("{field}[{i}]")) {
                Some(x) => out[i] = x,
                None => ok = false,
            }
        }
        ok.then_some(out)
    }
}

/// What capture.json says about one frame; None where the field was wrong (already reported).
struct FrameSpec {
    image: Option<String>,
    parsing: Option<String>,
    mask: Option<String>,
    pose: Option<[f32; 72]>,
    trans: Option<[f32; 3]>,
    curve_labels: Option<Vec<CurveLabel>>,
}

struct Header {
    fps: Option<f32>,
    image_size: Option<[u32; 2]>,
    camera: Option<Camera>,
    body: Option<BodySpec>,
    scheme: Option<LabelScheme>,
    garments: Option<Vec<GarmentType>>,
    frames: Option<Vec<FrameSpec>>,
}

fn walk(value: &Value, limits: &Limits) -> (Header, Vec<Problem>) {
    let mut w = Walker::new(FILE);
    let mut header = Header {
        fps: None,
        image_size: None,
        camera: None,
        body: None,
        scheme: None,
        garments: None,
        frames: None,
    };
    let Some(top) = w.object(value, "", Some(TOP_KEYS)) else {
        return (header, w.problems);
    };
    if let Some(v) = w.required(top, "", "format")
        && let Some(s) = w.string(v, "format")
        && s != FORMAT
    {
        w.problem("format", format!("unknown format {s:?}; expected \"{FORMAT}\""));
    }
    if let Some(v) = w.required(top, "", "fps")
        && let Some(fps) = w.f32(v, "fps")
    {
        if fps > 0.0 && fps <= 1000.0 {
            header.fps = Some(fps);
        } else {
            w.problem(
                "fps",
                format!("{fps} is not a frame rate (expected 0 < fps <= 1000)"),
            );
        }
    }
    if let Some(v) = w.required(top, "", "image_size") {
        header.image_size = image_size(&mut w, v);
    }
    if let Some(v) = w.required(top, "", "camera") {
        header.camera = camera(&mut w, v);
    }
    if let Some(v) = w.required(top, "", "body") {
        header.body = body(&mut w, v);
    }
    if let Some(v) = w.required(top, "", "parsing")
        && let Some(map) = w.object(v, "parsing", Some(PARSING_KEYS))
        && let Some(s) = w.required(map, "parsing", "scheme")
        && let Some(s) = w.string(s, "parsing.scheme")
    {
        match s.parse::<LabelScheme>() {
            Ok(scheme) => header.scheme = Some(scheme),
            Err(e) => w.problem("parsing.scheme", e.to_string()),
        }
    }
    if let Some(v) = w.required(top, "", "garments") {
        header.garments = garments(&mut w, v);
    }
    if let Some(v) = w.required(top, "", "frames") {
        header.frames = frames(&mut w, v, limits);
    }
    (header, w.problems)
}

fn image_size(w: &mut Walker, v: &Value) -> Option<[u32; 2]> {
    let items = v.as_array().filter(|a| a.len() == 2);
    let Some(items) = items else {
        w.problem("image_size", format!("expected [width, height], found {v}"));
        return None;
    };
    let mut out = [0u32; 2];
    for (i, item) in items.iter().enumerate() {
        match item
            .as_u64()
            .filter(|&n| (1..=MAX_IMAGE_SIDE as u64).contains(&n))
        {
            Some(n) => out[i] = n as u32,
            None => {
                w.problem(
                    &format!("image_size[{i}]"),
                    format!("expected a whole number of pixels in 1..={MAX_IMAGE_SIDE}, found {item}"),
                );
                return None;
            }
        }
    }
    Some(out)
}

fn camera(w: &mut Walker, v: &Value) -> Option<Camera> {
    let map = w.object(v, "camera", Some(CAMERA_KEYS))?;
    let mut intr = [0.0f64; 4];
    let mut ok = true;
    for (i, key) in ["fx", "fy", "cx", "cy"].into_iter().enumerate() {
        let field = format!("camera.{key}");
        match w
            .required(map, "camera", key)
            .and_then(|v| w.finite_f64(v, &field))
        {
            Some(x) => intr[i] = x,
            None => ok = false,
        }
    }
    let matrix = match map.get("world_to_camera") {
        None => None,
        Some(m) => {
            let rows = m.as_array().filter(|r| r.len() == 4);
            let Some(rows) = rows else {
                w.problem(
                    "camera.world_to_camera",
                    "expected a 4x4 array of numbers (row-major)",
                );
                return None;
            };
            let mut out = [[0.0f64; 4]; 4];
            for (r, row) in rows.iter().enumerate() {
                let field = format!("camera.world_to_camera[{r}]");
                let Some(cols) = row.as_array().filter(|c| c.len() == 4) else {
                    w.problem(&field, format!("expected 4 numbers, found {}", row));
                    ok = false;
                    continue;
                };
                for (c, x) in cols.iter().enumerate() {
                    match w.finite_f64(x, &format!("{field}[{c}]")) {
                        Some(x) => out[r][c] = x,
                        None => ok = false,
                    }
                }
            }
            Some(out)
        }
    };
    if !ok {
        return None;
    }
    let [fx, fy, cx, cy] = intr;
    let result = match matrix {
        Some(m) => Camera::from_world_to_camera_4x4(fx, fy, cx, cy, m),
        None => {
            let c = Camera::identity(fx, fy, cx, cy);
            c.validate().map(|()| c)
        }
    };
    match result {
        Ok(c) => Some(c),
        Err(e) => {
            w.problem(&format!("camera.{}", e.field()), super::camera_message(&e));
            None
        }
    }
}

fn body(w: &mut Walker, v: &Value) -> Option<BodySpec> {
    let map = w.object(v, "body", Some(BODY_KEYS))?;
    let model = w
        .required(map, "body", "model")
        .and_then(|m| w.string(m, "body.model"))
        .and_then(|s| match s.parse::<BodyModelId>() {
            Ok(m) => Some(m),
            Err(e) => {
                w.problem("body.model", e.to_string());
                None
            }
        });
    let betas = w
        .required(map, "body", "betas")
        .and_then(|b| w.f32_array::<10>(b, "body.betas"));
    Some(BodySpec {
        model: model?,
        betas: betas?,
    })
}

fn garments(w: &mut Walker, v: &Value) -> Option<Vec<GarmentType>> {
    let Some(items) = v.as_array() else {
        w.problem(
            "garments",
            format!("expected an array of garment types, found {}", kind(v)),
        );
        return None;
    };
    let mut out = Vec::new();
    let mut ok = true;
    for (i, item) in items.iter().enumerate() {
        let field = format!("garments[{i}]");
        match w.string(item, &field).map(str::parse::<GarmentType>) {
            Some(Ok(g)) => out.push(g),
            Some(Err(e)) => {
                w.problem(&field, e.to_string());
                ok = false;
            }
            None => ok = false,
        }
    }
    ok.then_some(out)
}

fn frames(w: &mut Walker, v: &Value, limits: &Limits) -> Option<Vec<FrameSpec>> {
    let Some(items) = v.as_array() else {
        w.problem("frames", format!("expected an array, found {}", kind(v)));
        return None;
    };
    if items.len() < 2 {
        w.problem(
            "frames",
            format!("expected at least 2 frames, found {}", items.len()),
        );
    }
    if items.len() > limits.max_frames {
        // Not walked further: the count alone refuses it, and walking would cost time for nothing.
        w.problem(
            "frames",
            format!(
                "{} frames is over the limit of {}",
                items.len(),
                limits.max_frames
            ),
        );
        return None;
    }
    let specs = items
        .iter()
        .enumerate()
        .map(|(i, item)| frame(w, item, i))
        .collect();
    Some(specs)
}

fn frame(w: &mut Walker, v: &Value, i: usize) -> FrameSpec {
    let prefix = format!("frames[{i}]");
    let mut spec = FrameSpec {
        image: None,
        parsing: None,
        mask: None,
        pose: None,
        trans: None,
        curve_labels: Some(Vec::new()),
    };
    let Some(map) = w.object(v, &prefix, Some(FRAME_KEYS)) else {
        spec.curve_labels = None;
        return spec;
    };
    spec.image = w
        .required(map, &prefix, "image")
        .and_then(|p| w.path(p, &join(&prefix, "image")));
    spec.parsing = w
        .required(map, &prefix, "parsing")
        .and_then(|p| w.path(p, &join(&prefix, "parsing")));
    if let Some(m) = map.get("mask") {
        spec.mask = w.path(m, &join(&prefix, "mask"));
    }
    spec.pose = w
        .required(map, &prefix, "pose")
        .and_then(|p| w.f32_array::<72>(p, &join(&prefix, "pose")));
    spec.trans = w
        .required(map, &prefix, "trans")
        .and_then(|t| w.f32_array::<3>(t, &join(&prefix, "trans")));
    if let Some(t) = spec.trans
        && let Some(message) = trans_problem(t)
    {
        w.problem(&join(&prefix, "trans"), message);
        spec.trans = None;
    }
    if let Some(c) = map.get("curve_labels") {
        spec.curve_labels = curve_labels(w, c, &join(&prefix, "curve_labels"), true);
    }
    spec
}

/// A list of {label, points}. `strict` refuses other keys; LabelMe files carry several (shape_type,
/// group_id, flags) that mean nothing here.
pub(super) fn curve_labels(w: &mut Walker, v: &Value, field: &str, strict: bool) -> Option<Vec<CurveLabel>> {
    let Some(items) = v.as_array() else {
        w.problem(field, format!("expected an array, found {}", kind(v)));
        return None;
    };
    let mut out = Vec::new();
    let mut ok = true;
    for (i, item) in items.iter().enumerate() {
        let prefix = format!("{field}[{i}]");
        let Some(map) = w.object(item, &prefix, strict.then_some(CURVE_KEYS)) else {
            ok = false;
            continue;
        };
        let label = w
            .required(map, &prefix, "label")
            .and_then(|l| w.string(l, &join(&prefix, "label")))
            .map(str::to_string);
        let points = w.required(map, &prefix, "points").and_then(|p| {
            let pfield = join(&prefix, "points");
            let Some(list) = p.as_array() else {
                w.problem(&pfield, format!("expected an array of [x, y], found {}", kind(p)));
                return None;
            };
            let pts: Vec<Option<[f32; 2]>> = list
                .iter()
                .enumerate()
                .map(|(j, xy)| w.f32_array::<2>(xy, &format!("{pfield}[{j}]")))
                .collect();
            pts.into_iter().collect::<Option<Vec<_>>>()
        });
        match (label, points) {
            (Some(label), Some(points)) => out.push(CurveLabel { label, points }),
            _ => ok = false,
        }
    }
    ok.then_some(out)
}

/// One frame's decoded files and the problems found in them.
struct FrameFiles {
    image: Option<RgbImage>,
    parsing: Option<GrayImage>,
    mask: Option<GrayImage>,
    problems: Vec<Problem>,
}

fn decode_frame(
    source: &Source,
    spec: &FrameSpec,
    size: Option<[u32; 2]>,
    scheme: Option<LabelScheme>,
) -> Result<FrameFiles, CaptureError> {
    let mut out = FrameFiles {
        image: None,
        parsing: None,
        mask: None,
        problems: Vec::new(),
    };
    if let Some(rel) = &spec.image {
        match decode::read_file(source, rel)?.and_then(|b| decode::rgb_image(rel, &b, size)) {
            Ok(img) => out.image = Some(img),
            Err(p) => out.problems.push(p),
        }
    }
    if let Some(rel) = &spec.parsing {
        match decode::read_file(source, rel)?.and_then(|b| decode::parsing_png(rel, &b, size, scheme)) {
            Ok(map) => out.parsing = Some(map),
            Err(p) => out.problems.push(p),
        }
    }
    if let Some(rel) = &spec.mask {
        match decode::read_file(source, rel)?.and_then(|b| decode::mask_png(rel, &b, size, false)) {
            Ok(mask) => out.mask = Some(mask),
            Err(p) => out.problems.push(p),
        }
    }
    Ok(out)
}

pub(super) fn load(source: &Source, limits: &Limits) -> Result<Capture, CaptureError> {
    let bytes = match decode::read_file(source, FILE)? {
        Ok(b) => b,
        Err(p) => return Err(CaptureError::Invalid(vec![p])),
    };
    let value: Value = serde_json::from_slice(&bytes)
        .map_err(|e| CaptureError::Invalid(vec![Problem::file(FILE, format!("not valid JSON: {e}"))]))?;
    let (header, mut problems) = walk(&value, limits);
    let specs = header.frames.unwrap_or_default();
    if let Some(size) = header.image_size {
        let masks = specs.iter().any(|s| s.mask.is_some());
        check_decoded_size(specs.len(), size, masks, limits)?;
    }
    // With capture.json already wrong the result is an error whatever the files hold: keep only their
    // problems, not their pixels.
    let keep_pixels = problems.is_empty() && header.image_size.is_some();
    let decoded: Vec<FrameFiles> = specs
        .par_iter()
        .map(|spec| {
            decode_frame(source, spec, header.image_size, header.scheme).map(|mut f| {
                if !keep_pixels {
                    f.image = None;
                    f.parsing = None;
                    f.mask = None;
                }
                f
            })
        })
        .collect::<Result<_, _>>()?;
    for f in &decoded {
        problems.extend(f.problems.iter().cloned());
    }
    let (Some(fps), Some(image_size), Some(camera), Some(body), Some(scheme), Some(garments)) = (
        header.fps,
        header.image_size,
        header.camera,
        header.body,
        header.scheme,
        header.garments,
    ) else {
        return Err(CaptureError::Invalid(problems));
    };
    if !problems.is_empty() {
        return Err(CaptureError::Invalid(problems));
    }
    let mut frames = Vec::with_capacity(specs.len());
    for (index, (spec, files)) in specs.into_iter().zip(decoded).enumerate() {
        // Every None below came with a problem, so with none reported all are present.
        let (Some(image), Some(parsing), Some(pose), Some(trans), Some(curve_labels)) = (
            files.image,
            files.parsing,
            spec.pose,
            spec.trans,
            spec.curve_labels,
        ) else {
            return Err(CaptureError::Invalid(vec![Problem::field(
                FILE,
                format!("frames[{index}]"),
                "incomplete frame",
            )]));
        };
        frames.push(Frame {
            index,
            image,
            parsing,
            mask: files.mask,
            pose,
            trans,
            curve_labels,
        });
    }
    Ok(Capture {
        fps,
        image_size,
        camera,
        body,
        scheme,
        garments,
        frames,
        format: CaptureFormat::Bundle,
    })
}

#[derive(Serialize)]
struct JsonOut<'a> {
    format: &'static str,
    fps: f32,
    image_size: [u32; 2],
    camera: CameraOut,
    body: BodyOut,
    parsing: ParsingOut,
    garments: &'a [GarmentType],
    frames: Vec<FrameOut<'a>>,
}

#[derive(Serialize)]
struct CameraOut {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    world_to_camera: [[f64; 4]; 4],
}

#[derive(Serialize)]
struct BodyOut {
    model: BodyModelId,
    betas: [f32; 10],
}

#[derive(Serialize)]
struct ParsingOut {
    scheme: LabelScheme,
}

#[derive(Serialize)]
struct FrameOut<'a> {
    image: String,
    parsing: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    mask: Option<String>,
    #[serde(serialize_with = "serialize_pose")]
    pose: &'a [f32; 72],
    trans: [f32; 3],
    #[serde(skip_serializing_if = "<[CurveLabel]>::is_empty")]
    curve_labels: &'a [CurveLabel],
}

// serde implements Serialize for arrays only up to 32 elements.
fn serialize_pose<S: serde::Serializer>(pose: &&[f32; 72], s: S) -> Result<S::Ok, S::Error> {
    pose.as_slice().serialize(s)
}

fn write_error(path: &Path) -> impl Fn(std::io::Error) -> CaptureError + '_ {
    move |source| CaptureError::Write {
        path: path.display().to_string(),
        source,
    }
}

fn write_png(path: &Path, data: &[u8], w: u32, h: u32, color: ExtendedColorType) -> Result<(), CaptureError> {
    let file = File::create(path).map_err(write_error(path))?;
    let mut out = BufWriter::new(file);
    // Fast compression: the bundle is an interchange format, and encoding dominates write time.
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(data, w, h, color)
        .map_err(|e| CaptureError::Write {
            path: path.display().to_string(),
            source: std::io::Error::other(e),
        })?;
    out.flush().map_err(write_error(path))
}

/// Writes `capture` as a bundle folder (capture.json, frames/, parsing/, masks/) that `load` reads back
/// to the same data. PNGs are encoded in parallel on the caller's rayon pool.
pub fn write_bundle(capture: &Capture, dir: &Path) -> Result<(), CaptureError> {
    for sub in ["frames", "parsing"] {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d).map_err(write_error(&d))?;
    }
    if capture.frames.iter().any(|f| f.mask.is_some()) {
        let d = dir.join("masks");
        std::fs::create_dir_all(&d).map_err(write_error(&d))?;
    }
    let names: Vec<(String, String, Option<String>)> = (0..capture.frames.len())
        .map(|i| {
            (
                format!("frames/{i:06}.png"),
                format!("parsing/{i:06}.png"),
                capture.frames[i]
                    .mask
                    .as_ref()
                    .map(|_| format!("masks/{i:06}.png")),
            )
        })
        .collect();
    capture
        .frames
        .par_iter()
        .zip(names.par_iter())
        .try_for_each(|(frame, (image, parsing, mask))| {
            let img = &frame.image;
            write_png(
                &dir.join(image),
                img.as_raw(),
                img.width(),
                img.height(),
                ExtendedColorType::Rgb8,
            )?;
            let p = &frame.parsing;
            write_png(
                &dir.join(parsing),
                p.as_raw(),
                p.width(),
                p.height(),
                ExtendedColorType::L8,
            )?;
            if let (Some(m), Some(name)) = (&frame.mask, mask) {
                write_png(
                    &dir.join(name),
                    m.as_raw(),
                    m.width(),
                    m.height(),
                    ExtendedColorType::L8,
                )?;
            }
            Ok::<(), CaptureError>(())
        })?;
    let c = &capture.camera;
    let json = JsonOut {
        format: FORMAT,
        fps: capture.fps,
        image_size: capture.image_size,
        camera: CameraOut {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            world_to_camera: c.world_to_camera_4x4(),
        },
        body: BodyOut {
            model: capture.body.model,
            betas: capture.body.betas,
        },
        parsing: ParsingOut {
            scheme: capture.scheme,
        },
        garments: &capture.garments,
        frames: capture
            .frames
            .iter()
            .zip(names)
            .map(|(f, (image, parsing, mask))| FrameOut {
                image,
                parsing,
                mask,
                pose: &f.pose,
                trans: f.trans,
                curve_labels: &f.curve_labels,
            })
            .collect(),
    };
    let path = dir.join(FILE);
    let text = serde_json::to_vec_pretty(&json).map_err(|e| CaptureError::Write {
        path: path.display().to_string(),
        source: std::io::Error::other(e),
    })?;
    std::fs::write(&path, text).map_err(write_error(&path))
}
