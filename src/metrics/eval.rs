//! Evaluation of a job result against synthetic ground truth on disk: CD, CCV, accel and optional mask IoU
//! per garment, as a serde report (JSON) and a fixed-width table.
//!
//! Layouts. Result folder: `meshes.zip` with entries `<garment>_%06d.obj` (REC-MV's layout), or the same
//! files unzipped in `meshes/`; optionally `canonical/<garment>.obj`. Truth folder (`gt/`): `meshes/` (or
//! `meshes.zip`) with the same names, one fixed topology per garment, optionally `canonical/<garment>.obj`.
//! Garments are matched by name and frames by index; the truth's garments and frames `0..N` (N from the
//! highest index) define what is evaluated, and every one must exist in both; a result garment or frame
//! without truth is an error too, so a naming slip is never silently skipped. CD is computed every
//! `frame_stride`-th frame (0, k, 2k, ...), CCV and accel always over all frames, IoU on the CD frames.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::{self, Write as _};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use zip::ZipArchive;

use super::chamfer::{ChamferOptions, PreparedSurface, chamfer_prepared};
use super::mask::{iou, visible_silhouettes};
use super::sample::derive_seed;
use super::temporal::{accel_per_triple, ccv_per_pair_on_surface, compare_ccv, mean};
use super::{Chamfer, MetricsError};
use crate::export::{frame_entry_name, read_obj};
use crate::geometry::Mesh;
use crate::render::MeshView;

/// What to evaluate and how finely.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EvalOptions {
    /// CD (and IoU) on frames 0, k, 2k, ...; at least 1.
    pub frame_stride: usize,
    /// Area-uniform samples per surface per frame for CD.
    pub samples: usize,
    /// Base seed; each garment, frame and side derives its own stream from it.
    pub seed: u64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        let chamfer = ChamferOptions::default();
        Self {
            frame_stride: 1,
            samples: chamfer.samples,
            seed: chamfer.seed,
        }
    }
}

/// Supplies, per frame, the camera and each garment's parsing-label mask for mask IoU.
pub trait MaskSource: Sync {
    /// `(width, height)` of frame `frame`'s image and masks.
    fn image_size(&self, frame: usize) -> (usize, usize);
    /// World point (metres) to `[u, v, z_cam]` at frame `frame`: pixels with centres on integers, z > 0 in
    /// front of the camera.
    fn project(&self, frame: usize, point: [f32; 3]) -> [f32; 3];
    /// The garment's label mask at `frame`, row-major `width * height`; `None` skips this garment and frame.
    fn label_mask(&self, frame: usize, garment: &str) -> Option<Vec<bool>>;
    /// World-space meshes drawn into the same z-buffer but not scored, e.g. the body, whose arms hide parts
    /// of the garments in the parsing labels too.
    fn occluders(&self, _frame: usize) -> Vec<Mesh> {
        Vec::new()
    }
}

/// One garment's numbers; all distances in cm. See the `metrics` module doc for the definitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GarmentReport {
    pub name: String,
    /// Mean over the evaluated frames of the per-frame CD (the mean of both directions).
    pub cd_cm_mean: f64,
    /// Per evaluated frame (see `EvalReport::evaluated_frames`).
    pub cd_cm_per_frame: Vec<f64>,
    /// Mean over the evaluated frames of the result-to-truth direction.
    pub cd_cm_result_to_truth: f64,
    /// Mean over the evaluated frames of the truth-to-result direction.
    pub cd_cm_truth_to_result: f64,
    /// CD of `canonical/<garment>.obj`, when both folders have one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cd_cm_canonical: Option<f64>,
    /// Mean CCV of the result; `None` with fewer than two frames.
    pub ccv_cm_result: Option<f64>,
    pub ccv_cm_truth: Option<f64>,
    /// Mean over frame pairs of |CCV_t(result) - CCV_t(truth)|.
    pub ccv_cm_diff: Option<f64>,
    /// `ccv_cm_result - ccv_cm_truth`.
    pub ccv_cm_signed_diff: Option<f64>,
    /// REC-MV's accel of the result; `None` with fewer than three frames.
    pub accel_cm_result: Option<f64>,
    pub accel_cm_truth: Option<f64>,
    /// Mean IoU over the evaluated frames that had a label mask.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iou_mean: Option<f64>,
    /// Per evaluated frame; `null` where the mask source had no label mask.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iou_per_frame: Option<Vec<Option<f64>>>,
    /// The truth's own mean IoU against the same labels and occluders: the most a result can score where
    /// the labels or the captured body are noisy (1 on clean synthetic captures).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iou_truth_mean: Option<f64>,
}

