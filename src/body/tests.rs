use std::io::Write;

use super::*;
use crate::npy;

fn model() -> BodyModel {
    BodyModel::embedded().unwrap()
}

fn random_pose(seed: u64, scale: f32) -> [f32; POSE_LEN] {
    let mut s = seed;
    std::array::from_fn(|_| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (((s >> 40) as f32) / (1u64 << 24) as f32 - 0.5) * 2.0 * scale
    })
}

#[test]
fn embedded_model_has_the_documented_layout() {
    let m = model();
    assert_eq!(m.vertex_count(), 13348);
    assert_eq!(m.faces.len(), 26692);
    assert_eq!(m.num_betas, 10);
    assert!(m.posedirs.is_none());
    assert_eq!(m.parents[0], None);
    assert_eq!(
        m.parents[joint_index("left_elbow").unwrap()],
        Some(joint_index("left_shoulder").unwrap())
    );
    let mesh = crate::geometry::Mesh::new(m.v_template.clone(), m.faces.clone());
    mesh.check_manifold().unwrap();
    assert!(mesh.boundary_loops().unwrap().is_empty(), "the body is closed");
}

#[test]
fn rest_pose_reproduces_the_template() {
    let m = model();
    let shaped = m.shaped(&[0.0; 10]).unwrap();
    let posed = m.pose(&shaped, &[0.0; POSE_LEN], [0.0; 3]);
    for (a, b) in posed.vertices.iter().zip(&m.v_template) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-6);
        }
    }
    let moved = m.pose(&shaped, &[0.0; POSE_LEN], [0.5, -1.0, 2.0]);
    assert!((moved.vertices[100][2] - m.v_template[100][2] - 2.0).abs() < 1e-5);
}

#[test]
fn betas_change_height() {
    let m = model();
    let height = |b: f32| {
        let s = m.shaped(&[b]).unwrap();
        let (lo, hi) = crate::geometry::mesh::points_bounds(&s.vertices);
        hi[1] - lo[1]
    };
    // The model's README: beta1 +-2 spans about 1.49 m to 1.89 m.
    assert!(height(2.0) > height(0.0) + 0.1 && height(-2.0) < height(0.0) - 0.1);
    assert!(m.shaped(&[f32::NAN]).is_err());
    assert!(m.shaped(&[0.0; 11]).is_err());
}

#[test]
fn turning_one_joint_moves_only_its_subtree() {
    let m = model();
    let shaped = m.shaped(&[0.3, -0.5]).unwrap();
    let rest = m.pose(&shaped, &[0.0; POSE_LEN], [0.0; 3]);
    let elbow = joint_index("left_elbow").unwrap();
    let mut pose = [0.0f32; POSE_LEN];
    pose[elbow * 3 + 1] = 1.2;
    let posed = m.pose(&shaped, &pose, [0.0; 3]);
    let subtree = m.descendants(elbow);
    assert_eq!(subtree.len(), 3, "elbow, wrist, hand");
    let mut moved_heavy = 0;
    for (i, w) in m.weights.iter().enumerate() {
        let influence: f32 = subtree.iter().map(|&j| w[j]).sum();
        let d = crate::geometry::mesh::norm(crate::geometry::mesh::sub(posed.vertices[i], rest.vertices[i]));
        if influence == 0.0 {
            assert!(d < 1e-6, "vertex {i} without subtree weight moved {d}");
        } else if influence > 0.5 && d > 1e-3 {
            moved_heavy += 1;
        }
    }
    assert!(moved_heavy > 100);
}

