//! Wavefront OBJ: a writer with per-vertex normals (and optional `v x y z r g b` colours) and a small
//! reader of `v` and `f` lines. Positions print in shortest round-trip form, so a reread gives the same f32s.

use std::io::{BufRead, Write};

use super::{At, ExportError, check_faces, check_finite, unit_normals};
use crate::geometry::mesh::Mesh;

/// Writes `v`, `vn` (area-weighted unit normals) and `f v//vn` lines; faces are 0-based here, 1-based in
/// the file.
pub fn write_obj(vertices: &[[f32; 3]], faces: &[[u32; 3]], out: impl Write) -> Result<(), ExportError> {
    write_coloured_obj(vertices, faces, None, out)
}

/// [`write_obj`] with one sRGB colour per vertex appended to its `v` line as `r g b` in 0..1, the
/// extension MeshLab, Blender and Open3D read.
pub fn write_coloured_obj(
    vertices: &[[f32; 3]],
    faces: &[[u32; 3]],
    colours: Option<&[[u8; 3]]>,
    mut out: impl Write,
) -> Result<(), ExportError> {
    check_faces(faces, vertices.len(), At::Mesh)?;
    check_finite(vertices, At::Mesh)?;
    if let Some(c) = colours
        && c.len() != vertices.len()
    {
        return Err(ExportError::ColourCount {
            at: At::Mesh,
            expected: vertices.len(),
            found: c.len(),
        });
    }
    out.write_all(&encode_obj_with_faces(
        vertices,
        faces,
        colours,
        &face_lines(faces),
    ))?;
    out.flush()?;
    Ok(())
}

/// The `f` lines of `faces`; identical for every frame of a garment, so `meshes.zip` formats them once.
pub(super) fn face_lines(faces: &[[u32; 3]]) -> Vec<u8> {
    let mut text = Vec::with_capacity(32 * faces.len());
    for f in faces {
        let [a, b, c] = f.map(|i| i as u64 + 1);
        // Writing into a Vec cannot fail.
        let _ = writeln!(text, "f {a}//{a} {b}//{b} {c}//{c}");
    }
    text
}

/// The OBJ text of an already validated mesh (colours as long as `vertices`), with the faces' lines from
/// [`face_lines`] of the same `faces`.
pub(super) fn encode_obj_with_faces(
    vertices: &[[f32; 3]],
    faces: &[[u32; 3]],
    colours: Option<&[[u8; 3]]>,
    face_text: &[u8],
) -> Vec<u8> {
    let normals = unit_normals(vertices, faces);
    let mut text = Vec::with_capacity(80 * vertices.len() + face_text.len() + 64);
    // Writing into a Vec cannot fail, so the results are safely ignored.
    let _ = writeln!(
        text,
        "# recmv: {} vertices, {} faces",
        vertices.len(),
        faces.len()
    );
    match colours {
        Some(colours) => {
            for ([x, y, z], c) in vertices.iter().zip(colours) {
                // Four decimals resolve every 8-bit level (1/255 is 0.0039).
                let [r, g, b] = c.map(|v| v as f32 / 255.0);
                let _ = writeln!(text, "v {x} {y} {z} {r:.4} {g:.4} {b:.4}");
            }
        }
        None => {
            for [x, y, z] in vertices {
                let _ = writeln!(text, "v {x} {y} {z}");
            }
        }
    }
    for [x, y, z] in &normals {
        // Six decimals keep normals within 1e-6 and the files smaller than full precision would.
        let _ = writeln!(text, "vn {x:.6} {y:.6} {z:.6}");
    }
    text.extend_from_slice(face_text);
    text
}

