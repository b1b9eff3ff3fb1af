//! Synthetic captures with ground truth: a randomised subject in generated garments, moving, rendered
//! and parsed as a real capture would be, written as a capture bundle plus `gt/` (the true answers).

// World = the OpenCV camera frame (identity camera), as in PeopleSnapshot. The true SMPL numbers are
// written to capture.json at `noise` 0; `noise` 1 and 2 perturb what a real pipeline gets wrong (pose,
// shape, parsing boundaries, pixels) while `gt/` and `truth.json` keep the true values.

mod frame;
mod garment;
mod motion;
mod output;
mod rng;
mod shade;

#[cfg(test)]
mod tests;

use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use crate::body::{BodyError, BodyModel, NUM_BETAS, POSE_LEN, ShapedBody, SkinningField, SkinningTransforms};
use crate::camera::Camera;
use crate::capture::{BodyModelId, BodySpec, Capture, CaptureError, CaptureFormat, Frame, LabelScheme};
use crate::export::ExportError;
use crate::garment::GarmentType;
use crate::geometry::PointGrid;
use crate::geometry::mesh::vertex_normals;
use crate::render::RenderError;

pub use frame::{CURVE_DEPTH_TOLERANCE, CurveRuns, POSED_CLEARANCE};
pub use garment::{GarmentParams, Layer, MAX_VERTICES, Pattern, PatternKind, TrueGarment, Wave};
pub use motion::{Motion, Swing, root_yaw};
pub use shade::{BodyColours, body_labels, garment_label, pattern_albedo};

/// Frames per second of every synthetic capture.
pub const FPS: f32 = 30.0;
/// Resolution of the skinning field the garments are weighted from.
const FIELD_RESOLUTION: usize = 64;
const FIELD_MARGIN: f32 = 0.25;
/// Share of the image height the standing subject fills in the first frame.
const FILL: f32 = 0.8;
/// Every vertex of every frame stays within this share of the half-image from the centre.
const KEEP_IN_VIEW: f32 = 0.9;

