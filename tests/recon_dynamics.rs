//! The dynamics loop on a small synthetic capture, against its ground truth: the pose refinement undoes a
//! known error of the captured poses, and the deformation field pulls a too-wide garment onto the frames'
//! silhouettes. The truth is the synthetic renderer's, not the loop's.

use recmv::body::{BodyModel, SkinningField, skinning};
use recmv::garment::{GarmentType, GarmentWeights, Template};
use recmv::geometry::Mesh;
use recmv::recon::dynamics::{DynamicsOptions, GarmentInput, Motions, Scene, optimize};
use recmv::recon::surface::views::{CaptureViews, body_targets, working_images};
use recmv::synth::{Motion, Synth, SynthOptions, generate};

use burn::prelude::Device;
use nalgebra::{Rotation3, Vector3};

const SIDE: usize = 128;

fn capture(garment: GarmentType) -> Synth {
    generate(
        &BodyModel::embedded().unwrap(),
        &SynthOptions {
            garments: vec![garment],
            motion: Motion::Rotate,
            frames: 8,
            size: SIDE as u32,
            seed: 3,
            noise: 0,
        },
    )
    .unwrap()
}

/// Runs the loop on `mesh` (the garment's canonical mesh as registration would give it) with the
/// capture's poses replaced by `captured`.
fn fit(
    synth: &Synth,
    mesh: &Mesh,
    captured: Vec<([f32; 72], [f32; 3])>,
    options: &DynamicsOptions,
) -> Motions {
    let body = BodyModel::embedded().unwrap();
    let field = SkinningField::build(
        &synth.shaped.vertices,
        &body.weights,
        skinning::DEFAULT_RESOLUTION,
        0.1,
    );
    let template = Template {
        garment_type: synth.garments[0].params.garment_type,
        mesh: mesh.clone(),
        curves: Vec::new(),
    };
    let weights = GarmentWeights {
        field: &field,
        hanging: None,
    };
    let frames: Vec<usize> = (0..synth.capture.frames.len()).collect();
    let per_vertex: Vec<_> = mesh
        .vertices
        .iter()
        .map(|&p| recmv::body::WeightSource::weights_at(&weights, p))
        .collect();
    let views = CaptureViews::new(
        &synth.capture,
        &body,
        &synth.shaped,
        &frames,
        std::slice::from_ref(&template),
        &[per_vertex],
        SIDE,
    );
    let scene = Scene {
        views: &views,
        downscale: 1.0,
        body: &body,
        shaped: &synth.shaped,
        captured,
        garments: vec![GarmentInput {
            mesh,
            weights: &weights,
            loops: Vec::new(),
        }],
        curves: Vec::new(),
        body_targets: body_targets(&synth.capture, &frames, &[template.garment_type], SIDE),
        images: working_images(&synth.capture, &frames, SIDE),
    };
    optimize(&scene, options, &Device::flex().autodiff(), |_, _| true).unwrap()
}

/// The angle (degrees) between two axis-angle rotations.
fn angle(a: &[f32], b: &[f32]) -> f64 {
    let r = |v: &[f32]| Rotation3::new(Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64));
    r(a).rotation_to(&r(b)).angle().to_degrees()
}

#[test]
fn pose_refinement_undoes_a_known_error_of_the_captured_poses() {
    let synth = capture(GarmentType::LongPants);
    // Every frame leaned 4 degrees sideways (about the axis towards the camera) and shifted 3 cm.
    let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), 4f64.to_radians());
    let captured: Vec<([f32; 72], [f32; 3])> = synth
        .capture
        .frames
        .iter()
        .map(|f| {
            let mut pose = f.pose;
            let root = Rotation3::new(Vector3::new(pose[0] as f64, pose[1] as f64, pose[2] as f64));
            let turned = (turn * root).scaled_axis();
            pose[..3].copy_from_slice(&[turned.x as f32, turned.y as f32, turned.z as f32]);
            (pose, [f.trans[0] + 0.03, f.trans[1], f.trans[2]])
        })
        .collect();
    let options = DynamicsOptions {
        iterations: 120,
        learning_rate: 0.0,
        code_learning_rate: 0.0,
        pose_learning_rate: 3e-3,
        refine_pose: true,
        ..DynamicsOptions::default()
    };
    let motions = fit(&synth, &synth.garments[0].mesh, captured.clone(), &options);
    let error = |poses: &[([f32; 72], [f32; 3])]| {
        let n = poses.len() as f64;
        let (mut root, mut trans) = (0.0, 0.0);
        for ((pose, tr), truth) in poses.iter().zip(&synth.truth.frames) {
            root += angle(&pose[..3], &truth.pose[..3]) / n;
            trans += (0..3)
                .map(|k| ((tr[k] - truth.trans[k]) as f64).powi(2))
                .sum::<f64>()
                .sqrt()
                / n;
        }
        (root, trans)
    };
    let (before, after) = (error(&captured), error(&motions.poses));
    println!(
        "root error {:.2} -> {:.2} deg, translation {:.2} -> {:.2} cm",
        before.0,
        after.0,
        100.0 * before.1,
        100.0 * after.1
    );
    assert!(after.0 < 0.5 * before.0, "root {before:?} -> {after:?}");
    assert!(after.1 < 0.5 * before.1, "translation {before:?} -> {after:?}");
}

