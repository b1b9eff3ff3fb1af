//! Animated .glb export checked by decoding it with the `gltf` crate: positions per frame, normals,
//! names and extras, timing, and the sample file CI hands to the Khronos validator.

mod export_common;

use export_common::{max_error, sample_sequence, unit_sphere};
use gltf::animation::Interpolation;
use recmv::export::{
    BodyTrack, GarmentTrack, Sequence, read_glb, write_garment_glb, write_glb, write_glb_with_body,
};
use recmv::garment::GarmentType;
use recmv::geometry::mesh::{dot, norm, normalize, sub, vertex_normals};

fn encode(seq: &Sequence) -> Vec<u8> {
    let mut out = Vec::new();
    write_glb(seq, &mut out).unwrap();
    out
}

#[test]
fn every_frame_of_every_garment_round_trips_within_a_tenth_of_a_millimetre() {
    let seq = sample_sequence(7, 30.0);
    let decoded = read_glb(&encode(&seq)).unwrap();
    assert_eq!(decoded.garments.len(), 2);
    for (track, garment) in seq.garments.iter().zip(&decoded.garments) {
        assert_eq!(garment.faces, track.faces);
        assert_eq!(garment.frames.len(), 7);
        for (k, (got, want)) in garment.frames.iter().zip(&track.frames).enumerate() {
            let err = max_error(got, want);
            assert!(err < 1e-4, "{} frame {k}: error {err} m", track.name);
            // Base plus one f32 delta is within a few ulps of metres-scale coordinates.
            assert!(err < 2e-6, "{} frame {k}: error {err} m", track.name);
        }
    }
}

#[test]
fn normals_follow_each_frame_and_are_unit_length() {
    let seq = sample_sequence(5, 30.0);
    let decoded = read_glb(&encode(&seq)).unwrap();
    for (track, garment) in seq.garments.iter().zip(&decoded.garments) {
        for (k, normals) in garment.normals.iter().enumerate() {
            let want = vertex_normals(&track.frames[k], &track.faces);
            for (v, (n, w)) in normals.iter().zip(&want).enumerate() {
                assert!(
                    (norm(*n) - 1.0).abs() < 1e-4,
                    "{} frame {k} vertex {v}",
                    track.name
                );
                assert!(
                    dot(*n, *w) > 0.9999,
                    "{} frame {k} vertex {v}: {n:?} vs {w:?}",
                    track.name
                );
            }
        }
    }
}

#[test]
fn sphere_normals_point_outwards_in_every_frame() {
    let (unit, faces) = unit_sphere(16, 24);
    let centres = [[0.0, 0.0, 2.0], [0.1, -0.2, 2.5], [-0.3, 0.1, 3.0]];
    let radii = [0.2, 0.25, 0.1];
    let frames: Vec<Vec<[f32; 3]>> = centres
        .iter()
        .zip(radii)
        .map(|(c, r)| {
            unit.iter()
                .map(|p| [c[0] + r * p[0], c[1] + r * p[1], c[2] + r * p[2]])
                .collect()
        })
        .collect();
    let seq = Sequence {
        fps: 25.0,
        garments: vec![GarmentTrack {
            name: "ball".into(),
            garment_type: GarmentType::Tube,
            faces,
            canonical: unit.clone(),
            frames,
            colours: None,
        }],
    };
    let decoded = read_glb(&encode(&seq)).unwrap();
    let garment = &decoded.garments[0];
    for (k, (positions, normals)) in garment.frames.iter().zip(&garment.normals).enumerate() {
        for (v, (p, n)) in positions.iter().zip(normals).enumerate() {
            let outward = normalize(sub(*p, centres[k]));
            assert!(
                (norm(*n) - 1.0).abs() < 1e-4,
                "frame {k} vertex {v}: |n| = {}",
                norm(*n)
            );
            assert!(
                dot(*n, outward) > 0.98,
                "frame {k} vertex {v}: {n:?} vs outward {outward:?}"
            );
        }
    }
}

#[test]
fn nodes_and_extras_name_the_garment_types() {
    let seq = sample_sequence(3, 30.0);
    let decoded = read_glb(&encode(&seq)).unwrap();
    assert_eq!(decoded.generator.as_deref(), Some("recmv"));
    assert_eq!(decoded.animation_name.as_deref(), Some("garments"));
    let names: Vec<&str> = decoded.garments.iter().map(|g| g.node_name.as_str()).collect();
    assert_eq!(names, ["long_sleeve_upper", "pants (long_pants)"]);
    let upper = &decoded.garments[0].extras;
    assert_eq!(upper["garment_type"], "long_sleeve_upper");
    assert_eq!(upper["name"], "long_sleeve_upper");
    assert_eq!(
        upper["curves"],
        serde_json::json!(["neck", "left_cuff", "right_cuff", "upper_bottom"])
    );
    let pants = &decoded.garments[1];
    assert_eq!(pants.extras["garment_type"], "long_pants");
    assert_eq!(pants.extras["name"], "pants");
    assert_eq!(pants.extras["frames"], 3);
    assert_eq!(pants.mesh_name.as_deref(), Some("pants"));
}

/// Rotates `p` by the unit quaternion `q` = (x, y, z, w).
fn rotate(q: [f32; 4], p: [f32; 3]) -> [f32; 3] {
    let u = [q[0], q[1], q[2]];
    let w = q[3];
    let uxp = recmv::geometry::mesh::cross(u, p);
    let t = [2.0 * uxp[0], 2.0 * uxp[1], 2.0 * uxp[2]];
    let uxt = recmv::geometry::mesh::cross(u, t);
    [
        p[0] + w * t[0] + uxt[0],
        p[1] + w * t[1] + uxt[1],
        p[2] + w * t[2] + uxt[2],
    ]
}

