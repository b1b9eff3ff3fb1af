//! OBJ round trips and `meshes.zip`: entry names in REC-MV's `<garment>_%06d.obj` layout, each entry
//! decoding to exactly its frame.

mod export_common;

use std::io::{Cursor, Read};

use export_common::{sample_sequence, unit_sphere};
use recmv::export::{read_obj, write_frames_zip, write_obj};

#[test]
fn obj_round_trip_is_exact() {
    let seq = sample_sequence(3, 30.0);
    let track = &seq.garments[0];
    let mut text = Vec::new();
    write_obj(&track.frames[2], &track.faces, &mut text).unwrap();
    let mesh = read_obj(text.as_slice()).unwrap();
    // Shortest round-trip formatting gives back the very same f32s.
    assert_eq!(mesh.vertices, track.frames[2]);
    assert_eq!(mesh.faces, track.faces);
    let text = String::from_utf8(text).unwrap();
    assert_eq!(
        text.lines().filter(|l| l.starts_with("vn ")).count(),
        track.canonical.len()
    );
}

#[test]
fn obj_normals_of_a_sphere_point_outwards() {
    let (vertices, faces) = unit_sphere(10, 16);
    let mut text = Vec::new();
    write_obj(&vertices, &faces, &mut text).unwrap();
    let normals: Vec<[f32; 3]> = String::from_utf8(text)
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("vn "))
        .map(|l| {
            let c: Vec<f32> = l.split(' ').map(|t| t.parse().unwrap()).collect();
            [c[0], c[1], c[2]]
        })
        .collect();
    assert_eq!(normals.len(), vertices.len());
    for (p, n) in vertices.iter().zip(&normals) {
        // Unit sphere at the origin: the outward direction is the position itself.
        assert!(recmv::geometry::mesh::dot(*p, *n) > 0.98, "{p:?} {n:?}");
    }
}

#[test]
fn frames_zip_has_one_obj_per_garment_per_frame_named_like_rec_mv() {
    let seq = sample_sequence(4, 30.0);
    let mut bytes = Cursor::new(Vec::new());
    write_frames_zip(&seq, &mut bytes).unwrap();
    let mut archive = zip::ZipArchive::new(Cursor::new(bytes.into_inner())).unwrap();
    let names: Vec<String> = (0..archive.len())
        .map(|i| archive.by_index(i).unwrap().name().unwrap().into_owned())
        .collect();
    let want = [
        "long_sleeve_upper_000000.obj",
        "long_sleeve_upper_000001.obj",
        "long_sleeve_upper_000002.obj",
        "long_sleeve_upper_000003.obj",
        "pants_000000.obj",
        "pants_000001.obj",
        "pants_000002.obj",
        "pants_000003.obj",
    ];
    assert_eq!(names, want);
    for (g, track) in seq.garments.iter().enumerate() {
        for (k, frame) in track.frames.iter().enumerate() {
            let mut text = Vec::new();
            archive
                .by_index(g * 4 + k)
                .unwrap()
                .read_to_end(&mut text)
                .unwrap();
            let mesh = read_obj(text.as_slice()).unwrap();
            assert_eq!(&mesh.vertices, frame, "{} frame {k}", track.name);
            assert_eq!(mesh.faces, track.faces);
        }
    }
}

#[test]
fn frames_zip_numbers_past_six_digits_without_truncating() {
    assert_eq!(recmv::export::frame_entry_name("skirt", 7), "skirt_000007.obj");
    assert_eq!(
        recmv::export::frame_entry_name("skirt", 1_234_567),
        "skirt_1234567.obj"
    );
}
