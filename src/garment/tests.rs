use std::sync::OnceLock;

use super::*;
use crate::body::{BodyModel, joint_index};
use crate::geometry::PointGrid;
use crate::geometry::mesh::{add, dot, scale, sub, vertex_normals};

fn body() -> &'static BodyModel {
    static B: OnceLock<BodyModel> = OnceLock::new();
    B.get_or_init(|| BodyModel::embedded().unwrap())
}

fn templates(betas: &[f32]) -> Vec<Template> {
    let b = body();
    let shaped = b.shaped(betas).unwrap();
    GarmentType::ALL
        .iter()
        .map(|&g| make_template(b, &shaped, g).unwrap())
        .collect()
}

/// Signed distance sign of `p` against the body: positive outside, from the nearest vertex's normal.
fn outside_distances(points: &[[f32; 3]], body_vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<f32> {
    let normals = vertex_normals(body_vertices, faces);
    let grid = PointGrid::new(body_vertices, None);
    points
        .iter()
        .map(|p| {
            let (i, _) = grid.nearest(*p).unwrap();
            dot(sub(*p, body_vertices[i as usize]), normals[i as usize])
        })
        .collect()
}

#[test]
fn every_template_is_an_open_manifold_whose_loops_are_its_curves() {
    for betas in [&[0.0f32; 10][..], &[2.0, -1.5, 1.5], &[-2.0, 1.5, -1.0]] {
        for t in templates(betas) {
            t.check().unwrap();
            let loops = t.mesh.boundary_loops().unwrap();
            assert_eq!(loops.len(), t.garment_type.curves().len(), "{}", t.garment_type);
            assert_eq!(t.mesh.component_count(), 1, "{} is one piece", t.garment_type);
            for (name, curve) in &t.curves {
                assert!(
                    curve.len() >= 16,
                    "{} {name}: {} vertices",
                    t.garment_type,
                    curve.len()
                );
                // Closed and ordered: consecutive vertices (and last to first) share a boundary edge.
                let counts = t.mesh.edge_face_counts();
                for k in 0..curve.len() {
                    let (a, b) = (curve[k], curve[(k + 1) % curve.len()]);
                    assert_eq!(
                        counts.get(&(a.min(b), a.max(b))),
                        Some(&1),
                        "{} {name} edge {k}",
                        t.garment_type
                    );
                }
            }
        }
    }
}

#[test]
fn templates_lie_outside_the_body() {
    let b = body();
    for betas in [&[0.0f32; 10][..], &[1.5, 1.0, 2.0]] {
        let shaped = b.shaped(betas).unwrap();
        for g in GarmentType::ALL {
            let t = make_template(b, &shaped, g).unwrap();
            let d = outside_distances(&t.mesh.vertices, &shaped.vertices, &b.faces);
            let inside = d.iter().filter(|&&x| x <= 0.0).count();
            let min = d.iter().copied().fold(f32::INFINITY, f32::min);
            assert_eq!(inside, 0, "{g}: {inside} vertices inside the body (min {min})");
        }
    }
}

#[test]
fn curves_sit_where_their_names_say() {
    let b = body();
    let shaped = b.shaped(&[0.0; 10]).unwrap();
    let j = |n: &str| shaped.joints[joint_index(n).unwrap()].map(|x| x as f32);
    for t in templates(&[0.0; 10]) {
        let centroid = |c: CurveName| -> [f32; 3] {
            let l = t.curve(c).unwrap();
            let mut s = [0.0f32; 3];
            for &v in l {
                for k in 0..3 {
                    s[k] += t.mesh.vertices[v as usize][k] / l.len() as f32;
                }
            }
            s
        };
        for &(name, _) in &t.curves {
            let c = centroid(name);
            match name {
                CurveName::Neck => assert!(c[1] > j("spine3")[1] - 0.03, "{} neck at {c:?}", t.garment_type),
                CurveName::LeftCuff => assert!(c[0] > j("left_shoulder")[0] - 0.05),
                CurveName::RightCuff => assert!(c[0] < j("right_shoulder")[0] + 0.05),
                CurveName::LeftPant => assert!(c[0] > 0.0 && c[1] < j("left_hip")[1]),
                CurveName::RightPant => assert!(c[0] < 0.0 && c[1] < j("right_hip")[1]),
                // A top's hem near the pelvis; a bottom's waist above it, under the top's hem, below the
                // top of the hip bones (spine1).
                CurveName::UpperBottom if t.garment_type.is_bottom() => {
                    assert!(
                        c[1] > j("pelvis")[1] + 0.03 && c[1] < j("spine1")[1],
                        "{} waist at {c:?}",
                        t.garment_type
                    )
                }
                CurveName::UpperBottom => assert!((c[1] - j("pelvis")[1]).abs() < 0.05),
                CurveName::BottomCurve | CurveName::Opening => {}
            }
        }
        if let (Some(l), Some(r)) = (t.curve(CurveName::LeftCuff), t.curve(CurveName::RightCuff)) {
            assert_eq!(
                l.len(),
                r.len(),
                "{}: the body is symmetric, so are its cuffs",
                t.garment_type
            );
        }
    }
}

#[test]
fn dresses_and_skirts_hang_free_around_both_legs() {
    let b = body();
    let shaped = b.shaped(&[0.0; 10]).unwrap();
    let knee = |n: &str| shaped.joints[joint_index(n).unwrap()].map(|x| x as f32);
    for g in [GarmentType::Dress, GarmentType::Skirt] {
        let t = make_template(b, &shaped, g).unwrap();
        let hem: Vec<[f32; 2]> = t
            .curve(CurveName::BottomCurve)
            .unwrap()
            .iter()
            .map(|&v| t.mesh.vertices[v as usize])
            .map(|p| [p[0], p[2]])
            .collect();
        // The hem is one loop around both legs, so it encloses both knees seen from above.
        for k in ["left_knee", "right_knee"] {
            let p = knee(k);
            assert!(
                winding_contains(&hem, [p[0], p[2]]),
                "{g}: hem does not enclose the {k}"
            );
        }
        // Below the hips nothing of it is glued to the legs: every hem vertex stands off the body.
        let hem3: Vec<[f32; 3]> = t
            .curve(CurveName::BottomCurve)
            .unwrap()
            .iter()
            .map(|&v| t.mesh.vertices[v as usize])
            .collect();
        let d = outside_distances(&hem3, &shaped.vertices, &b.faces);
        assert!(d.iter().all(|&x| x > 0.01), "{g}: hem touches the legs");
    }
}

fn winding_contains(poly: &[[f32; 2]], p: [f32; 2]) -> bool {
    let mut inside = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
            inside = !inside;
        }
    }
    inside
}

