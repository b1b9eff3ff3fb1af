//! Garment colours against a known answer: a synthetic capture whose frames are re-rendered unlit, each
//! garment pixel the true procedural texture at the true canonical point, so every vertex's true colour is
//! its texture colour; the colours sampled onto the true posed meshes must be those.

use recmv::body::BodyModel;
use recmv::export::{GarmentTrack, Sequence};
use recmv::garment::GarmentType;
use recmv::recon::CancelToken;
use recmv::recon::colours::vertex_colours;
use recmv::render::{MeshView, RasterOptions, rasterize_many};
use recmv::synth::{Motion, Synth, SynthOptions, generate, pattern_albedo};

const SKIN: [u8; 3] = [230, 180, 150];
const BACKGROUND: [u8; 3] = [40, 200, 40];

/// Replaces every frame's image by the unlit truth: texture colour on garments, one skin colour on the
/// body, green elsewhere. Labels stay the synthetic parsing maps.
fn unlit(s: &mut Synth, body: &BodyModel) {
    let size = s.options.size as usize;
    for (f, truth) in s.frames.iter().enumerate() {
        let screens: Vec<Vec<[f32; 3]>> = truth
            .garment_vertices
            .iter()
            .chain([&truth.body_vertices])
            .map(|v| v.iter().map(|&p| s.capture.camera.screen(p)).collect())
            .collect();
        let faces: Vec<&[[u32; 3]]> = s
            .garments
            .iter()
            .map(|g| g.mesh.faces.as_slice())
            .chain([body.faces.as_slice()])
            .collect();
        let meshes: Vec<MeshView> = screens
            .iter()
            .zip(&faces)
            .map(|(s, f)| (s.as_slice(), *f))
            .collect();
        let raster = rasterize_many(&meshes, size, size, &RasterOptions::default()).unwrap();
        let image = &mut s.capture.frames[f].image;
        for y in 0..size {
            for x in 0..size {
                let i = y * size + x;
                let colour = match raster.mesh[i] as usize {
                    m if m < s.garments.len() => {
                        let g = &s.garments[m];
                        let tri = g.mesh.faces[raster.face[i] as usize];
                        let b = raster.bary[i];
                        let p: [f32; 3] = std::array::from_fn(|d| {
                            (0..3).map(|k| b[k] * g.mesh.vertices[tri[k] as usize][d]).sum()
                        });
                        pattern_albedo(&g.params.pattern, p).map(|c| c.round().clamp(0.0, 255.0) as u8)
                    }
                    m if m == s.garments.len() => SKIN,
                    _ => BACKGROUND,
                };
                image.put_pixel(x as u32, y as u32, image::Rgb(colour));
            }
        }
    }
}