#[test]
fn elbow_bent_90_degrees_puts_the_wrist_on_the_analytic_chain() {
    let m = model();
    let shaped = m.shaped(&[0.0; 10]).unwrap();
    let (shoulder, elbow, wrist) = (
        joint_index("left_shoulder").unwrap(),
        joint_index("left_elbow").unwrap(),
        joint_index("left_wrist").unwrap(),
    );
    let mut pose = [0.0f32; POSE_LEN];
    pose[elbow * 3 + 1] = -std::f32::consts::FRAC_PI_2; // about +y by -90 degrees
    pose[shoulder * 3 + 2] = 0.3;
    let posed = m.pose(&shaped, &pose, [0.1, 0.2, 0.3]);
    let j = &shaped.joints;
    let rot = |axis: [f64; 3], angle: f64, v: [f64; 3]| -> [f64; 3] {
        let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis.into()), angle);
        (r * nalgebra::Vector3::from(v)).into()
    };
    let d = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    // Shoulder rotates everything below it about the shoulder joint; the elbow then bends the forearm.
    let elbow_pos = {
        let r = rot([0.0, 0.0, 1.0], 0.3, d(j[elbow], j[shoulder]));
        [
            j[shoulder][0] + r[0] + 0.1,
            j[shoulder][1] + r[1] + 0.2,
            j[shoulder][2] + r[2] + 0.3,
        ]
    };
    let forearm = rot(
        [0.0, 0.0, 1.0],
        0.3,
        rot(
            [0.0, 1.0, 0.0],
            -std::f64::consts::FRAC_PI_2,
            d(j[wrist], j[elbow]),
        ),
    );
    let expected = [
        elbow_pos[0] + forearm[0],
        elbow_pos[1] + forearm[1],
        elbow_pos[2] + forearm[2],
    ];
    for k in 0..3 {
        assert!(
            (posed.joints[wrist][k] - expected[k]).abs() < 1e-6,
            "{:?} vs {expected:?}",
            posed.joints[wrist]
        );
    }
    // The forearm (3 degrees below horizontal at rest) now points close to the forward axis (+z).
    let f = d(posed.joints[wrist], posed.joints[elbow]);
    let along = rot([0.0, 0.0, 1.0], 0.3, [0.0, 0.0, 1.0]);
    let len = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    assert!((f[0] * along[0] + f[1] * along[1] + f[2] * along[2]) / len > 0.99);
}

#[test]
fn f32_skinning_matches_an_f64_reference() {
    let m = model();
    let shaped = m.shaped(&[1.0, 0.5, -0.5]).unwrap();
    let pose = random_pose(3, 0.6);
    let trans = [0.2, -0.1, 2.5];
    let posed = m.pose(&shaped, &pose, trans);
    let (world, _, _) = m.joint_transforms(&shaped.joints, &pose, trans);
    let mut worst = 0.0f64;
    for i in (0..m.vertex_count()).step_by(7) {
        let v = shaped.vertices[i];
        let mut acc = [0.0f64; 3];
        for jn in 0..NUM_JOINTS {
            let w = m.weights[i][jn] as f64;
            if w == 0.0 {
                continue;
            }
            let jp = shaped.joints[jn];
            let local =
                nalgebra::Vector4::new(v[0] as f64 - jp[0], v[1] as f64 - jp[1], v[2] as f64 - jp[2], 1.0);
            let p = world[jn] * local;
            for k in 0..3 {
                acc[k] += w * p[k];
            }
        }
        for k in 0..3 {
            worst = worst.max((acc[k] - posed.vertices[i][k] as f64).abs());
        }
    }
    assert!(worst < 2e-6, "f32 LBS off by {worst} m");
}

/// Writes an SMPL-layout .npz the way the official SMPL files are laid out (uint32 root parent,
/// posedirs present), from the embedded model's arrays.
fn write_smpl_layout(m: &BodyModel, posedirs: &[f32], path: &std::path::Path) {
    let n = m.vertex_count();
    let flat3 = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<f32>>();
    let mut jr = vec![0.0f32; NUM_JOINTS * n];
    for (j, row) in m.j_regressor.iter().enumerate() {
        for &(i, w) in row {
            jr[j * n + i as usize] = w;
        }
    }
    let mut shapedirs = vec![0.0f32; n * 3 * 10];
    shapedirs.copy_from_slice(&m.shapedirs);
    let kintree: Vec<u8> = {
        let mut k = Vec::new();
        for j in 0..NUM_JOINTS {
            k.extend_from_slice(&m.parents[j].map_or(u32::MAX, |p| p as u32).to_le_bytes());
        }
        for j in 0..NUM_JOINTS as u32 {
            k.extend_from_slice(&j.to_le_bytes());
        }
        k
    };
    let kt_npy = {
        // uint32 kintree, as SMPL ships it.
        let mut bytes = npy::encode_npy_u8(&[kintree.len()], &kintree);
        let text_end = bytes.iter().position(|&b| b == b'\n').unwrap();
        let header = String::from_utf8_lossy(&bytes[10..text_end]).to_string();
        let new_header = header
            .replace("'|u1'", "'<u4'")
            .replace(&format!("({},)", kintree.len()), "(2, 24)");
        let mut h = new_header.trim_end().to_string();
        while (10 + h.len() + 1) % 64 != 0 {
            h.push(' ');
        }
        h.push('\n');
        let mut out = bytes[..8].to_vec();
        out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(&kintree);
        bytes.clear();
        out
    };
    let faces: Vec<i32> = m.faces.iter().flatten().map(|&i| i as i32).collect();
    let entries: Vec<(&str, Vec<u8>)> = vec![
        (
            "v_template.npy",
            npy::encode_npy_f32(&[n, 3], &flat3(&m.v_template)),
        ),
        ("f.npy", npy::encode_npy_i32(&[faces.len() / 3, 3], &faces)),
        (
            "weights.npy",
            npy::encode_npy_f32(
                &[n, NUM_JOINTS],
                &m.weights.iter().flatten().copied().collect::<Vec<_>>(),
            ),
        ),
        ("J_regressor.npy", npy::encode_npy_f32(&[NUM_JOINTS, n], &jr)),
        ("kintree_table.npy", kt_npy),
        ("shapedirs.npy", npy::encode_npy_f32(&[n, 3, 10], &shapedirs)),
        ("posedirs.npy", npy::encode_npy_f32(&[n, 3, 207], posedirs)),
    ];
    let file = std::fs::File::create(path).unwrap();
    let mut zip = zip::ZipWriter::new(file);
    for (name, bytes) in entries {
        zip.start_file(name, zip::write::SimpleFileOptions::default())
            .unwrap();
        zip.write_all(&bytes).unwrap();
    }
    zip.finish().unwrap();
}

