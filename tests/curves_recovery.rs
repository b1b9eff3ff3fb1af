//! Curve fitting recovers known 3D curves from their projected visible pieces: true curves are the
//! templates' loops moved, scaled and bent; the fit starts from the templates and must land near the truth.

use nalgebra::{Rotation3, Vector3};
use recmv::body::{BodyModel, SkinningField, skinning};
use recmv::camera::Camera;
use recmv::garment::{GarmentType, make_template};
use recmv::recon::curves::fit::FitOptions;
use recmv::recon::curves::stage::{
    CurveContext, FrameCurves, curves_from_templates, fit_curves, mean_distance_to_loop,
};
use recmv::render::{DepthSampling, RasterOptions, point_visible_with, rasterize};

#[test]
fn fitting_recovers_moved_curves_from_their_projections() {
    let body = BodyModel::embedded().unwrap();
    let shaped = body.shaped(&[]).unwrap();
    let field = SkinningField::build(&shaped.vertices, &body.weights, 48, skinning::DEFAULT_MARGIN);
    let templates: Vec<_> = [GarmentType::LongSleeveUpper, GarmentType::LongPants]
        .iter()
        .map(|&g| make_template(&body, &shaped, g).unwrap())
        .collect();
    let start = curves_from_templates(&templates);
    // The truth: each curve scaled about its centre, shifted, and bent a little.
    let truth: Vec<Vec<[f64; 3]>> = start
        .iter()
        .map(|c| {
            let ctr = c.center;
            c.points()
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let t = i as f64 / c.len() as f64 * std::f64::consts::TAU;
                    [
                        ctr[0] + 1.12 * (p[0] - ctr[0]) + 0.01,
                        ctr[1] + 1.12 * (p[1] - ctr[1]) - 0.03 + 0.008 * (2.0 * t).sin(),
                        ctr[2] + 1.12 * (p[2] - ctr[2]) + 0.01,
                    ]
                })
                .collect()
        })
        .collect();
    let size = 384u32;
    let camera = Camera::identity(420.0, 420.0, 192.0, 192.0);
    let frames = 12;
    let poses: Vec<([f32; 72], [f32; 3])> = (0..frames)
        .map(|k| {
            let turn = Rotation3::from_axis_angle(
                &Vector3::y_axis(),
                k as f64 / frames as f64 * std::f64::consts::TAU,
            );
            let upright = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
            let r = (turn * upright).scaled_axis();
            let mut pose = [0.0f32; 72];
            pose[..3].copy_from_slice(&[r.x as f32, r.y as f32, r.z as f32]);
            // An A-pose, so the arms do not hide the torso's curves.
            pose[16 * 3 + 2] = -0.9;
            pose[17 * 3 + 2] = 0.9;
            (pose, [0.0, 0.15, 2.6])
        })
        .collect();
    // True visible 2D curves: projected true points in front of the posed body, split into visible runs.
    let mut observed = Vec::new();
    for (f, (pose, trans)) in poses.iter().enumerate() {
        let (_, skin, _) = body.joint_transforms(&shaped.joints, pose, *trans);
        let project = |p: [f32; 3]| {
            let ([u, v], z) = camera.project_with_depth(p);
            [u, v, z]
        };
        let body_screen: Vec<[f32; 3]> = shaped
            .vertices
            .iter()
            .zip(&body.weights)
            .map(|(p, w)| project(skin.apply(w, *p)))
            .collect();
        let raster = rasterize(
            &body_screen,
            &body.faces,
            size as usize,
            size as usize,
            &RasterOptions::default(),
        )
        .unwrap();
        let mut curves = Vec::new();
        for (c, pts) in start.iter().zip(&truth) {
            let mut runs: Vec<Vec<[f32; 2]>> = vec![];
            let mut current = vec![];
            for p in pts {
                let pf = p.map(|x| x as f32);
                let s = project(skin.apply(&field.weights_at(pf), pf));
                if point_visible_with(&raster, s, 0.01, DepthSampling::Nearest) {
                    current.push([s[0], s[1]]);
                } else if !current.is_empty() {
                    runs.push(std::mem::take(&mut current));
                }
            }
            if !current.is_empty() {
                runs.push(current);
            }
            let runs: Vec<_> = runs.into_iter().filter(|r| r.len() > 2).collect();
            let hidden_waist =
                c.garment == GarmentType::LongPants && c.name == recmv::garment::CurveName::UpperBottom;
            if !runs.is_empty() && !hidden_waist {
                curves.push((c.name, runs));
            }
        }
        observed.push(FrameCurves { frame: f, curves });
    }
    let skin = recmv::garment::Skin::new(&shaped.vertices, &body.faces);
    let ctx = CurveContext {
        body: &body,
        shaped: &shaped,
        field: &field,
        skin: &skin,
        camera: &camera,
        image_size: [size, size],
        poses,
    };
    let fit = fit_curves(
        &ctx,
        &templates,
        &observed,
        &FitOptions::default(),
        &|_, _| {},
        &|| false,
    );
    for ((before, after), t) in start.iter().zip(&fit.curves).zip(&truth) {
        if before.garment == GarmentType::LongPants && before.name == recmv::garment::CurveName::UpperBottom {
            continue;
        }
        let e0 = mean_distance_to_loop(&before.points(), t) * 100.0;
        let e1 = mean_distance_to_loop(&after.points(), t) * 100.0;
        println!("{} {}: {e0:.2} cm -> {e1:.2} cm", before.garment, before.name);
        assert!(
            e1 < 0.6 * e0 && e1 < 1.5,
            "{} {}: {e0:.2} cm -> {e1:.2} cm",
            before.garment,
            before.name
        );
    }
    // Aligned templates carry their loops onto the fitted curves.
    for t in &fit.templates {
        t.check().unwrap();
    }
}