#[test]
fn committed_templates_are_what_the_embedded_body_makes() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("templates/garments");
    for t in templates(&[0.0; 10]) {
        let saved = Template::load(&dir, t.garment_type).unwrap();
        assert_eq!(
            saved.mesh.faces, t.mesh.faces,
            "{}: regenerate with `recmv templates --out templates/garments`",
            t.garment_type
        );
        assert_eq!(saved.curves, t.curves);
        let worst = saved
            .mesh
            .vertices
            .iter()
            .zip(&t.mesh.vertices)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0f32, f32::max))
            .fold(0.0f32, f32::max);
        assert!(worst < 2e-6, "{}: {worst}", t.garment_type);
    }
}

#[test]
fn save_and_load_round_trip_and_reject_a_broken_curve_file() {
    let t = templates(&[0.0; 10]).remove(1);
    let dir = tempfile::tempdir().unwrap();
    t.save(dir.path()).unwrap();
    let back = Template::load(dir.path(), t.garment_type).unwrap();
    assert_eq!(back.curves, t.curves);
    let json = dir.path().join(format!("{}.curves.json", t.garment_type));
    let text = std::fs::read_to_string(&json)
        .unwrap()
        .replacen("\"neck\"", "\"opening\"", 1);
    std::fs::write(&json, text).unwrap();
    let e = Template::load(dir.path(), t.garment_type)
        .unwrap_err()
        .to_string();
    assert!(e.contains("do not match"), "{e}");
}