/// Reads the `v` and `f` lines of an OBJ; polygons are fanned into triangles, other statements are
/// ignored. Errors carry the 1-based line number.
pub fn read_obj(input: impl BufRead) -> Result<Mesh, ExportError> {
    let mut mesh = Mesh::default();
    for (i, line) in input.split(b'\n').enumerate() {
        let line_no = i + 1;
        let err = |message: String| ExportError::ObjParse {
            line: line_no,
            message,
        };
        let bytes = line?;
        let line = std::str::from_utf8(&bytes).map_err(|_| err("not valid UTF-8".into()))?;
        let mut tokens = line.split_whitespace();
        match tokens.next() {
            Some("v") => {
                let mut p = [0.0f32; 3];
                for (c, slot) in p.iter_mut().enumerate() {
                    let tok = tokens
                        .next()
                        .ok_or_else(|| err(format!("'v' needs 3 coordinates, found {c}")))?;
                    *slot = tok.parse().map_err(|_| err(format!("{tok:?} is not a number")))?;
                    if !slot.is_finite() {
                        return Err(err(format!("coordinate {tok:?} is not finite")));
                    }
                }
                mesh.vertices.push(p);
            }
            Some("f") => {
                let count = mesh.vertices.len();
                let refs = tokens
                    .map(|tok| vertex_ref(tok, count).map_err(&err))
                    .collect::<Result<Vec<u32>, _>>()?;
                if refs.len() < 3 {
                    return Err(err(format!(
                        "'f' needs at least 3 vertices, found {}",
                        refs.len()
                    )));
                }
                for k in 1..refs.len() - 1 {
                    mesh.faces.push([refs[0], refs[k], refs[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(mesh)
}

/// Resolves one `f` entry (`7`, `7/2`, `7//3`, `-1`) to a 0-based vertex index.
fn vertex_ref(token: &str, count: usize) -> Result<u32, String> {
    let index = token.split('/').next().unwrap_or("");
    let value: i64 = index
        .parse()
        .map_err(|_| format!("{token:?} is not a vertex reference"))?;
    let resolved = match value {
        0 => return Err("vertex index 0 is invalid; OBJ indices start at 1".into()),
        v if v > 0 => v - 1,
        v => count as i64 + v,
    };
    if resolved < 0 || resolved >= count as i64 || resolved > u32::MAX as i64 {
        return Err(format!(
            "vertex {value} is out of range: {count} vertices defined so far"
        ));
    }
    Ok(resolved as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_normals_and_one_based_faces() {
        let mut out = Vec::new();
        write_obj(
            &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.5, 0.0]],
            &[[0, 1, 2]],
            &mut out,
        )
        .unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().skip(1).collect();
        assert_eq!(lines[..3], ["v 0 0 0", "v 1 0 0", "v 0 1.5 0"]);
        assert_eq!(lines[3], "vn 0.000000 0.000000 1.000000");
        assert_eq!(lines[6], "f 1//1 2//2 3//3");
    }

    #[test]
    fn colours_follow_positions_on_v_lines_and_read_back() {
        let vertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.5, 0.0]];
        let mut out = Vec::new();
        let colours = [[255, 0, 0], [0, 128, 0], [1, 2, 255]];
        write_coloured_obj(&vertices, &[[0, 1, 2]], Some(&colours), &mut out).unwrap();
        let text = String::from_utf8(out.clone()).unwrap();
        let lines: Vec<&str> = text.lines().skip(1).collect();
        assert_eq!(
            lines[..3],
            [
                "v 0 0 0 1.0000 0.0000 0.0000",
                "v 1 0 0 0.0000 0.5020 0.0000",
                "v 0 1.5 0 0.0039 0.0078 1.0000"
            ]
        );
        assert_eq!(read_obj(out.as_slice()).unwrap().vertices, vertices);
        let err = write_coloured_obj(&vertices, &[[0, 1, 2]], Some(&colours[..2]), Vec::new()).unwrap_err();
        assert!(
            matches!(
                err,
                ExportError::ColourCount {
                    expected: 3,
                    found: 2,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn reads_polygons_slashes_and_negative_indices() {
        let text = "# c\nv 0 0 0\nv 1 0 0\nv 1 1 0 1.0\nv 0 1 0\nvn 0 0 1\nvt 0 0\ng x\nf 1/1/1 2//1 3 4\nf -4 -3 -1\n";
        let mesh = read_obj(text.as_bytes()).unwrap();
        assert_eq!(mesh.vertices.len(), 4);
        assert_eq!(mesh.vertices[2], [1.0, 1.0, 0.0]);
        assert_eq!(mesh.faces, vec![[0, 1, 2], [0, 2, 3], [0, 1, 3]]);
    }

    #[test]
    fn errors_carry_line_numbers() {
        let cases = [
            ("v 0 0 0\nv 1 x 0\n", 2, "\"x\" is not a number"),
            ("v 0 0\n", 1, "'v' needs 3 coordinates, found 2"),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 4\n",
                5,
                "vertex 4 is out of range: 3 vertices defined so far",
            ),
            ("v 0 0 0\nf 0 1 1\n", 2, "vertex index 0 is invalid"),
            ("v 0 0 0\nv 1 0 0\nf 1 2\n", 3, "at least 3 vertices"),
            ("v 0 nan 0\n", 1, "not finite"),
        ];
        for (text, line, needle) in cases {
            match read_obj(text.as_bytes()) {
                Err(ExportError::ObjParse { line: l, message }) => {
                    assert_eq!(l, line, "{text:?}");
                    assert!(message.contains(needle), "{message:?} lacks {needle:?}");
                }
                other => panic!("{text:?} gave {other:?}"),
            }
        }
    }

    #[test]
    fn write_obj_rejects_bad_meshes() {
        let err = write_obj(&[[0.0; 3], [1.0, 0.0, 0.0]], &[[0, 1, 2]], Vec::new()).unwrap_err();
        assert!(matches!(
            err,
            ExportError::FaceIndex {
                at: At::Mesh,
                face: 0,
                index: 2,
                vertices: 2
            }
        ));
        let err = write_obj(
            &[[0.0; 3], [f32::NAN, 0.0, 0.0], [0.0; 3]],
            &[[0, 1, 2]],
            Vec::new(),
        )
        .unwrap_err();
        assert!(matches!(
            err,
            ExportError::NonFinite {
                at: At::Mesh,
                vertex: 1
            }
        ));
    }
}
