//! `meshes.zip`: one OBJ per garment per frame (with the garment's vertex colours), named `<garment>_%06d.obj` like REC-MV's `meshs/` folder.
//! Entries are formatted and deflated in parallel batches, then appended in order.

use std::io::{Seek, Write};

use rayon::prelude::*;
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, PreparedZipFile, ZipWriter};

use super::obj::{encode_obj_with_faces, face_lines};
use super::{ExportError, Sequence};

/// The archive entry of garment `garment` at frame `frame`, e.g. `long_pants_000012.obj`.
pub fn frame_entry_name(garment: &str, frame: usize) -> String {
    format!("{garment}_{frame:06}.obj")
}

/// Writes every garment's every frame as an OBJ with normals, garment by garment, frames in order.
pub fn write_frames_zip(seq: &Sequence, out: impl Write + Seek) -> Result<(), ExportError> {
    seq.validate()?;
    // Level 1 deflate is several times faster than the default and still shrinks OBJ text about 3x.
    let options = SimpleFileOptions::default()
        .compression_method(CompressionMethod::Deflated)
        .compression_level(Some(1));
    let face_text: Vec<Vec<u8>> = seq.garments.par_iter().map(|g| face_lines(&g.faces)).collect();
    let mut zip = ZipWriter::new(out);
    let entries: Vec<(usize, usize)> = (0..seq.garments.len())
        .flat_map(|g| (0..seq.frame_count()).map(move |k| (g, k)))
        .collect();
    // Batches keep only a few compressed entries per thread in memory.
    let batch = 4 * rayon::current_num_threads().max(1);
    for chunk in entries.chunks(batch) {
        let prepared: Vec<PreparedZipFile> = chunk
            .par_iter()
            .map(|&(g, k)| {
                let track = &seq.garments[g];
                let text = encode_obj_with_faces(
                    &track.frames[k],
                    &track.faces,
                    track.colours.as_deref(),
                    &face_text[g],
                );
                PreparedZipFile::from_data(frame_entry_name(&track.name, k), options, &text)
            })
            .collect::<Result<_, _>>()?;
        zip.add_prepared_files(prepared)?;
    }
    zip.finish()?.flush()?;
    Ok(())
}
