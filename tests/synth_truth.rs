//! The synthetic truth agrees with the rendered inputs (labels, visible 2D curves, the hidden waist),
//! noise leaves the truth alone, and hanging hems swing beyond what skinning gives.

use recmv::body::BodyModel;
use recmv::garment::{CurveName, GarmentType};
use recmv::render::{DepthSampling, MeshView, RasterOptions, rasterize_many, sample_depth};
use recmv::synth::{Motion, Synth, SynthOptions, garment_label, generate};

fn synth(garments: Vec<GarmentType>, motion: Motion, noise: u8, seed: u64, frames: usize) -> Synth {
    let body = BodyModel::embedded().unwrap();
    generate(
        &body,
        &SynthOptions {
            garments,
            motion,
            frames,
            size: 128,
            seed,
            noise,
        },
    )
    .unwrap()
}

/// Share of z-buffer-visible garment vertices whose pixel carries the garment's label.
fn silhouette_agreement(s: &Synth) -> f32 {
    let body = BodyModel::embedded().unwrap();
    let cam = &s.capture.camera;
    let size = s.options.size as usize;
    let (mut hits, mut total) = (0usize, 0usize);
    for (f, fr) in s.frames.iter().enumerate() {
        let project = |pts: &[[f32; 3]]| -> Vec<[f32; 3]> {
            pts.iter()
                .map(|&p| {
                    let ([u, v], z) = cam.project_with_depth(p);
                    [u, v, z]
                })
                .collect()
        };
        let mut screens: Vec<Vec<[f32; 3]>> = fr.garment_vertices.iter().map(|g| project(g)).collect();
        screens.push(project(&fr.body_vertices));
        let mut meshes: Vec<MeshView<'_>> = s
            .garments
            .iter()
            .zip(&screens)
            .map(|(g, sc)| (sc.as_slice(), g.mesh.faces.as_slice()))
            .collect();
        meshes.push((screens.last().unwrap(), &body.faces));
        let raster = rasterize_many(&meshes, size, size, &RasterOptions::default()).unwrap();
        let parsing = &s.capture.frames[f].parsing;
        for (g, garment) in s.garments.iter().enumerate() {
            let label = garment_label(garment.garment_type());
            for p in &screens[g] {
                // Visible per the z-buffer: the surface drawn at its pixel is at its depth (not in
                // front of it, and not something behind its silhouette edge).
                let drawn = sample_depth(&raster, p[0], p[1], DepthSampling::Nearest);
                if drawn.is_some_and(|d| (d - p[2]).abs() <= 0.005) {
                    total += 1;
                    let (x, y) = (p[0].round() as u32, p[1].round() as u32);
                    let got = parsing.get_pixel(x, y)[0];
                    hits += (got == label) as usize;
                }
            }
        }
    }
    assert!(total > 1000, "{total}");
    hits as f32 / total as f32
}

/// Share of true visible 2D curve points within 1.5 px of both a pixel of the garment's label and a
/// pixel of another label; and the number of points checked.
fn curve_points_on_boundaries(s: &Synth) -> (f32, usize) {
    let (mut ok, mut total) = (0usize, 0usize);
    for (f, fr) in s.frames.iter().enumerate() {
        let parsing = &s.capture.frames[f].parsing;
        let (w, h) = parsing.dimensions();
        for (g, curves) in &fr.curves2d {
            let label = garment_label(*g);
            for (_, runs) in curves {
                for p in runs.iter().flatten() {
                    total += 1;
                    let (mut own, mut other) = (false, false);
                    for y in (p[1] - 1.5).floor() as i64..=(p[1] + 1.5).ceil() as i64 {
                        for x in (p[0] - 1.5).floor() as i64..=(p[0] + 1.5).ceil() as i64 {
                            let d = ((x as f32 - p[0]).powi(2) + (y as f32 - p[1]).powi(2)).sqrt();
                            if d > 1.5 || x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                                continue;
                            }
                            let l = parsing.get_pixel(x as u32, y as u32)[0];
                            own |= l == label;
                            other |= l != label;
                        }
                    }
                    ok += (own && other) as usize;
                }
            }
        }
    }
    (ok as f32 / total.max(1) as f32, total)
}