#[test]
fn the_root_turns_opencv_axes_upright_and_garment_nodes_stay_identity() {
    let decoded = read_glb(&encode(&sample_sequence(2, 30.0))).unwrap();
    assert_eq!(decoded.root_rotations, vec![[1.0, 0.0, 0.0, 0.0]]);
    assert!(decoded.garments.iter().all(|g| g.identity_transform));
    // The head is above the feet: smaller y in OpenCV axes, larger y in glTF's y-up view.
    let head = rotate(decoded.root_rotations[0], [0.0, -0.8, 2.0]);
    let feet = rotate(decoded.root_rotations[0], [0.0, 0.9, 2.0]);
    assert!((head[1] - 0.8).abs() < 1e-6 && (feet[1] + 0.9).abs() < 1e-6);
    assert!(head[1] > feet[1]);
    // In front of the camera (z forward) becomes -z: in front of a default glTF camera looking down -z.
    assert!((head[2] + 2.0).abs() < 1e-6);
}

#[test]
fn keyframes_are_k_over_fps_with_step_interpolation() {
    let seq = sample_sequence(9, 24.0);
    let decoded = read_glb(&encode(&seq)).unwrap();
    for garment in &decoded.garments {
        assert_eq!(garment.interpolation, Interpolation::Step);
        let want: Vec<f32> = (0..9).map(|k| k as f32 / 24.0).collect();
        assert_eq!(garment.times, want);
        assert_eq!(garment.times[8], 1.0 / 3.0);
    }
}

#[test]
fn a_single_garment_glb_holds_only_that_garment() {
    let seq = sample_sequence(4, 30.0);
    let mut out = Vec::new();
    write_garment_glb(&seq, 1, &mut out).unwrap();
    let decoded = read_glb(&out).unwrap();
    assert_eq!(decoded.garments.len(), 1);
    let pants = &decoded.garments[0];
    assert_eq!(pants.extras["garment_type"], "long_pants");
    for (got, want) in pants.frames.iter().zip(&seq.garments[1].frames) {
        assert!(max_error(got, want) < 1e-4);
    }
    // Smaller than the full file by about the other garment's share.
    assert!(out.len() < encode(&seq).len());
}

#[test]
fn a_one_frame_sequence_still_exports_and_decodes() {
    let seq = sample_sequence(1, 30.0);
    let decoded = read_glb(&encode(&seq)).unwrap();
    assert_eq!(decoded.garments[0].times, vec![0.0]);
    assert!(max_error(&decoded.garments[0].frames[0], &seq.garments[0].frames[0]) < 1e-6);
}

/// Writes the file that CI runs through the Khronos validator (`node scripts/validate-gltf.mjs`).
#[test]
fn writes_the_sample_for_the_validator() {
    let target = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap()
        .to_path_buf();
    let dir = target.join("test-artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("export_sample.glb");
    let seq = sample_sequence(12, 30.0);
    let mut file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    write_glb(&seq, &mut file).unwrap();
    drop(file);
    let decoded = read_glb(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(decoded.garments.len(), 2);
    assert_eq!(decoded.garments[1].frames.len(), 12);
}

/// Writes a coloured sequence with the body for the validator, and reads back what a viewer would: the
/// body as its own animated node, COLOR_0 as the sRGB colours' linear values.
#[test]
fn writes_a_coloured_sample_with_the_body_for_the_validator() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap()
        .join("test-artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    let mut seq = sample_sequence(6, 30.0);
    // sRGB 0, 188 and 255 are linear 0, 0.5029 and 1 (IEC 61966-2-1).
    let levels = [0u8, 188, 255];
    for g in &mut seq.garments {
        let n = g.canonical.len();
        g.colours = Some(
            (0..n)
                .map(|v| [levels[v % 3], levels[(v + 1) % 3], 188])
                .collect(),
        );
    }
    let body = export_common::tube("body", GarmentType::Tube, 8, 12, 6);
    let body = BodyTrack {
        faces: body.faces,
        frames: body.frames,
    };
    let mut bytes = Vec::new();
    write_glb_with_body(&seq, Some(&body), &mut bytes).unwrap();
    std::fs::write(dir.join("export_coloured_body.glb"), &bytes).unwrap();
    let decoded = read_glb(&bytes).unwrap();
    assert_eq!(decoded.garments.len(), 3);
    let b = &decoded.garments[2];
    assert_eq!(b.node_name, "body");
    assert_eq!(b.extras["body"], true);
    assert!(b.colours.is_none());
    assert!(max_error(&b.frames[5], &body.frames[5]) < 1e-5);
    let linear = [0.0f32, 0.5029, 1.0];
    for g in &decoded.garments[..2] {
        let colours = g.colours.as_ref().unwrap();
        for (v, c) in colours.iter().enumerate() {
            let want = [linear[v % 3], linear[(v + 1) % 3], 0.5029];
            assert!((0..3).all(|i| (c[i] - want[i]).abs() < 1e-3), "vertex {v}: {c:?}");
        }
    }
    // A body of another frame count is refused, naming it.
    let short = BodyTrack {
        faces: body.faces.clone(),
        frames: body.frames[..5].to_vec(),
    };
    let err = write_glb_with_body(&seq, Some(&short), Vec::new()).unwrap_err();
    assert!(err.to_string().contains("\"body\" has 5 frames"), "{err}");
}