#[test]
fn smpl_layout_file_loads_and_poses_like_the_in_memory_model() {
    let m = model();
    let n = m.vertex_count();
    let posedirs: Vec<f32> = (0..n * 3 * 207)
        .map(|i| ((i % 97) as f32 - 48.0) * 1e-5)
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("SMPL_TEST.npz");
    write_smpl_layout(&m, &posedirs, &path);
    let loaded = BodyModel::load(&path).unwrap();
    assert_eq!(loaded.parents, m.parents);
    let mut in_memory = m.clone();
    in_memory.posedirs = Some(posedirs);
    let pose = random_pose(11, 0.5);
    let betas = [0.5, -1.0, 0.2];
    let a = loaded.pose(&loaded.shaped(&betas).unwrap(), &pose, [0.0, 0.1, 3.0]);
    let b = in_memory.pose(&in_memory.shaped(&betas).unwrap(), &pose, [0.0, 0.1, 3.0]);
    let worst = a
        .vertices
        .iter()
        .zip(&b.vertices)
        .map(|(x, y)| (0..3).map(|k| (x[k] - y[k]).abs()).fold(0.0f32, f32::max))
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-6, "file and in-memory model differ by {worst} m");
    // Pose blend shapes do move the surface.
    let c = m.pose(&m.shaped(&betas).unwrap(), &pose, [0.0, 0.1, 3.0]);
    assert!(
        a.vertices
            .iter()
            .zip(&c.vertices)
            .any(|(x, y)| (x[0] - y[0]).abs() > 1e-4)
    );
    // And the environment variable selects it.
    let resolved = {
        // SAFETY of the test: no other test reads this variable.
        unsafe { std::env::set_var(model::BODY_MODEL_ENV, &path) };
        let r = BodyModel::resolve(None).unwrap();
        unsafe { std::env::remove_var(model::BODY_MODEL_ENV) };
        r
    };
    assert!(resolved.posedirs.is_some());
}

#[test]
fn broken_files_name_the_key() {
    let m = model();
    let arrays = npy::read_npz(std::io::Cursor::new(model::EMBEDDED_NPZ), 1 << 30).unwrap();
    let mut missing = arrays.clone();
    missing.remove("J_regressor");
    let e = BodyModel::from_arrays("x.npz", &missing).unwrap_err().to_string();
    assert!(e.contains("J_regressor"), "{e}");

    let mut wrong = arrays.clone();
    wrong.insert(
        "weights".into(),
        npy::parse_npy(
            "weights",
            &npy::encode_npy_f32(&[m.vertex_count(), 23], &vec![0.0; m.vertex_count() * 23]),
        )
        .unwrap(),
    );
    let e = BodyModel::from_arrays("x.npz", &wrong).unwrap_err().to_string();
    assert!(e.contains("weights") && e.contains("23"), "{e}");

    let mut nan = arrays;
    let mut v: Vec<f32> = m.v_template.iter().flatten().copied().collect();
    v[5] = f32::NAN;
    nan.insert(
        "v_template".into(),
        npy::parse_npy("v_template", &npy::encode_npy_f32(&[m.vertex_count(), 3], &v)).unwrap(),
    );
    let e = BodyModel::from_arrays("x.npz", &nan).unwrap_err().to_string();
    assert!(e.contains("v_template") && e.contains("not finite"), "{e}");

    assert!(BodyModel::from_npz_bytes("junk.npz", b"not a zip").is_err());
}

