//! Unit tests of the synthetic garments and labels: every garment type's true mesh for several seeds,
//! layering of two-piece outfits, body-part labels. The written bundle is tested in tests/synth_*.rs.

use std::collections::HashSet;

use super::garment::{Landmarks, build, sample_params};
use super::rng::Rng;
use super::*;
use crate::body::{BodyModel, joint_index};
use crate::garment::CurveName;
use crate::geometry::Mesh;
use crate::geometry::mesh::{dot, sub};

struct Fixture {
    body: BodyModel,
    shaped: ShapedBody,
    field: SkinningField,
    landmarks: Landmarks,
    skin: PointGrid,
}

fn fixture(betas: &[f32]) -> Fixture {
    let body = BodyModel::embedded().unwrap();
    let shaped = body.shaped(betas).unwrap();
    let field = SkinningField::build(&shaped.vertices, &body.weights, 32, FIELD_MARGIN);
    let landmarks = Landmarks::new(&shaped);
    let skin = PointGrid::new(&shaped.vertices, None);
    Fixture {
        body,
        shaped,
        field,
        landmarks,
        skin,
    }
}

fn make(fx: &Fixture, g: GarmentType, seed: u64, covers: Option<&GarmentParams>) -> TrueGarment {
    let p = sample_params(
        g,
        &fx.landmarks,
        &mut Rng::stream(seed, "garment", 0),
        PatternKind::Stripes,
        covers,
    );
    build(p, &fx.shaped, &fx.body.faces, &fx.landmarks, &fx.field, &fx.skin)
        .unwrap_or_else(|e| panic!("{g} seed {seed}: {e}"))
}

/// Two loops are the same closed curve when one is a rotation of the other.
fn same_cycle(a: &[u32], b: &[u32]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let Some(start) = b.iter().position(|&v| v == a[0]) else {
        return false;
    };
    (0..a.len()).all(|k| a[k] == b[(start + k) % b.len()])
}

#[test]
fn every_garment_type_is_an_open_manifold_bounded_by_its_curves() {
    for betas in [
        vec![0.0f32; 10],
        vec![1.4, -1.2, 1.5, 0.4, -0.4],
        vec![-1.5, 1.3, -1.4],
    ] {
        let fx = fixture(&betas);
        for seed in 0..3 {
            for g in GarmentType::ALL {
                let t = make(&fx, g, seed, None);
                t.mesh.check_manifold().unwrap();
                assert_eq!(t.mesh.component_count(), 1, "{g}");
                assert!(t.mesh.vertices.len() <= MAX_VERTICES, "{g}");
                let names: Vec<CurveName> = t.curves.iter().map(|(c, _)| *c).collect();
                assert_eq!(names, g.curves(), "{g}");
                let loops = t.mesh.boundary_loops().unwrap();
                assert_eq!(loops.len(), g.curves().len(), "{g}");
                for (name, lp) in &t.curves {
                    assert!(lp.len() >= 20, "{g} {name}: {}", lp.len());
                    assert!(loops.iter().any(|l| same_cycle(lp, l)), "{g} {name}");
                }
                assert_eq!(t.weights.len(), t.mesh.vertices.len());
                assert!(
                    t.weights
                        .iter()
                        .all(|w| (w.iter().sum::<f32>() - 1.0).abs() < 1e-3)
                );
                let hanging = t.swing.iter().filter(|&&s| s > 0.0).count();
                assert_eq!(
                    hanging > 0,
                    matches!(g, GarmentType::Skirt | GarmentType::Dress),
                    "{g}"
                );
            }
        }
    }
}