#[test]
fn rendered_labels_agree_with_the_true_geometry() {
    for (garments, motion, seed) in [
        (
            vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
            Motion::Rotate,
            1,
        ),
        (
            vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt],
            Motion::Walk,
            2,
        ),
        (vec![GarmentType::Dress], Motion::Dance, 3),
        (vec![GarmentType::Coat, GarmentType::ShortPants], Motion::Dance, 4),
    ] {
        let name = format!("{garments:?} {motion:?}");
        let s = synth(garments, motion, 0, seed, 5);
        let agree = silhouette_agreement(&s);
        assert!(agree >= 0.95, "{name}: {agree}");
        let (on_boundary, points) = curve_points_on_boundaries(&s);
        assert!(points > 100, "{name}: {points}");
        assert!(on_boundary >= 0.95, "{name}: {on_boundary} of {points}");
        // A closed upper garment covers the bottom's waist: no visible piece of it in any frame (an
        // open coat shows it at the front).
        let closed = !s.options.garments.contains(&GarmentType::Coat);
        for fr in s.frames.iter().filter(|_| closed) {
            for (g, curves) in &fr.curves2d {
                if g.is_bottom() {
                    let waist = curves.iter().find(|(c, _)| *c == CurveName::UpperBottom).unwrap();
                    let seen: usize = waist.1.iter().map(|r| r.len()).sum();
                    assert!(seen == 0, "{name}: {seen} waist points of the {g} visible");
                }
            }
        }
    }
}

#[test]
fn noise_changes_the_inputs_but_not_the_truth() {
    let clean = synth(
        vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Walk,
        0,
        9,
        5,
    );
    let noisy = synth(
        vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        Motion::Walk,
        1,
        9,
        5,
    );
    for (c, n) in clean.frames.iter().zip(&noisy.frames) {
        assert_eq!(c.garment_vertices, n.garment_vertices);
        assert_eq!(c.body_vertices, n.body_vertices);
    }
    assert_eq!(clean.truth.betas, noisy.truth.betas);
    assert_ne!(clean.capture.body.betas, noisy.capture.body.betas);
    let mut max_pose = 0.0f32;
    for (i, (c, n)) in clean.capture.frames.iter().zip(&noisy.capture.frames).enumerate() {
        assert_eq!(
            noisy.truth.frames[i].pose,
            c.pose.to_vec(),
            "the truth keeps the true pose"
        );
        for k in 0..72 {
            max_pose = max_pose.max((c.pose[k] - n.pose[k]).abs());
        }
        assert_ne!(c.parsing, n.parsing, "frame {i}: parsing boundaries move");
        assert_ne!(c.image, n.image, "frame {i}: pixels are noisy");
    }
    // A few degrees of jitter: visible, not wild.
    assert!(
        max_pose > 0.3f32.to_radians() && max_pose < 12f32.to_radians(),
        "{max_pose}"
    );
}

#[test]
fn hanging_hems_swing_beyond_skinning_in_a_walk() {
    let frames = 15;
    let s = synth(vec![GarmentType::Skirt], Motion::Walk, 0, 5, frames);
    let skirt = &s.garments[0];
    let loop_of = |c: CurveName| &skirt.curves.iter().find(|(n, _)| *n == c).unwrap().1;
    let (hem, waist) = (loop_of(CurveName::BottomCurve), loop_of(CurveName::UpperBottom));
    let mean_shift = |lp: &[u32], f: usize| -> f32 {
        let skinned = s.skinned_only(0, f);
        let posed = &s.frames[f].garment_vertices[0];
        lp.iter()
            .map(|&v| {
                let (a, b) = (skinned[v as usize], posed[v as usize]);
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .sum::<f32>()
            / lp.len() as f32
    };
    let hem_shift = (0..frames).map(|f| mean_shift(hem, f)).fold(0.0, f32::max);
    let waist_shift = (0..frames).map(|f| mean_shift(waist, f)).fold(0.0, f32::max);
    assert!(hem_shift > 0.015, "hem {hem_shift}");
    assert!(
        waist_shift < 0.3 * hem_shift,
        "waist {waist_shift} hem {hem_shift}"
    );
    // The swing varies over time: the hem's offset from skinning is not a constant.
    let swings: Vec<f32> = s.truth.frames.iter().map(|f| f.swing.twist).collect();
    assert!(
        swings.windows(2).any(|w| (w[1] - w[0]).abs() > 1e-3),
        "{swings:?}"
    );
}