#[test]
fn sampled_colours_are_the_true_texture() {
    let body = BodyModel::embedded().unwrap();
    let mut s = generate(
        &body,
        &SynthOptions {
            garments: vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
            motion: Motion::Rotate,
            frames: 16,
            size: 512,
            seed: 5,
            noise: 0,
        },
    )
    .unwrap();
    unlit(&mut s, &body);
    let sequence = Sequence {
        fps: 30.0,
        garments: s
            .garments
            .iter()
            .enumerate()
            .map(|(g, t)| GarmentTrack {
                name: t.garment_type().as_str().into(),
                garment_type: t.garment_type(),
                faces: t.mesh.faces.clone(),
                canonical: t.mesh.vertices.clone(),
                frames: s.frames.iter().map(|f| f.garment_vertices[g].clone()).collect(),
                colours: None,
            })
            .collect(),
    };
    let bodies: Vec<Vec<[f32; 3]>> = s.frames.iter().map(|f| f.body_vertices.clone()).collect();
    let frames: Vec<usize> = (0..s.frames.len()).collect();
    let reported = std::cell::RefCell::new(Vec::new());
    let colours = vertex_colours(
        &s.capture,
        &sequence,
        &bodies,
        &body.faces,
        &frames,
        &CancelToken::new(),
        &|f| reported.borrow_mut().push(f),
    );
    let colours = colours.unwrap();
    // How far (metres) a vertex may be from the centre of the pixel it lands on (0.7 px, the subject
    // 2.5-3 m away): where the texture changes within that, which colour the pixel shows depends on where
    // its centre falls, so those texels have no single true colour.
    let pixel = 0.75 * 3.0 / s.capture.camera.fx as f32;
    for (g, t) in s.garments.iter().enumerate() {
        let pattern = &t.params.pattern;
        let flat_texture = |p: [f32; 3]| {
            let centre = pattern_albedo(pattern, p);
            (0..6).all(|k| {
                let mut q = p;
                q[k / 2] += if k % 2 == 0 { pixel } else { -pixel };
                let a = pattern_albedo(pattern, q);
                (0..3).all(|i| (a[i] - centre[i]).abs() <= 16.0)
            })
        };
        let interior: Vec<bool> = t.mesh.vertices.iter().map(|&p| flat_texture(p)).collect();
        assert_eq!(colours[g].len(), t.mesh.vertices.len());
        // The share of the vertices (all, or those inside flat texture) within 16 levels of the truth.
        let share_close = |colour: &dyn Fn(usize) -> [u8; 3], only_interior: bool| {
            let (mut close, mut count) = (0usize, 0usize);
            for (v, &p) in t.mesh.vertices.iter().enumerate() {
                if only_interior && !interior[v] {
                    continue;
                }
                count += 1;
                let truth = pattern_albedo(pattern, p);
                let c = colour(v);
                if (0..3).all(|i| (c[i] as f32 - truth[i]).abs() <= 16.0) {
                    close += 1;
                }
            }
            close as f64 / count.max(1) as f64
        };
        let close = share_close(&|v| colours[g][v], false);
        let close_interior = share_close(&|v| colours[g][v], true);
        // One colour for the whole garment (its median) is what a method blind to the pattern would give.
        let mut sorted = colours[g].clone();
        sorted.sort_by_key(|c| c.iter().map(|&x| x as u32).sum::<u32>());
        let flat = sorted[sorted.len() / 2];
        let flat_close = share_close(&|_| flat, false);
        let skin_or_background = colours[g]
            .iter()
            .filter(|&&c| c == SKIN || c == BACKGROUND)
            .count();
        let (base, accent) = (t.params.pattern.base, t.params.pattern.accent);
        let contrast = (0..3)
            .map(|i| (base[i] as f32 - accent[i] as f32).abs())
            .fold(0.0, f32::max);
        eprintln!(
            "{:?}: {:.1}% within 16 levels ({:.1}% of the {:.1}% in flat texture), one flat colour {:.1}% \
             (base {base:?}, accent {accent:?})",
            t.garment_type(),
            100.0 * close,
            100.0 * close_interior,
            100.0 * interior.iter().filter(|&&i| i).count() as f64 / interior.len() as f64,
            100.0 * flat_close
        );
        if contrast > 48.0 {
            assert!(
                close > flat_close + 0.2,
                "{:?}: the pattern was not recovered",
                t.garment_type()
            );
        }
        // Inside flat texture only vertices no frame shows well (between the legs, under the arms) may
        // miss; at the texture's edges a pixel-sized shift decides the colour, so there the bar is lower.
        // Measured: 98.9% and 92.1% inside, 90.3% and 80.8% overall (seed 5).
        assert!(
            close_interior > 0.9,
            "{:?}: only {:.1}% close",
            t.garment_type(),
            100.0 * close_interior
        );
        assert!(
            close > 0.75,
            "{:?}: only {:.1}% close",
            t.garment_type(),
            100.0 * close
        );
        assert_eq!(
            skin_or_background,
            0,
            "{:?} took the body's or the background's colour",
            t.garment_type()
        );
    }
    let progress = reported.into_inner();
    assert!(
        progress.windows(2).all(|w| w[0] <= w[1]) && progress.last() == Some(&1.0),
        "{progress:?}"
    );
}
