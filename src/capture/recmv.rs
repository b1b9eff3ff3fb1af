//! REC-MV's dataset layout: imgs/, masks/, parsing_SCH_ATR/*.npy, featurelines/*.json, smpl_rec.npz, camera.npz.
//! Frames are numbered files; as in REC-MV, the number must equal the position.

use std::collections::BTreeMap;
use std::io::Cursor;

use image::{GrayImage, ImageReader, RgbImage};
use rayon::prelude::*;
use serde_json::Value;

use super::bundle::{Walker, curve_labels};
use super::decode;
use super::labels::LabelScheme;
use super::source::Source;
use super::{
    BodyModelId, BodySpec, Capture, CaptureError, CaptureFormat, CurveLabel, Frame, Limits, Problem,
    camera_message, check_decoded_size, trans_problem,
};
use crate::camera::Camera;

/// REC-MV's videos carry no frame rate; its sequences are 30 fps captures.
const DEFAULT_FPS: f32 = 30.0;
/// smpl_rec.npz holds F x 72 poses; 64 MiB is over 100,000 frames in f64.
const MAX_SMPL_NPZ_BYTES: u64 = 64 << 20;
const IMGS: &str = "imgs";
const PARSING: &str = "parsing_SCH_ATR";
const MASKS: &str = "masks";
const FEATURELINES: &str = "featurelines";

/// Files of `dir` named `<number>.<ext>` by number. Other names (REC-MV's `000000_rect.txt`,
/// `mask_parsing_000000.npy`) are not frames and are skipped.
fn numbered_files(
    source: &Source,
    dir: &str,
    exts: &[&str],
    problems: &mut Vec<Problem>,
) -> BTreeMap<usize, String> {
    let mut out = BTreeMap::new();
    for name in source.list(dir) {
        let Some((stem, ext)) = name.rsplit_once('.') else {
            continue;
        };
        if stem.is_empty()
            || !stem.bytes().all(|b| b.is_ascii_digit())
            || !exts.contains(&ext.to_ascii_lowercase().as_str())
        {
            continue;
        }
        let Ok(index) = stem.parse::<usize>() else {
            continue;
        };
        let path = format!("{dir}/{name}");
        if let Some(previous) = out.insert(index, path.clone()) {
            problems.push(Problem::file(
                &path,
                format!("frame {index} also has {previous}; keep one file per frame"),
            ));
        }
    }
    out
}

struct Smpl {
    poses: Vec<[f32; 72]>,
    trans: Vec<[f32; 3]>,
    betas: Option<[f32; 10]>,
    model: Option<BodyModelId>,
}

const SMPL: &str = "smpl_rec.npz";

fn read_smpl(source: &Source, problems: &mut Vec<Problem>) -> Result<Option<Smpl>, CaptureError> {
    let bytes = match decode::read_file(source, SMPL)? {
        Ok(b) => b,
        Err(p) => {
            problems.push(p);
            return Ok(None);
        }
    };
    let arrays = match crate::npy::read_npz(Cursor::new(&*bytes), MAX_SMPL_NPZ_BYTES) {
        Ok(a) => a,
        Err(e) => {
            problems.push(Problem::file(SMPL, e.to_string()));
            return Ok(None);
        }
    };
    let mut smpl = Smpl {
        poses: Vec::new(),
        trans: Vec::new(),
        betas: None,
        model: Some(BodyModelId::SmplNeutral),
    };
    let mut field = |key: &str, message: String| problems.push(Problem::field(SMPL, key, message));

    let finite_rows = |key: &str, width: usize, values: &[f64], field: &mut dyn FnMut(&str, String)| {
        let rows: Vec<Vec<f32>> = values
            .chunks_exact(width)
            .map(|c| c.iter().map(|&x| x as f32).collect())
            .collect();
        if let Some(bad) = rows.iter().position(|r| r.iter().any(|x| !x.is_finite())) {
            field(&format!("{key}[{bad}]"), "has a non-finite value".into());
            return None;
        }
        Some(rows)
    };

    match arrays.get("poses") {
        None => field("poses", "missing".into()),
        Some(a) => {
            let ok_shape = matches!(a.shape.as_slice(), [_, 24, 3] | [_, 72]);
            match (ok_shape, a.to_f64("poses")) {
                (false, _) => field(
                    "poses",
                    format!("expected shape (F, 24, 3) or (F, 72), found {:?}", a.shape),
                ),
                (true, Err(e)) => field("poses", e.to_string()),
                (true, Ok(v)) => {
                    if let Some(rows) = finite_rows("poses", 72, &v, &mut field) {
                        smpl.poses = rows.into_iter().map(|r| std::array::from_fn(|i| r[i])).collect();
                    }
                }
            }
        }
    }
    match arrays.get("trans") {
        None => field("trans", "missing".into()),
        Some(a) => match (matches!(a.shape.as_slice(), [_, 3]), a.to_f64("trans")) {
            (false, _) => field("trans", format!("expected shape (F, 3), found {:?}", a.shape)),
            (true, Err(e)) => field("trans", e.to_string()),
            (true, Ok(v)) => {
                if let Some(rows) = finite_rows("trans", 3, &v, &mut field) {
                    let trans: Vec<[f32; 3]> = rows.into_iter().map(|r| [r[0], r[1], r[2]]).collect();
                    for (i, t) in trans.iter().enumerate() {
                        if let Some(message) = trans_problem(*t) {
                            field(&format!("trans[{i}]"), message);
                        }
                    }
                    smpl.trans = trans;
                }
            }
        },
    }
    match arrays.get("shape") {
        None => field("shape", "missing (the 10 SMPL betas)".into()),
        Some(a) => match (matches!(a.shape.as_slice(), [10] | [1, 10]), a.to_f64("shape")) {
            (false, _) => field(
                "shape",
                format!("expected 10 betas, shape (10,), found {:?}", a.shape),
            ),
            (true, Err(e)) => field("shape", e.to_string()),
            (true, Ok(v)) => {
                if let Some(rows) = finite_rows("shape", 10, &v, &mut field) {
                    smpl.betas = rows.first().map(|r| std::array::from_fn(|i| r[i]));
                }
            }
        },
    }
    // Without a gender the neutral SMPL is the honest choice: REC-MV's fits come from gendered models, but
    // which one is unknown.
    if let Some(a) = arrays.get("gender") {
        smpl.model = match &a.data {
            crate::npy::ArrayData::Text(t) if t.len() == 1 => match t[0].trim().to_ascii_lowercase().as_str()
            {
                "male" | "m" => Some(BodyModelId::SmplMale),
                "female" | "f" => Some(BodyModelId::SmplFemale),
                "neutral" => Some(BodyModelId::SmplNeutral),
                other => {
                    field(
                        "gender",
                        format!("unknown gender {other:?}; expected male, female or neutral"),
                    );
                    None
                }
            },
            _ => {
                field("gender", "expected one string".into());
                None
            }
        };
    }
    Ok(Some(smpl))
}