/// The evaluation of one result against its ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub garments: Vec<GarmentReport>,
    /// Frames in the sequence (CCV and accel use all of them).
    pub frames: usize,
    pub frame_stride: usize,
    pub samples_per_surface: usize,
    /// The frames `cd_cm_per_frame` and `iou_per_frame` refer to.
    pub evaluated_frames: Vec<usize>,
    /// Canonical feature-curve errors, when the result has `curves.json` and the truth `curves3d.json`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub curves: Vec<super::curves::CurveError>,
}

impl EvalReport {
    pub fn to_json(&self) -> Result<String, MetricsError> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    pub fn write_json(&self, path: &Path) -> Result<(), MetricsError> {
        std::fs::write(path, self.to_json()? + "\n").map_err(|source| MetricsError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// A fixed-width table: one row per garment, distances in cm, `-` where a number is undefined.
    pub fn to_table(&self) -> String {
        const HEAD: [&str; 8] = [
            "CD",
            "CCV res",
            "CCV gt",
            "CCV diff",
            "accel res",
            "accel gt",
            "IoU res",
            "IoU gt",
        ];
        let w = self
            .garments
            .iter()
            .map(|g| g.name.len())
            .max()
            .unwrap_or(0)
            .max(7);
        let cell = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.3}"));
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{} frames, CD on {} (every {}), {} samples per surface; cm; res = result, gt = truth",
            self.frames,
            self.evaluated_frames.len(),
            self.frame_stride,
            self.samples_per_surface
        );
        let _ = write!(s, "{:<w$}", "garment");
        for h in HEAD {
            let _ = write!(s, "{h:>11}");
        }
        s.push('\n');
        for g in &self.garments {
            let _ = write!(s, "{:<w$}", g.name);
            let values = [
                Some(g.cd_cm_mean),
                g.ccv_cm_result,
                g.ccv_cm_truth,
                g.ccv_cm_diff,
                g.accel_cm_result,
                g.accel_cm_truth,
                g.iou_mean,
                g.iou_truth_mean,
            ];
            for v in values {
                let _ = write!(s, "{:>11}", cell(v));
            }
            s.push('\n');
        }
        if !self.curves.is_empty() {
            let _ = writeln!(
                s,
                "feature curves (mean distance both ways, cm):   canonical      posed"
            );
            for c in &self.curves {
                let _ = writeln!(
                    s,
                    "  {:<20} {:<14} {:>20.3} {:>10}",
                    c.garment,
                    c.curve,
                    c.error_cm,
                    cell(c.posed_cm)
                );
            }
        }
        s
    }
}

impl fmt::Display for EvalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_table())
    }
}

/// One garment's sequence as read: one topology, positions per frame.
struct Track {
    faces: Vec<[u32; 3]>,
    frames: Vec<Vec<[f32; 3]>>,
}

enum Source {
    Zip {
        path: PathBuf,
        archive: ZipArchive<BufReader<File>>,
    },
    Dir(PathBuf),
}

/// A folder's per-frame meshes: where they are and which (garment, frame) entries exist.
struct Store {
    source: Source,
    entries: BTreeMap<String, BTreeSet<usize>>,
}