/// What to synthesise. Derives `clap::Args` so the CLI can flatten it.
#[derive(Debug, Clone, PartialEq, Serialize, clap::Args)]
pub struct SynthOptions {
    /// Garments worn, comma-separated: at most one upper garment (or a dress) and one bottom.
    #[arg(long, value_delimiter = ',', default_values_t = [GarmentType::LongSleeveUpper, GarmentType::LongPants])]
    pub garments: Vec<GarmentType>,
    /// rotate (A-pose self-rotation, PeopleSnapshot), walk or dance.
    #[arg(long, value_enum, default_value_t = Motion::Rotate)]
    pub motion: Motion,
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// Image side in pixels (square images).
    #[arg(long, default_value_t = 512)]
    pub size: u32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// 0: exact inputs; 1 or 2: pose jitter, beta error, parsing boundary and pixel noise (2 is worse).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=2))]
    pub noise: u8,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            garments: vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
            motion: Motion::Rotate,
            frames: 60,
            size: 512,
            seed: 0,
            noise: 0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("synth options: {0}")]
    Options(String),
    #[error(transparent)]
    Body(#[from] BodyError),
    #[error("generating the true {garment}: {message}")]
    Garment { garment: GarmentType, message: String },
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error(transparent)]
    Capture(#[from] CaptureError),
    #[error(transparent)]
    Export(#[from] ExportError),
    #[error("writing {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("a one-thread pool for the skinning field: {0}")]
    Pool(String),
}

/// One frame's truth.
#[derive(Debug, Clone)]
pub struct FrameTruth {
    pub body_vertices: Vec<[f32; 3]>,
    pub skinning: SkinningTransforms,
    pub swing: Swing,
    /// Posed true vertices per garment, in `Synth::garments` order.
    pub garment_vertices: Vec<Vec<[f32; 3]>>,
    /// True visible 2D curve runs per garment.
    pub curves2d: Vec<(GarmentType, Vec<CurveRuns>)>,
}

/// The true numbers of a capture, as written to `gt/truth.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Truth {
    pub format: &'static str,
    pub seed: u64,
    pub options: SynthOptions,
    pub body_model: BodyModelId,
    pub betas: [f32; NUM_BETAS],
    pub fps: f32,
    pub camera: TruthCamera,
    pub frames: Vec<TruthFrame>,
    pub garments: Vec<GarmentParams>,
    pub colours: BodyColours,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct TruthCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct TruthFrame {
    /// 72 SMPL axis-angle numbers.
    pub pose: Vec<f32>,
    pub trans: [f32; 3],
    pub swing: Swing,
}

/// A generated capture with its ground truth.
#[derive(Debug, Clone)]
pub struct Synth {
    pub options: SynthOptions,
    /// What a client uploads (the noisy numbers at noise > 0).
    pub capture: Capture,
    pub truth: Truth,
    /// The subject's true shape in the rest pose.
    pub shaped: ShapedBody,
    /// True garments in `options.garments` order.
    pub garments: Vec<TrueGarment>,
    pub frames: Vec<FrameTruth>,
}

impl Synth {
    /// A garment's vertices in frame `frame` by skinning alone (no swing, no push-out): what a
    /// skinning-only baseline would predict from the truth.
    pub fn skinned_only(&self, garment: usize, frame: usize) -> Vec<[f32; 3]> {
        let g = &self.garments[garment];
        let s = &self.frames[frame].skinning;
        g.mesh
            .vertices
            .iter()
            .zip(&g.weights)
            .map(|(&p, w)| s.apply(w, p))
            .collect()
    }
}

fn is_upper(g: GarmentType) -> bool {
    !g.is_bottom()
}

fn validate(opts: &SynthOptions) -> Result<(), SynthError> {
    let bad = |m: String| Err(SynthError::Options(m));
    if opts.garments.is_empty() {
        return bad("at least one garment is needed".into());
    }
    for (i, g) in opts.garments.iter().enumerate() {
        if opts.garments[..i].contains(g) {
            return bad(format!("{g} is listed twice"));
        }
    }
    let uppers: Vec<_> = opts.garments.iter().filter(|g| is_upper(**g)).collect();
    let bottoms: Vec<_> = opts.garments.iter().filter(|g| g.is_bottom()).collect();
    if uppers.len() > 1 || bottoms.len() > 1 {
        return bad(format!(
            "an outfit is at most one upper garment (or a dress) and one bottom, got {:?}",
            opts.garments.iter().map(|g| g.as_str()).collect::<Vec<_>>()
        ));
    }
    if opts.garments.contains(&GarmentType::Dress) && !bottoms.is_empty() {
        return bad("a dress is worn without a skirt or pants".into());
    }
    if opts.frames == 0 || opts.frames > 5000 {
        return bad(format!("frames must be 1..=5000, got {}", opts.frames));
    }
    if !(32..=4096).contains(&opts.size) {
        return bad(format!("size must be 32..=4096 pixels, got {}", opts.size));
    }
    if opts.noise > 2 {
        return bad(format!("noise must be 0, 1 or 2, got {}", opts.noise));
    }
    Ok(())
}

/// Generates a synthetic capture and its truth. Deterministic for given options; frames are made in
/// parallel on the caller's rayon pool.
pub fn generate(body: &BodyModel, opts: &SynthOptions) -> Result<Synth, SynthError> {
    generate_observed(body, opts, &|| {})
}

/// [`generate`], calling `frame_done` (from the pool's threads) as each frame is rendered.
pub fn generate_observed(
    body: &BodyModel,
    opts: &SynthOptions,
    frame_done: &(dyn Fn() + Sync),
) -> Result<Synth, SynthError> {
    validate(opts)?;
    let seed = opts.seed;
    let fps = FPS as f64;
    let size = opts.size as usize;

    let mut rng = rng::Rng::stream(seed, "betas", 0);
    let betas: [f32; NUM_BETAS] = std::array::from_fn(|k| {
        if k < 3 {
            rng.range(-1.5, 1.5)
        } else {
            rng.range(-0.5, 0.5)
        }
    });
    let shaped = body.shaped(&betas)?;
    // The field's fit sums in parallel; one thread makes its floating-point results reproducible.
    let field = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| SynthError::Pool(e.to_string()))?
        .install(|| SkinningField::build(&shaped.vertices, &body.weights, FIELD_RESOLUTION, FIELD_MARGIN));
    let landmarks = garment::Landmarks::new(&shaped);
    let skin = PointGrid::new(&shaped.vertices, None);

    // Bottoms first: an upper garment's stand-off depends on the bottom it covers.
    let mut order: Vec<usize> = (0..opts.garments.len()).collect();
    order.sort_by_key(|&i| is_upper(opts.garments[i]));
    let kinds = [PatternKind::Stripes, PatternKind::Checks, PatternKind::Noise];
    let first_kind = rng::Rng::stream(seed, "patterns", 0).below(kinds.len());
    let mut params: Vec<Option<GarmentParams>> = vec![None; opts.garments.len()];
    for &i in &order {
        let g = opts.garments[i];
        let covers = if is_upper(g) {
            params
                .iter()
                .flatten()
                .find(|p| p.garment_type.is_bottom())
                .cloned()
        } else {
            None
        };
        let mut r = rng::Rng::stream(seed, "garment", i as u64);
        params[i] = Some(garment::sample_params(
            g,
            &landmarks,
            &mut r,
            kinds[(first_kind + i) % kinds.len()],
            covers.as_ref(),
        ));
    }
    let garments: Vec<TrueGarment> = params
        .into_par_iter()
        .map(|p| {
            let p = p.expect("every garment's parameters were sampled");
            let g = p.garment_type;
            garment::build(p, &shaped, &body.faces, &landmarks, &field, &skin)
                .map_err(|message| SynthError::Garment { garment: g, message })
        })
        .collect::<Result<_, _>>()?;

    let mut rng = rng::Rng::stream(seed, "motion", 0);
    let motion_frames = motion::frames(opts.motion, opts.frames, fps, &mut rng);
    let distance = rng.range(2.5, 3.0);
    let poses: Vec<[f32; POSE_LEN]> = motion_frames.iter().map(motion::to_pose).collect();
    // Place the first frame's body centred in front of the camera; translation moves it rigidly.
    let first = body.pose(&shaped, &poses[0], [0.0; 3]);
    let (lo, hi) = crate::geometry::mesh::points_bounds(&first.vertices);
    let base = [
        -0.5 * (lo[0] + hi[0]),
        -0.5 * (lo[1] + hi[1]),
        distance - 0.5 * (lo[2] + hi[2]),
    ];
    let trans: Vec<[f32; 3]> = motion_frames
        .iter()
        .map(|f| std::array::from_fn(|k| base[k] + f.displacement[k] as f32))
        .collect();
    let posed: Vec<crate::body::PosedBody> = poses
        .par_iter()
        .zip(&trans)
        .map(|(p, t)| body.pose(&shaped, p, *t))
        .collect();
    let camera = fit_camera(&posed, size);
    let yaw: Vec<f64> = motion_frames.iter().map(|f| f.yaw).collect();
    let trans64: Vec<[f64; 3]> = trans.iter().map(|t| t.map(|x| x as f64)).collect();
    let swings = motion::swing(&yaw, &trans64, fps);

    let labels = body_labels(body, &shaped);
    let colours = BodyColours::sample(&mut rng::Rng::stream(seed, "colours", 0));
    let mut tint_rng = rng::Rng::stream(seed, "backdrop", 0);
    let backdrop = [
        tint_rng.range(150.0, 220.0),
        tint_rng.range(150.0, 220.0),
        tint_rng.range(150.0, 220.0),
    ];
    let scene = frame::Scene {
        body,
        camera: &camera,
        size,
        body_labels: &labels,
        colours,
        garments: &garments,
        backdrop,
    };
    let noise = opts.noise;
    let rendered: Vec<(FrameTruth, frame::Rendered)> = posed
        .into_par_iter()
        .zip(swings.par_iter())
        .enumerate()
        .map(|(i, (pb, sw))| {
            let normals = vertex_normals(&pb.vertices, &body.faces);
            let grid = PointGrid::new(&pb.vertices, None);
            let garment_vertices: Vec<Vec<[f32; 3]>> = garments
                .iter()
                .map(|g| frame::pose_garment(g, &pb.skinning, sw.twist, sw.offset, &grid, &normals))
                .collect();
            let mut r = frame::render(&scene, &pb.vertices, &garment_vertices)?;
            if noise > 0 {
                let radius = if noise == 1 { (1, 2) } else { (2, 4) };
                shade::perturb_parsing(
                    &mut r.parsing,
                    size,
                    size,
                    radius,
                    &mut rng::Rng::stream(seed, "parsing-noise", i as u64),
                );
                let sigma = if noise == 1 { 2.0 } else { 5.0 };
                shade::add_image_noise(
                    &mut r.image,
                    sigma,
                    &mut rng::Rng::stream(seed, "image-noise", i as u64),
                );
            }
            let truth = FrameTruth {
                body_vertices: pb.vertices,
                skinning: pb.skinning,
                swing: *sw,
                garment_vertices,
                curves2d: std::mem::take(&mut r.curves),
            };
            frame_done();
            Ok::<_, SynthError>((truth, r))
        })
        .collect::<Result<_, _>>()?;

    let (written_poses, written_betas) = if noise > 0 {
        let sigma = if noise == 1 { 1.5 } else { 3.0 };
        let jittered = motion::jitter(&poses, sigma, fps, &mut rng::Rng::stream(seed, "pose-noise", 0));
        let mut r = rng::Rng::stream(seed, "beta-noise", 0);
        let err = if noise == 1 { 0.1 } else { 0.25 };
        (jittered, betas.map(|b| b + err * r.gauss()))
    } else {
        (poses.clone(), betas)
    };
    let mut frames = Vec::with_capacity(opts.frames);
    let mut truths = Vec::with_capacity(opts.frames);
    for (i, (t, r)) in rendered.into_iter().enumerate() {
        frames.push(Frame {
            index: i,
            image: r.image,
            parsing: r.parsing,
            mask: Some(r.mask),
            pose: written_poses[i],
            trans: trans[i],
            curve_labels: Vec::new(),
        });
        truths.push(t);
    }
    let capture = Capture {
        fps: FPS,
        image_size: [opts.size, opts.size],
        camera,
        body: BodySpec {
            model: BodyModelId::OpenBodyV1,
            betas: written_betas,
        },
        scheme: LabelScheme::Atr,
        garments: opts.garments.clone(),
        frames,
        format: CaptureFormat::Bundle,
    };
    let truth = Truth {
        format: "recmv-synth-truth/1",
        seed,
        options: opts.clone(),
        body_model: BodyModelId::OpenBodyV1,
        betas,
        fps: FPS,
        camera: TruthCamera {
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
        },
        frames: (0..opts.frames)
            .map(|i| TruthFrame {
                pose: poses[i].to_vec(),
                trans: trans[i],
                swing: swings[i],
            })
            .collect(),
        garments: garments.iter().map(|g| g.params.clone()).collect(),
        colours,
    };
    Ok(Synth {
        options: opts.clone(),
        capture,
        truth,
        shaped,
        garments,
        frames: truths,
    })
}