fn read_camera(source: &Source, problems: &mut Vec<Problem>) -> Result<Option<Camera>, CaptureError> {
    let file = "camera.npz";
    let bytes = match decode::read_file(source, file)? {
        Ok(b) => b,
        Err(p) => {
            problems.push(p);
            return Ok(None);
        }
    };
    match Camera::from_recmv_npz_bytes(&bytes) {
        Ok(c) => Ok(Some(c)),
        Err(e) => {
            let field = e.field();
            problems.push(if field == file {
                Problem::file(file, camera_message(&e))
            } else {
                Problem::field(file, field, camera_message(&e))
            });
            Ok(None)
        }
    }
}

fn featurelines(rel: &str, bytes: &[u8]) -> Result<Vec<CurveLabel>, Vec<Problem>> {
    let value: Value = serde_json::from_slice(bytes)
        .map_err(|e| vec![Problem::file(rel, format!("not valid JSON: {e}"))])?;
    let mut w = Walker::new(rel);
    let labels = w
        .object(&value, "", None)
        .and_then(|map| w.required(map, "", "shapes"))
        .and_then(|shapes| curve_labels(&mut w, shapes, "shapes", false));
    match labels {
        Some(l) if w.problems.is_empty() => Ok(l),
        _ => Err(w.problems),
    }
}

/// Width and height of the first frame whose header reads, to check all others against.
fn first_image_size(
    source: &Source,
    imgs: &BTreeMap<usize, String>,
) -> Result<Option<[u32; 2]>, CaptureError> {
    for rel in imgs.values() {
        if let Ok(bytes) = decode::read_file(source, rel)?
            && let Ok(reader) = ImageReader::new(Cursor::new(&*bytes)).with_guessed_format()
            && let Ok((w, h)) = reader.into_dimensions()
        {
            return Ok(Some([w, h]));
        }
    }
    Ok(None)
}

struct FrameFiles {
    image: Option<RgbImage>,
    parsing: Option<GrayImage>,
    mask: Option<GrayImage>,
    curves: Vec<CurveLabel>,
    problems: Vec<Problem>,
}