#[test]
fn garments_stand_off_the_skin_by_their_ease() {
    let fx = fixture(&[0.5, 0.5]);
    let normals = crate::geometry::mesh::vertex_normals(&fx.shaped.vertices, &fx.body.faces);
    for g in GarmentType::ALL {
        let t = make(&fx, g, 7, None);
        let clearance = t.mesh.vertices.iter().filter(|&&p| {
            let (i, _) = fx.skin.nearest(p).unwrap();
            dot(sub(p, fx.shaped.vertices[i as usize]), normals[i as usize]) >= 0.5 * t.params.ease - 1e-4
        });
        let share = clearance.count() as f32 / t.mesh.vertices.len() as f32;
        assert!(share > 0.999, "{g}: {share}");
        assert!((0.01..=0.04).contains(&t.params.ease), "{g}");
        assert!((0.005..=0.02).contains(&t.params.wrinkle_amplitude), "{g}");
    }
}

#[test]
fn an_upper_garment_covers_the_waist_of_the_bottom_under_it() {
    let fx = fixture(&[]);
    for seed in 0..4 {
        let pants = make(&fx, GarmentType::LongPants, seed, None);
        let upper = make(&fx, GarmentType::ShortSleeveUpper, seed + 10, Some(&pants.params));
        let waist = pants.params.waist_y.unwrap();
        // The upper's hem is below the bottom's waist, by 5-10 cm.
        let hem = &upper
            .curves
            .iter()
            .find(|(c, _)| *c == CurveName::UpperBottom)
            .unwrap()
            .1;
        let hem_y = hem
            .iter()
            .map(|&v| upper.mesh.vertices[v as usize][1])
            .sum::<f32>()
            / hem.len() as f32;
        assert!(hem_y < waist - 0.04 && hem_y > waist - 0.12, "{hem_y} {waist}");
        // Around the waist line the upper stands further from the body axis than the pants.
        let radius = |m: &Mesh, y: f32| -> f32 {
            let pts: Vec<&[f32; 3]> = m
                .vertices
                .iter()
                .filter(|p| (p[1] - y).abs() < 0.01 && p[2] > 0.0)
                .collect();
            pts.iter().map(|p| p[2]).fold(f32::MIN, f32::max)
        };
        let (u, b) = (
            radius(&upper.mesh, waist - 0.01),
            radius(&pants.mesh, waist - 0.01),
        );
        assert!(u > b + 0.005, "front of the belly: upper {u}, pants {b}");
    }
}

#[test]
fn hems_and_lengths_follow_their_parameters() {
    let fx = fixture(&[]);
    let knee = fx.landmarks.joint("left_knee")[1];
    let ankle = fx.landmarks.joint("left_ankle")[1];
    for seed in 0..3 {
        let pants = make(&fx, GarmentType::LongPants, seed, None);
        let lp = &pants.curves[1].1;
        let y = lp
            .iter()
            .map(|&v| pants.mesh.vertices[v as usize][1])
            .sum::<f32>()
            / lp.len() as f32;
        assert!(
            (y - pants.params.hem_y).abs() < 0.02 && y > ankle && y < knee,
            "{y}"
        );
        let skirt = make(&fx, GarmentType::Skirt, seed, None);
        let hem = &skirt.curves[1].1;
        for &v in hem {
            assert!((skirt.mesh.vertices[v as usize][1] - skirt.params.hem_y).abs() < 1e-4);
        }
        // Flare: the hem is wider than the hip loop.
        let spread = |lp: &[u32]| {
            let xs: Vec<f32> = lp.iter().map(|&v| skirt.mesh.vertices[v as usize][0]).collect();
            xs.iter().fold(f32::MIN, |a, &b| a.max(b)) - xs.iter().fold(f32::MAX, |a, &b| a.min(b))
        };
        assert!(spread(hem) > spread(&skirt.curves[0].1), "seed {seed}");
    }
}

