//! Invalid sequences are rejected by every writer with an error naming the garment and frame, before
//! any byte is written, and never by a panic.

mod export_common;

use std::io::Cursor;

use export_common::sample_sequence;
use recmv::export::{At, ExportError, Sequence, write_frames_zip, write_garment_glb, write_glb};

/// Runs all three writers; they must agree on the error and leave their outputs empty.
fn all_writers_fail(seq: &Sequence) -> ExportError {
    let mut glb = Vec::new();
    let err = write_glb(seq, &mut glb).unwrap_err();
    assert!(glb.is_empty());
    let mut single = Vec::new();
    let single_err = write_garment_glb(seq, 0, &mut single).unwrap_err();
    assert!(single.is_empty());
    assert_eq!(single_err.to_string(), err.to_string());
    let mut zip = Cursor::new(Vec::new());
    let zip_err = write_frames_zip(seq, &mut zip).unwrap_err();
    assert!(zip.get_ref().is_empty());
    assert_eq!(zip_err.to_string(), err.to_string());
    err
}

#[test]
fn a_frame_with_a_missing_vertex_names_garment_and_frame() {
    let mut seq = sample_sequence(4, 30.0);
    seq.garments[1].frames[2].pop();
    let err = all_writers_fail(&seq);
    match &err {
        ExportError::VertexCount {
            at: At::Frame { garment, frame: 2 },
            expected: 144,
            found: 143,
        } => {
            assert_eq!(garment, "pants")
        }
        other => panic!("unexpected {other:?}"),
    }
    assert_eq!(
        err.to_string(),
        "garment \"pants\" frame 2 has 143 vertices, expected 144 (the canonical count)"
    );
}

#[test]
fn nan_positions_name_garment_frame_and_vertex() {
    let mut seq = sample_sequence(5, 30.0);
    seq.garments[0].frames[4][17][2] = f32::NAN;
    let err = all_writers_fail(&seq);
    assert!(matches!(
        &err,
        ExportError::NonFinite { at: At::Frame { garment, frame: 4 }, vertex: 17 } if garment == "long_sleeve_upper"
    ));
    assert_eq!(
        err.to_string(),
        "garment \"long_sleeve_upper\" frame 4: vertex 17 has a non-finite coordinate"
    );

    let mut seq = sample_sequence(2, 30.0);
    seq.garments[1].canonical[3][0] = f32::NEG_INFINITY;
    let err = all_writers_fail(&seq);
    assert!(
        matches!(&err, ExportError::NonFinite { at: At::Canonical { garment }, vertex: 3 } if garment == "pants")
    );
}

#[test]
fn out_of_range_face_indices_name_the_garment_and_face() {
    let mut seq = sample_sequence(2, 30.0);
    seq.garments[1].faces[10][1] = 144;
    let err = all_writers_fail(&seq);
    assert!(matches!(
        &err,
        ExportError::FaceIndex { at: At::Garment { garment }, face: 10, index: 144, vertices: 144 }
            if garment == "pants"
    ));
    assert_eq!(
        err.to_string(),
        "garment \"pants\": face 10 refers to vertex 144, but there are 144 vertices"
    );
}

#[test]
fn bad_fps_and_empty_sequences_are_rejected() {
    for fps in [0.0, -30.0, f32::NAN, f32::INFINITY] {
        let mut seq = sample_sequence(2, 30.0);
        seq.fps = fps;
        assert!(
            matches!(all_writers_fail(&seq), ExportError::InvalidFps { .. }),
            "fps {fps}"
        );
    }
    let mut seq = sample_sequence(2, 30.0);
    seq.garments.iter_mut().for_each(|g| g.frames.clear());
    assert!(
        matches!(all_writers_fail(&seq), ExportError::NoFrames { garment } if garment == "long_sleeve_upper")
    );
    let mut seq = sample_sequence(3, 30.0);
    seq.garments[1].frames.pop();
    assert!(matches!(
        all_writers_fail(&seq),
        ExportError::FrameCount {
            expected: 3,
            found: 2,
            ..
        }
    ));
}