pub(super) fn load(source: &Source, limits: &Limits) -> Result<Capture, CaptureError> {
    let mut problems = Vec::new();
    let imgs = numbered_files(source, IMGS, &["png", "jpg", "jpeg"], &mut problems);
    let parsings = numbered_files(source, PARSING, &["npy"], &mut problems);
    let masks = numbered_files(source, MASKS, &["png"], &mut problems);
    let curves = numbered_files(source, FEATURELINES, &["json"], &mut problems);
    let smpl = read_smpl(source, &mut problems)?;
    let camera = read_camera(source, &mut problems)?;

    let n = imgs.len();
    if let Some(gap) = (0..n).find(|i| !imgs.contains_key(i)) {
        problems.push(Problem::file(
            &format!("{IMGS}/"),
            format!("no image for frame {gap:06}: REC-MV requires images numbered from 000000 without gaps"),
        ));
    }
    if n < 2 {
        problems.push(Problem::file(
            &format!("{IMGS}/"),
            format!("expected at least 2 frames (imgs/000000.png, ...), found {n}"),
        ));
    }
    if n > limits.max_frames {
        problems.push(Problem::file(
            &format!("{IMGS}/"),
            format!("{n} frames is over the limit of {}", limits.max_frames),
        ));
        return Err(CaptureError::Invalid(problems));
    }
    if parsings.len() != n {
        problems.push(Problem::file(
            &format!("{PARSING}/"),
            format!("{} label maps, but imgs/ has {n} images", parsings.len()),
        ));
    }
    if !masks.is_empty() && masks.len() != n {
        problems.push(Problem::file(
            &format!("{MASKS}/"),
            format!("{} masks, but imgs/ has {n} images", masks.len()),
        ));
    }
    if let Some(smpl) = &smpl {
        if !smpl.poses.is_empty() && smpl.poses.len() != n {
            problems.push(Problem::field(
                SMPL,
                "poses",
                format!("{} frames, but imgs/ has {n} images", smpl.poses.len()),
            ));
        }
        if !smpl.trans.is_empty() && smpl.trans.len() != n {
            problems.push(Problem::field(
                SMPL,
                "trans",
                format!("{} frames, but imgs/ has {n} images", smpl.trans.len()),
            ));
        }
    }

    let size = first_image_size(source, &imgs)?;
    if let Some(size) = size {
        check_decoded_size(n, size, !masks.is_empty(), limits)?;
    }
    let keep_pixels = problems.is_empty();
    let order: Vec<(usize, &String)> = imgs.iter().map(|(&i, p)| (i, p)).collect();
    let decoded: Vec<FrameFiles> = order
        .par_iter()
        .map(|&(i, img_rel)| {
            let mut f = FrameFiles {
                image: None,
                parsing: None,
                mask: None,
                curves: Vec::new(),
                problems: Vec::new(),
            };
            match decode::read_file(source, img_rel)?.and_then(|b| decode::rgb_image(img_rel, &b, size)) {
                Ok(img) => f.image = Some(img),
                Err(p) => f.problems.push(p),
            }
            match parsings.get(&i) {
                None => f
                    .problems
                    .push(Problem::file(&format!("{PARSING}/{i:06}.npy"), "missing")),
                Some(rel) => {
                    match decode::read_file(source, rel)?
                        .and_then(|b| decode::parsing_npy(rel, &b, size, LabelScheme::Atr))
                    {
                        Ok(map) => f.parsing = Some(map),
                        Err(p) => f.problems.push(p),
                    }
                }
            }
            match masks.get(&i) {
                None if !masks.is_empty() => f
                    .problems
                    .push(Problem::file(&format!("{MASKS}/{i:06}.png"), "missing")),
                None => {}
                Some(rel) => match decode::read_file(source, rel)?
                    .and_then(|b| decode::mask_png(rel, &b, size, true))
                {
                    Ok(m) => f.mask = Some(m),
                    Err(p) => f.problems.push(p),
                },
            }
            if let Some(rel) = curves.get(&i) {
                match decode::read_file(source, rel)? {
                    Err(p) => f.problems.push(p),
                    Ok(bytes) => match featurelines(rel, &bytes) {
                        Ok(c) => f.curves = c,
                        Err(p) => f.problems.extend(p),
                    },
                }
            }
            if !keep_pixels {
                f.image = None;
                f.parsing = None;
                f.mask = None;
            }
            Ok::<FrameFiles, CaptureError>(f)
        })
        .collect::<Result<_, _>>()?;
    for f in &decoded {
        problems.extend(f.problems.iter().cloned());
    }
    let (Some(smpl), Some(camera), Some(size)) = (smpl, camera, size) else {
        if size.is_none() && n > 0 && problems.is_empty() {
            problems.push(Problem::file(&format!("{IMGS}/"), "no image could be read"));
        }
        return Err(CaptureError::Invalid(problems));
    };
    if !problems.is_empty() {
        return Err(CaptureError::Invalid(problems));
    }
    let (Some(betas), Some(model)) = (smpl.betas, smpl.model) else {
        return Err(CaptureError::Invalid(vec![Problem::file(SMPL, "incomplete")]));
    };
    let mut frames = Vec::with_capacity(n);
    for ((index, _), files) in order.into_iter().zip(decoded) {
        let (Some(image), Some(parsing), Some(pose), Some(trans)) = (
            files.image,
            files.parsing,
            smpl.poses.get(index),
            smpl.trans.get(index),
        ) else {
            return Err(CaptureError::Invalid(vec![Problem::file(
                &format!("{IMGS}/{index:06}"),
                "incomplete frame",
            )]));
        };
        frames.push(Frame {
            index,
            image,
            parsing,
            mask: files.mask,
            pose: *pose,
            trans: *trans,
            curve_labels: files.curves,
        });
    }
    Ok(Capture {
        fps: DEFAULT_FPS,
        image_size: size,
        camera,
        body: BodySpec { model, betas },
        scheme: LabelScheme::Atr,
        garments: Vec::new(),
        frames,
        format: CaptureFormat::RecMv,
    })
}
