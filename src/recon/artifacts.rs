//! Writing a run's results as the job's artifacts: result.glb (with the body on request), one .glb per
//! garment, canonical OBJ, meshes.zip in REC-MV's layout and report.json, each written to a temp name and
//! renamed into place.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::pipeline::ReconResult;
use crate::export::{
    ExportError, write_coloured_obj, write_frames_zip, write_garment_glb, write_glb_with_body,
};

#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    #[error("writing {file}: {source}")]
    Io { file: String, source: std::io::Error },
    #[error("exporting {file}: {source}")]
    Export { file: String, source: ExportError },
}

/// One written artifact: its name relative to the output folder and its size.
#[derive(Debug, Clone, PartialEq)]
pub struct Artifact {
    pub name: String,
    pub path: PathBuf,
    pub bytes: u64,
}

/// What the artifacts hold beyond the garments.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ArtifactOptions {
    /// result.glb also carries the posed body as its own animated node.
    pub include_body: bool,
}

/// Writes every artifact into `dir`, returning them in a stable order.
pub fn write_artifacts(result: &ReconResult, dir: &Path) -> Result<Vec<Artifact>, ArtifactError> {
    write_artifacts_with(result, dir, ArtifactOptions::default())
}

/// [`write_artifacts`] under `options`.
pub fn write_artifacts_with(
    result: &ReconResult,
    dir: &Path,
    options: ArtifactOptions,
) -> Result<Vec<Artifact>, ArtifactError> {
    let io = |file: &Path, source| ArtifactError::Io {
        file: file.display().to_string(),
        source,
    };
    std::fs::create_dir_all(dir.join("canonical")).map_err(|e| io(dir, e))?;
    let mut written = Vec::new();
    let mut put = |name: String, write: &dyn Fn(&mut BufWriter<File>) -> Result<(), ArtifactError>| {
        let path = dir.join(&name);
        let tmp = dir.join(format!(".{}.tmp", name.replace('/', "_")));
        let file = File::create(&tmp).map_err(|e| io(&tmp, e))?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| io(&tmp, e.into_error()))?;
        file.sync_all().map_err(|e| io(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| io(&path, e))?;
        let bytes = std::fs::metadata(&path).map_err(|e| io(&path, e))?.len();
        written.push(Artifact { name, path, bytes });
        Ok::<(), ArtifactError>(())
    };
    let export = |file: &str| {
        let file = file.to_string();
        move |source| ArtifactError::Export {
            file: file.clone(),
            source,
        }
    };
    let seq = &result.sequence;
    let body = options.include_body.then_some(&result.body);
    put("result.glb".into(), &|w| {
        write_glb_with_body(seq, body, w).map_err(export("result.glb"))
    })?;
    for (i, g) in seq.garments.iter().enumerate() {
        let name = format!("{}.glb", g.name);
        put(name.clone(), &|w| {
            write_garment_glb(seq, i, w).map_err(export(&name))
        })?;
        let name = format!("canonical/{}.obj", g.name);
        put(name.clone(), &|w| {
            write_coloured_obj(&g.canonical, &g.faces, g.colours.as_deref(), w).map_err(export(&name))
        })?;
    }
    put("meshes.zip".into(), &|w| {
        write_frames_zip(seq, w).map_err(export("meshes.zip"))
    })?;
    if !result.curve_tracks.is_empty() {
        let mut file = crate::metrics::curves::CurvesFile::default();
        for c in &result.curve_tracks {
            file.garments.entry(c.garment.to_string()).or_default().insert(
                c.curve.to_string(),
                crate::metrics::curves::CurveEntry {
                    canonical: c.canonical.clone(),
                    frames: c.frames.clone(),
                },
            );
        }
        put("curves.json".into(), &|w| {
            serde_json::to_writer(w, &file).map_err(|e| ArtifactError::Io {
                file: "curves.json".into(),
                source: std::io::Error::other(e),
            })
        })?;
    }
    put("report.json".into(), &|w| {
        serde_json::to_writer_pretty(w, &result.report).map_err(|e| ArtifactError::Io {
            file: "report.json".into(),
            source: std::io::Error::other(e),
        })
    })?;
    Ok(written)
}
