//! Writing a synthetic capture's `gt/` folder: true meshes per frame, canonical meshes, 3D curves,
//! visible 2D curves per frame and truth.json. Byte-identical for identical inputs.

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use super::{Synth, SynthError};
use crate::export::write_obj;

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), SynthError> {
    std::fs::write(path, bytes).map_err(io_error(path))
}

fn obj_bytes(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Result<Vec<u8>, SynthError> {
    let mut out = Vec::new();
    write_obj(vertices, faces, &mut out)?;
    Ok(out)
}

fn json_bytes<T: Serialize>(value: &T, path: &Path) -> Result<Vec<u8>, SynthError> {
    serde_json::to_vec(value).map_err(|e| SynthError::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e),
    })
}

#[derive(Serialize)]
struct Curve3d<'a> {
    vertices: &'a [u32],
    canonical: Vec<[f32; 3]>,
    frames: Vec<Vec<[f32; 3]>>,
}

#[derive(Serialize)]
struct Curves3d<'a> {
    garments: BTreeMap<&'static str, BTreeMap<&'static str, Curve3d<'a>>>,
}

/// Visible runs per curve name.
type Runs<'a> = BTreeMap<&'static str, &'a [Vec<[f32; 2]>]>;

#[derive(Serialize)]
struct Curves2d<'a> {
    frame: usize,
    garments: BTreeMap<&'static str, Runs<'a>>,
}

pub(super) fn write_gt(synth: &Synth, gt: &Path) -> Result<(), SynthError> {
    for sub in ["meshes", "canonical", "curves2d"] {
        let d = gt.join(sub);
        std::fs::create_dir_all(&d).map_err(io_error(&d))?;
    }
    for g in &synth.garments {
        let path = gt.join("canonical").join(format!("{}.obj", g.garment_type()));
        write_file(&path, &obj_bytes(&g.mesh.vertices, &g.mesh.faces)?)?;
    }
    let jobs: Vec<(usize, usize)> = (0..synth.frames.len())
        .flat_map(|f| (0..synth.garments.len()).map(move |g| (f, g)))
        .collect();
    jobs.par_iter().try_for_each(|&(f, g)| {
        let garment = &synth.garments[g];
        let path = gt
            .join("meshes")
            .join(format!("{}_{f:06}.obj", garment.garment_type()));
        write_file(
            &path,
            &obj_bytes(&synth.frames[f].garment_vertices[g], &garment.mesh.faces)?,
        )
    })?;

    let mut garments = BTreeMap::new();
    for (gi, g) in synth.garments.iter().enumerate() {
        let mut curves = BTreeMap::new();
        for (name, lp) in &g.curves {
            curves.insert(
                name.as_str(),
                Curve3d {
                    vertices: lp,
                    canonical: lp.iter().map(|&v| g.mesh.vertices[v as usize]).collect(),
                    frames: synth
                        .frames
                        .iter()
                        .map(|fr| lp.iter().map(|&v| fr.garment_vertices[gi][v as usize]).collect())
                        .collect(),
                },
            );
        }
        garments.insert(g.garment_type().as_str(), curves);
    }
    let path = gt.join("curves3d.json");
    write_file(&path, &json_bytes(&Curves3d { garments }, &path)?)?;

    synth.frames.par_iter().enumerate().try_for_each(|(i, fr)| {
        let garments = fr
            .curves2d
            .iter()
            .map(|(g, curves)| {
                (
                    g.as_str(),
                    curves
                        .iter()
                        .map(|(name, runs)| (name.as_str(), runs.as_slice()))
                        .collect(),
                )
            })
            .collect();
        let path = gt.join("curves2d").join(format!("{i:06}.json"));
        write_file(&path, &json_bytes(&Curves2d { frame: i, garments }, &path)?)
    })?;

    let path = gt.join("truth.json");
    let text = serde_json::to_vec_pretty(&synth.truth).map_err(|e| SynthError::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e),
    })?;
    write_file(&path, &text)
}