#[test]
fn body_labels_follow_the_subjects_left_and_the_skinning_joints() {
    let body = BodyModel::embedded().unwrap();
    let shaped = body.shaped(&[]).unwrap();
    let labels = body_labels(&body, &shaped);
    let present: HashSet<u8> = labels.iter().copied().collect();
    for l in [2u8, 9, 10, 11, 12, 13, 14, 15] {
        assert!(present.contains(&l), "label {l} missing");
    }
    assert!(present.iter().all(|&l| l <= 17 && ![0, 4, 5, 6, 7].contains(&l)));
    let wrist = shaped.joints[joint_index("left_wrist").unwrap()];
    for (l, p) in labels.iter().zip(&shaped.vertices) {
        match *l {
            14 | 12 | 9 => assert!(p[0] > 0.0, "left label {l} at x {}", p[0]),
            15 | 13 | 10 => assert!(p[0] < 0.0, "right label {l} at x {}", p[0]),
            _ => {}
        }
    }
    // The left hand is arm; the feet are shoes.
    let (i, _) = PointGrid::new(&shaped.vertices, None)
        .nearest([wrist[0] as f32 + 0.08, wrist[1] as f32, wrist[2] as f32])
        .unwrap();
    assert_eq!(labels[i as usize], 14);
    let lowest = (0..shaped.vertices.len())
        .min_by(|&a, &b| shaped.vertices[a][1].total_cmp(&shaped.vertices[b][1]))
        .unwrap();
    assert!([9, 10].contains(&labels[lowest]));
    assert_eq!(garment_label(GarmentType::Coat), 4);
    assert_eq!(garment_label(GarmentType::Dress), 7);
    assert_eq!(garment_label(GarmentType::Skirt), 5);
    assert_eq!(garment_label(GarmentType::ShortPants), 6);
}

#[test]
fn outfits_are_validated() {
    let ok = |g: Vec<GarmentType>| {
        validate(&SynthOptions {
            garments: g,
            ..Default::default()
        })
    };
    use GarmentType as G;
    assert!(ok(vec![G::LongSleeveUpper, G::LongPants]).is_ok());
    assert!(ok(vec![G::Dress]).is_ok());
    assert!(ok(vec![G::Coat, G::Skirt]).is_ok());
    assert!(ok(vec![G::Dress, G::Skirt]).is_err());
    assert!(ok(vec![G::Tube, G::Coat]).is_err());
    assert!(ok(vec![G::LongPants, G::ShortPants]).is_err());
    assert!(ok(vec![G::Skirt, G::Skirt]).is_err());
    assert!(ok(vec![]).is_err());
    let bad_frames = SynthOptions {
        frames: 0,
        ..Default::default()
    };
    assert!(validate(&bad_frames).unwrap_err().to_string().contains("frames"));
}

#[test]
fn options_parse_from_a_command_line() {
    use clap::Parser;
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        synth: SynthOptions,
    }
    let cli = Cli::parse_from(["x"]);
    assert_eq!(cli.synth, SynthOptions::default());
    let cli = Cli::parse_from([
        "x",
        "--garments",
        "dress",
        "--motion",
        "dance",
        "--frames",
        "8",
        "--size",
        "128",
        "--seed",
        "5",
        "--noise",
        "2",
    ]);
    assert_eq!(cli.synth.garments, vec![GarmentType::Dress]);
    assert_eq!(cli.synth.motion, Motion::Dance);
    assert_eq!(
        (cli.synth.frames, cli.synth.size, cli.synth.seed, cli.synth.noise),
        (8, 128, 5, 2)
    );
    assert!(Cli::try_parse_from(["x", "--noise", "3"]).is_err());
    assert!(Cli::try_parse_from(["x", "--garments", "poncho"]).is_err());
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let body = BodyModel::embedded().unwrap();
    let opts = SynthOptions {
        garments: vec![GarmentType::NoSleeveUpper, GarmentType::Skirt],
        motion: Motion::Dance,
        frames: 4,
        size: 64,
        seed: 21,
        noise: 2,
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| generate(&body, &opts).unwrap())
    };
    let (a, b) = (run(1), run(3));
    assert_eq!(a.capture, b.capture);
    for (x, y) in a.frames.iter().zip(&b.frames) {
        assert_eq!(x.garment_vertices, y.garment_vertices);
        assert_eq!(x.curves2d, y.curves2d);
    }
    for (x, y) in a.garments.iter().zip(&b.garments) {
        assert_eq!(x.mesh, y.mesh);
        assert_eq!(x.weights, y.weights);
    }
}