#[test]
fn the_deformation_field_pulls_a_too_wide_garment_onto_the_silhouettes() {
    let synth = capture(GarmentType::LongPants);
    let truth = &synth.garments[0].mesh;
    // Wider by 8 % about the garment's vertical axis: what every frame's masks disagree with.
    let centre = {
        let n = truth.vertices.len() as f32;
        let s = truth
            .vertices
            .iter()
            .fold([0.0f32; 3], |a, v| [a[0] + v[0], a[1] + v[1], a[2] + v[2]]);
        [s[0] / n, s[1] / n, s[2] / n]
    };
    let wide = Mesh::new(
        truth
            .vertices
            .iter()
            .map(|v| {
                [
                    centre[0] + 1.08 * (v[0] - centre[0]),
                    v[1],
                    centre[2] + 1.08 * (v[2] - centre[2]),
                ]
            })
            .collect(),
        truth.faces.clone(),
    );
    let captured: Vec<_> = synth.capture.frames.iter().map(|f| (f.pose, f.trans)).collect();
    let options = DynamicsOptions {
        iterations: 60,
        ..DynamicsOptions::default()
    };
    let motions = fit(&synth, &wide, captured, &options);
    // Canonical distance to the true garment, vertex by vertex (one topology), over all frames.
    let distance = |offsets: Option<&Vec<Vec<[f32; 3]>>>| {
        let mut sum = 0.0f64;
        let frames = synth.capture.frames.len();
        for t in 0..frames {
            for (i, (w, v)) in wide.vertices.iter().zip(&truth.vertices).enumerate() {
                let o = offsets.map_or([0.0; 3], |o| o[t][i]);
                sum += (0..3)
                    .map(|k| ((w[k] + o[k] - v[k]) as f64).powi(2))
                    .sum::<f64>()
                    .sqrt();
            }
        }
        100.0 * sum / (frames * truth.vertices.len()) as f64
    };
    let (before, after) = (distance(None), distance(Some(&motions.offsets[0])));
    println!(
        "mean distance to the true garment {before:.3} -> {after:.3} cm; mask loss {:?}",
        (motions.history.first(), motions.history.last())
    );
    assert!(after < 0.7 * before, "{before} -> {after} cm");
}

#[test]
fn the_outline_term_reaches_a_garment_shifted_past_the_splats_reach() {
    let synth = capture(GarmentType::LongPants);
    let truth = &synth.garments[0].mesh;
    // 7 cm sideways in the canonical pose: about 4 px at this size, past the splat's 1.25 px disks.
    let shift = 0.07;
    let shifted = Mesh::new(
        truth
            .vertices
            .iter()
            .map(|v| [v[0] + shift, v[1], v[2]])
            .collect(),
        truth.faces.clone(),
    );
    let captured: Vec<_> = synth.capture.frames.iter().map(|f| (f.pose, f.trans)).collect();
    let run = |contour_weight: f32| {
        let options = DynamicsOptions {
            iterations: 60,
            contour_weight,
            ..DynamicsOptions::default()
        };
        let motions = fit(&synth, &shifted, captured.clone(), &options);
        // Mean sideways error left, over vertices and frames, in cm.
        let frames = &motions.offsets[0];
        let n = (frames.len() * truth.vertices.len()) as f64;
        100.0
            * frames
                .iter()
                .flatten()
                .map(|o| ((shift + o[0]) as f64).abs())
                .sum::<f64>()
            / n
    };
    let (masks_only, with_outline) = (run(0.0), run(DynamicsOptions::default().contour_weight));
    println!(
        "sideways error left: {masks_only:.2} cm by the masks alone, {with_outline:.2} with the outline"
    );
    assert!(
        with_outline < 0.5 * 100.0 * shift as f64,
        "{with_outline} cm of {shift} m"
    );
    assert!(
        with_outline < 0.7 * masks_only,
        "{with_outline} vs {masks_only} cm"
    );
}