/// The identity camera whose focal length makes the first frame's body fill `FILL` of the image
/// height, reduced if any frame would leave the view.
fn fit_camera(posed: &[crate::body::PosedBody], size: usize) -> Camera {
    let ratio = |p: &[f32; 3]| [p[0] / p[2], p[1] / p[2]];
    let (mut top, mut bottom) = (f32::INFINITY, f32::NEG_INFINITY);
    for p in &posed[0].vertices {
        let r = ratio(p);
        top = top.min(r[1]);
        bottom = bottom.max(r[1]);
    }
    let mut reach = 0.0f32;
    for b in posed {
        for p in &b.vertices {
            let r = ratio(p);
            reach = reach.max(r[0].abs()).max(r[1].abs());
        }
    }
    let half = 0.5 * size as f32;
    let f = (FILL * size as f32 / (bottom - top).max(1e-3)).min(KEEP_IN_VIEW * half / reach.max(1e-3));
    let c = (size as f64 - 1.0) / 2.0;
    Camera::identity(f as f64, f as f64, c, c)
}

/// Writes the capture bundle (exactly what `capture::load` reads) and `gt/` beside capture.json:
///
/// - `gt/meshes/<garment>_%06d.obj`: posed true meshes, one topology per garment;
///   `gt/canonical/<garment>.obj`: the same meshes in the rest pose;
/// - `gt/curves3d.json`: `{"garments": {"<garment>": {"<curve>": {"vertices": [id, ...],
///   "canonical": [[x, y, z], ...], "frames": [[[x, y, z], ...], ...]}}}}`, each loop in vertex order;
/// - `gt/curves2d/%06d.json`: `{"frame": i, "garments": {"<garment>": {"<curve>": [[[u, v], ...], ...]}}}`,
///   each curve a list of visible runs in pixels (a fully visible loop is one run ending at its start);
/// - `gt/truth.json` (pretty-printed): seed, options, betas, per-frame pose/trans/swing, camera,
///   garment parameters, colours.
///
/// Metres and pixels throughout; the other JSON files are compact.
pub fn write(synth: &Synth, dir: &Path) -> Result<(), SynthError> {
    crate::capture::write_bundle(&synth.capture, dir)?;
    output::write_gt(synth, &dir.join("gt"))
}