/// The values, or the error of the earliest item: parallel collects of `Result` return whichever error a
/// thread met first, and reports should name the same file on every run.
fn in_order<T>(items: Vec<Result<T, MetricsError>>) -> Result<Vec<T>, MetricsError> {
    items.into_iter().collect()
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> MetricsError + '_ {
    move |source| MetricsError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// `(garment, frame)` of an entry named exactly `frame_entry_name(garment, frame)`.
fn parse_entry(name: &str) -> Option<(String, usize)> {
    let (garment, digits) = name.strip_suffix(".obj")?.rsplit_once('_')?;
    if garment.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let frame: usize = digits.parse().ok()?;
    (frame_entry_name(garment, frame) == name).then(|| (garment.to_string(), frame))
}

impl Store {
    fn open(dir: &Path) -> Result<Self, MetricsError> {
        let zip_path = dir.join("meshes.zip");
        let folder = dir.join("meshes");
        let (source, names) = if zip_path.is_file() {
            let file = File::open(&zip_path).map_err(io_error(&zip_path))?;
            let archive = ZipArchive::new(BufReader::new(file)).map_err(|source| MetricsError::Zip {
                path: zip_path.display().to_string(),
                source,
            })?;
            let names = archive
                .file_names()
                .map(|n| n.map(|n| n.into_owned()))
                .collect::<Result<Vec<String>, _>>()
                .map_err(|source| MetricsError::Zip {
                    path: zip_path.display().to_string(),
                    source,
                })?;
            (
                Source::Zip {
                    path: zip_path,
                    archive,
                },
                names,
            )
        } else if folder.is_dir() {
            let mut names = Vec::new();
            for entry in std::fs::read_dir(&folder).map_err(io_error(&folder))? {
                let entry = entry.map_err(io_error(&folder))?;
                if let Some(name) = entry.file_name().to_str() {
                    names.push(name.to_string());
                }
            }
            (Source::Dir(folder), names)
        } else {
            return Err(MetricsError::NoMeshes {
                dir: dir.display().to_string(),
            });
        };
        let mut entries: BTreeMap<String, BTreeSet<usize>> = BTreeMap::new();
        for (garment, frame) in names.iter().filter_map(|n| parse_entry(n)) {
            entries.entry(garment).or_default().insert(frame);
        }
        Ok(Self { source, entries })
    }

    fn location(&self) -> String {
        match &self.source {
            Source::Zip { path, .. } => path.display().to_string(),
            Source::Dir(dir) => dir.display().to_string(),
        }
    }

    /// How errors name an entry: the file's path, or `<zip path>:<entry>`.
    fn file(&self, name: &str) -> String {
        match &self.source {
            Source::Zip { path, .. } => format!("{}:{name}", path.display()),
            Source::Dir(dir) => dir.join(name).display().to_string(),
        }
    }

    fn frame_file(&self, garment: &str, frame: usize) -> String {
        self.file(&frame_entry_name(garment, frame))
    }

    /// Reads and parses entries; parsing runs in parallel, zip decompression in order.
    fn read_many(&mut self, names: &[String]) -> Result<Vec<Mesh>, MetricsError> {
        let parse =
            |bytes: &[u8], file: String| read_obj(bytes).map_err(|source| MetricsError::Obj { file, source });
        match &mut self.source {
            Source::Zip { path, archive } => {
                let mut raw = Vec::with_capacity(names.len());
                for name in names {
                    let file = format!("{}:{name}", path.display());
                    let mut entry = archive.by_name(name).map_err(|source| MetricsError::Zip {
                        path: file.clone(),
                        source,
                    })?;
                    let mut bytes = Vec::with_capacity(entry.size() as usize);
                    entry.read_to_end(&mut bytes).map_err(|source| MetricsError::Io {
                        path: file.clone(),
                        source,
                    })?;
                    raw.push((bytes, file));
                }
                in_order(
                    raw.par_iter()
                        .map(|(bytes, file)| parse(bytes, file.clone()))
                        .collect(),
                )
            }
            Source::Dir(dir) => in_order(
                names
                    .par_iter()
                    .map(|name| {
                        let path = dir.join(name);
                        let bytes = std::fs::read(&path).map_err(io_error(&path))?;
                        parse(&bytes, path.display().to_string())
                    })
                    .collect(),
            ),
        }
    }

    /// All frames `0..frames` of a garment, checking that the topology never changes.
    fn read_track(&mut self, garment: &str, frames: usize) -> Result<Track, MetricsError> {
        let names: Vec<String> = (0..frames).map(|k| frame_entry_name(garment, k)).collect();
        // Batches bound the raw OBJ text held at once while keeping every thread busy parsing.
        let batch = 8 * rayon::current_num_threads().max(1);
        let mut track: Option<Track> = None;
        for chunk in names.chunks(batch) {
            for (name, mesh) in chunk.iter().zip(self.read_many(chunk)?) {
                match &mut track {
                    None => {
                        track = Some(Track {
                            faces: mesh.faces,
                            frames: vec![mesh.vertices],
                        })
                    }
                    Some(t) => {
                        if mesh.faces != t.faces || mesh.vertices.len() != t.frames[0].len() {
                            return Err(MetricsError::TopologyChanged {
                                file: self.file(name),
                                vertices: mesh.vertices.len(),
                                faces: mesh.faces.len(),
                                expected_vertices: t.frames[0].len(),
                                expected_faces: t.faces.len(),
                            });
                        }
                        t.frames.push(mesh.vertices);
                    }
                }
            }
        }
        Ok(track.unwrap_or(Track {
            faces: Vec::new(),
            frames: Vec::new(),
        }))
    }
}

fn read_canonical(dir: &Path, garment: &str) -> Result<Option<Mesh>, MetricsError> {
    let path = dir.join("canonical").join(format!("{garment}.obj"));
    if !path.is_file() {
        return Ok(None);
    }
    let file = File::open(&path).map_err(io_error(&path))?;
    read_obj(BufReader::new(file))
        .map(Some)
        .map_err(|source| MetricsError::Obj {
            file: path.display().to_string(),
            source,
        })
}

/// CD between `canonical/<garment>.obj` of the result and of the truth, when both exist.
fn canonical_cd(
    result: &Path,
    truth: &Path,
    garment: &str,
    samples: usize,
    seed: u64,
) -> Result<Option<f64>, MetricsError> {
    let (Some(r), Some(t)) = (read_canonical(result, garment)?, read_canonical(truth, garment)?) else {
        return Ok(None);
    };
    let prepare = |mesh: &Mesh, dir: &Path, side: u64| {
        PreparedSurface::new(
            &mesh.vertices,
            &mesh.faces,
            samples,
            derive_seed(seed, &[u64::MAX, side]),
        )
        .map_err(|e| MetricsError::InFile {
            file: dir
                .join("canonical")
                .join(format!("{garment}.obj"))
                .display()
                .to_string(),
            source: Box::new(e),
        })
    };
    Ok(Some(
        chamfer_prepared(&prepare(&r, result, 0)?, &prepare(&t, truth, 1)?).cd_cm,
    ))
}

/// Checks that truth and result hold the same garments and frames; returns the frame count.
fn match_entries(truth: &Store, result: &Store) -> Result<usize, MetricsError> {
    let frames = truth
        .entries
        .values()
        .filter_map(|ks| ks.last())
        .max()
        .map(|&k| k + 1)
        .ok_or_else(|| MetricsError::NoFrames {
            location: truth.location(),
        })?;
    for (garment, ks) in &truth.entries {
        if let Some(k) = (0..frames).find(|k| !ks.contains(k)) {
            return Err(MetricsError::MissingFile {
                file: truth.frame_file(garment, k),
            });
        }
    }
    for (garment, ks) in &result.entries {
        let extra = if truth.entries.contains_key(garment) {
            ks.range(frames..).next()
        } else {
            ks.first()
        };
        if let Some(&k) = extra {
            return Err(MetricsError::NoGroundTruth {
                file: result.frame_file(garment, k),
            });
        }
    }
    for garment in truth.entries.keys() {
        let ks = result.entries.get(garment);
        if let Some(k) = (0..frames).find(|k| !ks.is_some_and(|ks| ks.contains(k))) {
            return Err(MetricsError::MissingFile {
                file: result.frame_file(garment, k),
            });
        }
    }
    Ok(frames)
}

/// Per track set (the result, the truth), per garment, per evaluated frame: the IoU of the set's visible
/// rendered mask against the label mask. Each frame's occluders and labels are made once for all sets.
fn mask_ious(
    source: &dyn MaskSource,
    names: &[String],
    sets: &[&[Track]],
    frames: &[usize],
) -> Result<Vec<Vec<Vec<Option<f64>>>>, MetricsError> {
    let per_frame: Vec<Result<Vec<Vec<Option<f64>>>, MetricsError>> = frames
        .par_iter()
        .map(|&k| {
            let occluders = source.occluders(k);
            let labels: Vec<Option<Vec<bool>>> = names.iter().map(|g| source.label_mask(k, g)).collect();
            sets.iter()
                .map(|tracks| frame_ious(source, k, (names, &labels), tracks, &occluders))
                .collect()
        })
        .collect::<Vec<_>>();
    let per_frame = in_order(per_frame)?;
    Ok((0..sets.len())
        .map(|s| {
            (0..names.len())
                .map(|g| per_frame.iter().map(|row| row[s][g]).collect())
                .collect()
        })
        .collect())
}

/// One frame's IoU per garment of `tracks` drawn with `occluders`, against `labels` (None: no label).
fn frame_ious(
    source: &dyn MaskSource,
    k: usize,
    (names, labels): (&[String], &[Option<Vec<bool>>]),
    tracks: &[Track],
    occluders: &[Mesh],
) -> Result<Vec<Option<f64>>, MetricsError> {
    let (width, height) = source.image_size(k);
    let mut meshes: Vec<MeshView<'_>> = tracks
        .iter()
        .map(|t| (t.frames[k].as_slice(), t.faces.as_slice()))
        .collect();
    meshes.extend(
        occluders
            .iter()
            .map(|m| (m.vertices.as_slice(), m.faces.as_slice())),
    );
    let masks = visible_silhouettes(&meshes, |p| source.project(k, p), width, height).map_err(|e| {
        MetricsError::AtFrame {
            frame: k,
            source: Box::new(e),
        }
    })?;
    names
        .iter()
        .zip(labels)
        .zip(&masks)
        .map(|((garment, label), rendered)| {
            let Some(label) = label else {
                return Ok(None);
            };
            if label.len() != rendered.len() {
                return Err(MetricsError::LabelMask {
                    frame: k,
                    garment: garment.clone(),
                    expected: rendered.len(),
                    found: label.len(),
                });
            }
            iou(rendered, label).map(Some)
        })
        .collect()
}

/// Compares the result folder `result` to the ground-truth folder `truth` (see the module doc for the
/// layouts); `masks` adds mask IoU. Runs on the caller's rayon pool.
pub fn eval(
    result: &Path,
    truth: &Path,
    options: &EvalOptions,
    masks: Option<&dyn MaskSource>,
) -> Result<EvalReport, MetricsError> {
    if options.frame_stride == 0 {
        return Err(MetricsError::Options("frame_stride must be at least 1".into()));
    }
    if options.samples == 0 {
        return Err(MetricsError::Options("samples must be at least 1".into()));
    }
    let mut truth_store = Store::open(truth)?;
    let mut result_store = Store::open(result)?;
    let frames = match_entries(&truth_store, &result_store)?;
    let names: Vec<String> = truth_store.entries.keys().cloned().collect();
    let mut truths = Vec::with_capacity(names.len());
    let mut results = Vec::with_capacity(names.len());
    for name in &names {
        truths.push(truth_store.read_track(name, frames)?);
        results.push(result_store.read_track(name, frames)?);
    }
    let evaluated: Vec<usize> = (0..frames).step_by(options.frame_stride).collect();
    let (ious, truth_ious) = match masks {
        Some(m) => {
            let mut sets =
                mask_ious(m, &names, &[results.as_slice(), truths.as_slice()], &evaluated)?.into_iter();
            (sets.next(), sets.next())
        }
        None => (None, None),
    };

    let mut garments = Vec::with_capacity(names.len());
    for (g, name) in names.iter().enumerate() {
        let (res, gt) = (&results[g], &truths[g]);
        let prepare = |track: &Track, k: usize, side: u64, store: &Store| {
            let seed = derive_seed(options.seed, &[g as u64, k as u64, side]);
            PreparedSurface::new(&track.frames[k], &track.faces, options.samples, seed).map_err(|e| {
                MetricsError::InFile {
                    file: store.frame_file(name, k),
                    source: Box::new(e),
                }
            })
        };
        let per_frame: Vec<Result<Chamfer, MetricsError>> = evaluated
            .par_iter()
            .map(|&k| {
                let (r, t) = rayon::join(
                    || prepare(res, k, 0, &result_store),
                    || prepare(gt, k, 1, &truth_store),
                );
                Ok(chamfer_prepared(&r?, &t?))
            })
            .collect::<Vec<_>>();
        let per_frame = in_order(per_frame)?;
        let series = |f: fn(&Chamfer) -> f64| per_frame.iter().map(f).collect::<Vec<f64>>();
        let cd_cm_per_frame = series(|c| c.cd_cm);
        let cd_cm_canonical = canonical_cd(result, truth, name, options.samples, options.seed ^ g as u64)?;
        let ccv = compare_ccv(
            &ccv_per_pair_on_surface(&res.frames, &res.faces)?,
            &ccv_per_pair_on_surface(&gt.frames, &gt.faces)?,
        )?;
        let iou_per_frame = ious.as_ref().map(|all| all[g].clone());
        let mean_iou = |v: &Vec<Option<f64>>| mean(&v.iter().flatten().copied().collect::<Vec<f64>>());
        let iou_mean = iou_per_frame.as_ref().and_then(mean_iou);
        let iou_truth_mean = truth_ious.as_ref().and_then(|all| mean_iou(&all[g]));
        garments.push(GarmentReport {
            name: name.clone(),
            cd_cm_mean: mean(&cd_cm_per_frame).unwrap_or(f64::NAN),
            cd_cm_result_to_truth: mean(&series(|c| c.a_to_b_cm)).unwrap_or(f64::NAN),
            cd_cm_truth_to_result: mean(&series(|c| c.b_to_a_cm)).unwrap_or(f64::NAN),
            cd_cm_per_frame,
            cd_cm_canonical,
            ccv_cm_result: ccv.map(|c| c.result_cm),
            ccv_cm_truth: ccv.map(|c| c.truth_cm),
            ccv_cm_diff: ccv.map(|c| c.diff_cm),
            ccv_cm_signed_diff: ccv.map(|c| c.signed_diff_cm),
            accel_cm_result: mean(&accel_per_triple(&res.frames)?),
            accel_cm_truth: mean(&accel_per_triple(&gt.frames)?),
            iou_mean,
            iou_per_frame,
            iou_truth_mean,
        });
    }
    let (result_curves, truth_curves) = (result.join("curves.json"), truth.join("curves3d.json"));
    let curves = if result_curves.exists() && truth_curves.exists() {
        super::curves::curve_errors(
            &super::curves::read_curves(&result_curves)?,
            &super::curves::read_curves(&truth_curves)?,
            &evaluated,
        )
    } else {
        Vec::new()
    };
    Ok(EvalReport {
        garments,
        frames,
        frame_stride: options.frame_stride,
        samples_per_surface: options.samples,
        evaluated_frames: evaluated,
        curves,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entry_names_parse_only_in_rec_mv_layout() {
        assert_eq!(
            parse_entry("long_pants_000012.obj"),
            Some(("long_pants".into(), 12))
        );
        assert_eq!(
            parse_entry("skirt_1234567.obj"),
            Some(("skirt".into(), 1_234_567))
        );
        assert_eq!(parse_entry("skirt_12.obj"), None);
        assert_eq!(parse_entry("skirt_0000012.obj"), None);
        assert_eq!(parse_entry("_000001.obj"), None);
        assert_eq!(parse_entry("skirt_00000a.obj"), None);
        assert_eq!(parse_entry("skirt_000001.ply"), None);
    }
}