/// Where a top hangs over a bottom's waist, the bottom's waistband is the inner layer: every band vertex
/// is nearer the skin than any of the top's at those heights, as the garments are worn.
#[test]
fn a_bottoms_waistband_lies_under_a_tops_hem() {
    let b = body();
    let shaped = b.shaped(&[0.0; 10]).unwrap();
    let waist_of = |t: &crate::garment::Template| -> f32 {
        let l = t.curve(CurveName::UpperBottom).unwrap();
        l.iter().map(|&v| t.mesh.vertices[v as usize][1]).sum::<f32>() / l.len() as f32
    };
    for bottom in [
        GarmentType::LongPants,
        GarmentType::ShortPants,
        GarmentType::Skirt,
    ] {
        let bt = make_template(b, &shaped, bottom).unwrap();
        for top in [GarmentType::ShortSleeveUpper, GarmentType::LongSleeveUpper] {
            let tt = make_template(b, &shaped, top).unwrap();
            let (low, high) = (waist_of(&tt) + 0.01, waist_of(&bt) - 0.005);
            assert!(low < high, "{bottom} under {top}: no overlap ({low} .. {high})");
            let in_band = |t: &crate::garment::Template| -> Vec<[f32; 3]> {
                t.mesh
                    .vertices
                    .iter()
                    .copied()
                    .filter(|v| v[1] > low && v[1] < high)
                    .collect()
            };
            let (bv, tv) = (in_band(&bt), in_band(&tt));
            assert!(
                !bv.is_empty() && !tv.is_empty(),
                "{bottom} under {top}: empty band"
            );
            let farthest_band = outside_distances(&bv, &shaped.vertices, &b.faces)
                .into_iter()
                .fold(0.0f32, f32::max);
            let nearest_top = outside_distances(&tv, &shaped.vertices, &b.faces)
                .into_iter()
                .fold(f32::INFINITY, f32::min);
            assert!(
                farthest_band + 0.003 < nearest_top,
                "{bottom} under {top}: band up to {farthest_band} m off the skin, top from {nearest_top} m"
            );
        }
    }
}

/// Generalized winding number of `p` against a closed mesh (solid angles of its triangles over 4 pi):
/// 1 inside, 0 outside, independent of any normal or nearest-vertex rule.
fn winding_number(p: [f32; 3], vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> f64 {
    let total: f64 = faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| {
                let v = vertices[i as usize];
                [0, 1, 2].map(|k| v[k] as f64 - p[k] as f64)
            });
            let n = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let d = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
            let cross = [
                b[1] * c[2] - b[2] * c[1],
                b[2] * c[0] - b[0] * c[2],
                b[0] * c[1] - b[1] * c[0],
            ];
            let (la, lb, lc) = (n(a), n(b), n(c));
            let denominator = la * lb * lc + d(a, b) * lc + d(b, c) * la + d(c, a) * lb;
            2.0 * d(a, cross).atan2(denominator)
        })
        .sum();
    total / (4.0 * std::f64::consts::PI)
}

/// A stepping leg swings through cloth that skinning leaves where it was: points a centimetre inside the
/// posed thigh and shin end outside the skin, and points well clear of it do not move.
#[test]
fn posed_garments_are_pushed_out_of_the_posed_body() {
    let b = body();
    let shaped = b.shaped(&[0.0; 10]).unwrap();
    let mut pose = [0.0f32; crate::body::POSE_LEN];
    let (hip, knee) = (
        joint_index("left_hip").unwrap(),
        joint_index("left_knee").unwrap(),
    );
    pose[3 * hip] = -0.6;
    pose[3 * knee] = 0.8;
    let (_, skin, _) = b.joint_transforms(&shaped.joints, &pose, [0.0, 0.0, 2.0]);
    let posed = skin.apply_all(&shaped.vertices, &b.weights);
    let normals = vertex_normals(&posed, &b.faces);
    assert!(winding_number([0.0, 0.0, 10.0], &posed, &b.faces).abs() < 1e-6);
    let leg: Vec<usize> = (0..posed.len())
        .filter(|&v| {
            let w = &b.weights[v];
            w[knee] > 0.9 || w[joint_index("left_ankle").unwrap()] > 0.9
        })
        .step_by(7)
        .collect();
    assert!(leg.len() > 20, "{} leg vertices", leg.len());
    let inside: Vec<[f32; 3]> = leg
        .iter()
        .map(|&v| sub(posed[v], scale(normals[v], 0.01)))
        .collect();
    let clear: Vec<[f32; 3]> = leg
        .iter()
        .map(|&v| add(posed[v], scale(normals[v], 0.05)))
        .collect();
    let before = inside
        .iter()
        .filter(|&&p| winding_number(p, &posed, &b.faces) > 0.5)
        .count();
    assert!(
        before * 10 >= leg.len() * 9,
        "{before} of {} start inside",
        leg.len()
    );
    let mut garments = vec![inside, clear.clone()];
    Skin::push_garments_out(&posed, &b.faces, &mut garments, POSED_CLEARANCE);
    for (k, p) in garments[0].iter().enumerate() {
        let w = winding_number(*p, &posed, &b.faces);
        assert!(w.abs() < 0.1, "point {k} still inside (winding {w})");
    }
    assert_eq!(garments[1], clear);
}