mod field {
    use super::*;
    use std::sync::OnceLock;

    fn field() -> &'static (BodyModel, SkinningField) {
        static F: OnceLock<(BodyModel, SkinningField)> = OnceLock::new();
        F.get_or_init(|| {
            let m = model();
            let f = SkinningField::build(&m.v_template, &m.weights, 96, skinning::DEFAULT_MARGIN);
            (m, f)
        })
    }

    #[test]
    fn agrees_with_the_model_at_body_vertices() {
        let (m, f) = field();
        let mut errors: Vec<f32> = m
            .v_template
            .iter()
            .zip(&m.weights)
            .map(|(v, w)| f.weights_at(*v).iter().zip(w).map(|(a, b)| (a - b).abs()).sum())
            .collect();
        errors.sort_by(f32::total_cmp);
        let mean = errors.iter().sum::<f32>() / errors.len() as f32;
        let p90 = errors[errors.len() * 9 / 10];
        assert!(mean < 0.05, "mean L1 {mean}");
        assert!(p90 < 0.15, "90th percentile L1 {p90}");
    }

    #[test]
    fn weights_sum_to_one_everywhere() {
        let (_, f) = field();
        let mut s = 5u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 24) as f32
        };
        for _ in 0..2000 {
            let p = [rnd() * 3.0 - 1.5, rnd() * 3.0 - 1.5, rnd() * 2.0 - 1.0];
            let w = f.weights_at(p);
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            assert!(w.iter().all(|&x| x >= 0.0));
        }
    }

    #[test]
    fn analytic_gradient_matches_central_differences() {
        let (m, f) = field();
        let h = 1e-3f64;
        let (origin, cell, dims) = (f.origin(), f.cell_size(), f.dims());
        let mut checked = 0;
        for i in (0..m.vertex_count()).step_by(97) {
            // Move each sample to the middle part of its cell: the gradient jumps across cell faces.
            let v = m.v_template[i];
            let p: [f32; 3] = std::array::from_fn(|a| {
                let c = ((v[a] - origin[a]) / cell)
                    .floor()
                    .clamp(0.0, (dims[a] - 2) as f32);
                origin[a] + cell * (c + 0.3 + 0.4 * ((i * (a + 1)) % 7) as f32 / 7.0)
            });
            let (_, g) = f.weights_and_gradient(p);
            for a in 0..3 {
                let mut lo = p;
                let mut hi = p;
                lo[a] -= h as f32;
                hi[a] += h as f32;
                let (wl, wh) = (f.weights_at(lo), f.weights_at(hi));
                for j in 0..NUM_JOINTS {
                    let numeric = (wh[j] as f64 - wl[j] as f64) / (2.0 * h);
                    let tol = 5e-3 + 1e-2 * numeric.abs();
                    assert!(
                        (numeric - g[j][a] as f64).abs() < tol,
                        "vertex {i} joint {j} axis {a}: {numeric} vs {}",
                        g[j][a]
                    );
                    checked += (numeric.abs() > 0.1) as usize;
                }
            }
        }
        assert!(
            checked > 50,
            "the samples must include places where the weights change"
        );
    }

    #[test]
    fn field_skinning_follows_the_body() {
        let (m, f) = field();
        let shaped = m.shaped(&[0.0; 10]).unwrap();
        let mut pose = [0.0f32; POSE_LEN];
        pose[joint_index("left_shoulder").unwrap() * 3 + 2] = -0.8;
        pose[joint_index("right_knee").unwrap() * 3] = 0.7;
        let posed = m.pose(&shaped, &pose, [0.0, 0.0, 2.0]);
        let moved = f.lbs(&m.v_template, &posed.skinning);
        let mut errs: Vec<f32> = moved
            .iter()
            .zip(&posed.vertices)
            .map(|(a, b)| crate::geometry::mesh::norm(crate::geometry::mesh::sub(*a, *b)))
            .collect();
        errs.sort_by(f32::total_cmp);
        let mean = errs.iter().sum::<f32>() / errs.len() as f32;
        assert!(mean < 0.005, "mean {mean} m");
    }
}
