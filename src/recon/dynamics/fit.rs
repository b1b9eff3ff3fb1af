//! The dynamics loop: every frame's garments as `LBS(x + D(x, z_t); W(x + D), θ_t + δθ_t) + trans_t + δt_t`,
//! scored against the frame's parsing masks (soft splat, body and other garments occluding), the masks'
//! outlines (`contour`) and its 2D feature curves, with REC-MV's regularizers; one Adam step on network,
//! codes and poses per batch.
//!
//! The masks' and curves' gradients at the posed vertices are closed form (`render::splat`, the camera's
//! Jacobian); they enter the graph as a linear surrogate `Σ g·x_t`, whose gradient through skinning and the
//! network is theirs. Weights are read at the displaced point without their own derivative.

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::{Int, TensorData};
use rayon::prelude::*;

use super::contour::{Layers, chamfer, edge_faces, rim_vertices, undilate};
use super::field::{FieldConfig, Motion, MotionWeights, dct_basis};
use super::kinematics::{Skeleton, skin};
use super::photometric::{Appearance, Image, PhotometricOptions, PosedGarment};
use crate::body::{BodyModel, NUM_JOINTS, POSE_LEN, ShapedBody, WeightSource};
use crate::camera::Camera;
use crate::garment::{POSED_CLEARANCE, Skin};
use crate::geometry::Mesh;
use crate::metrics::SplitMix64;
use crate::recon::surface::consistency::Views;
use crate::recon::surface::igr::cosine_rate;
use crate::recon::surface::net::Normalization;
use crate::recon::surface::views::DILATION;
use crate::render::splat::{SplatError, SplatOptions, layered_occluder, silhouette_loss};
use crate::render::{MeshView, RasterOptions, RenderError, rasterize_world};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicsOptions {
    pub field: FieldConfig,
    pub iterations: usize,
    pub frames_per_iteration: usize,
    /// Adam rates at the start of the network, of the latent codes, and of the pose and translation
    /// corrections; each decays to a tenth (cosine).
    pub learning_rate: f64,
    pub code_learning_rate: f64,
    pub pose_learning_rate: f64,
    pub splat: SplatOptions,
    /// Geman-McClure penalty on the offsets' squared length (REC-MV's deformation consistency), and its
    /// scale in metres.
    pub offset_weight: f32,
    pub offset_scale: f32,
    /// Edge strain of the displaced canonical mesh (the discrete form of REC-MV's rigidity term on the
    /// deformation's singular values), over this many edges per garment and frame.
    pub rigidity_weight: f32,
    pub rigidity_edges: usize,
    /// Vertices per garment and frame the offset penalty is estimated on.
    pub regularizer_points: usize,
    /// DCT high-frequency magnitude of the posed joints' trajectory (REC-MV's skeleton smoothness).
    pub smoothness_weight: f32,
    /// Prior on each batch frame's corrections: their mean square in units of `pose_sigma` (radians)
    /// and `trans_sigma` (metres).
    pub pose_prior_weight: f32,
    pub pose_sigma: f32,
    pub trans_sigma: f32,
    /// Weight of the body's own silhouette (the person's pixels no reconstructed garment covers) against
    /// one garment's: what the poses of the head, hands and bare limbs are fitted to.
    pub body_weight: f32,
    /// Weight per squared working-size pixel of the curve projection Chamfer.
    pub curve_weight: f32,
    /// Weight per squared working-size pixel of the silhouette outline Chamfer (`contour`): the mask
    /// term's reach is the splat's radius, this one's several pixels. Measured at 300 iterations on the
    /// tuning captures (seeds 3 and 5, 60 frames, 512 px), CD without it / at 0.05 / 0.15 / 0.5: dress walk
    /// s3 1.058 (motion dropped by the IoU check) / 0.901 / 0.879 / 0.849 cm; top and skirt walk s5 0.602
    /// and 0.905 / 0.575 and 0.848 / 0.567 and 0.826 / 0.654 and 0.833: past 0.15 the top gets worse.
    pub contour_weight: f32,
    /// The colour residual of the garments' visible vertices (`photometric`); weight 0 leaves it out.
    pub photometric: PhotometricOptions,
    /// Refine poses and translations (else only the deformation field moves). Off in the presets: on a
    /// top and pants (rotate, seed 3, 20 frames, 256 px) it moved exact poses (noise 0) by 0.28 degrees
    /// mean over the joints at the same CD, and took jittered ones (noise 1) from 1.40 to 1.66 degrees from
    /// the truth, the top's CD 0.794 -> 0.863 cm: the silhouettes trade pose against the garments' shape.
    /// At full size (rotate, seed 3, noise 1, 60 frames, 512 px) 100 iterations took the joints from
    /// 1.53 to 1.42 degrees from the truth with pants CD 0.812 -> 0.857 and top 0.683 -> 0.604 cm, and
    /// 300 took them to 1.48 degrees while accel rose from 0.20 to 0.66 cm/frame² (truth 0.19) and mask
    /// IoU to 0.937 / 0.932, above the truth's own 0.860 / 0.923: the corrections fit the labels' noise.
    pub refine_pose: bool,
    pub seed: u64,
}

impl Default for DynamicsOptions {
    fn default() -> Self {
        Self {
            field: FieldConfig::default(),
            iterations: 150,
            frames_per_iteration: 4,
            // Measured on a top and skirt walking (seed 3, 30 frames, 256 px): at 1e-3 the skirt's CD went
            // 1.346 -> 1.346 cm, at 3e-3 to 1.247 (its posed hem 2.60 -> 2.26 cm).
            learning_rate: 3e-3,
            code_learning_rate: 3e-3,
            pose_learning_rate: 1e-3,
            splat: SplatOptions {
                radius: 1.25,
                ..SplatOptions::default()
            },
            offset_weight: 0.1,
            offset_scale: 0.01,
            rigidity_weight: 1.0,
            rigidity_edges: 1024,
            regularizer_points: 1024,
            smoothness_weight: 2.0,
            pose_prior_weight: 0.01,
            pose_sigma: 2f32.to_radians(),
            trans_sigma: 0.02,
            body_weight: 1.0,
            curve_weight: 2e-3,
            contour_weight: 0.15,
            photometric: PhotometricOptions::default(),
            refine_pose: false,
            seed: 11,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum DynamicsError {
    #[error("splat: {0}")]
    Splat(#[from] SplatError),
    #[error("occluders: {0}")]
    Render(#[from] RenderError),
    #[error("cancelled")]
    Cancelled,
}

/// One garment as the loop moves it.
pub struct GarmentInput<'a> {
    /// The registered canonical mesh: what every frame poses.
    pub mesh: &'a Mesh,
    pub weights: &'a dyn WeightSource,
    /// Each loop's vertices, with the index of its targets in `Scene::curves` entries (None: never seen).
    pub loops: Vec<(Option<usize>, Vec<u32>)>,
}

/// What the loop fits to: all frames' masks at the working size, the body, the captured poses, the
/// garments, and per frame the detected 2D curves (full-resolution pixels) by observed-curve index.
pub struct Scene<'a> {
    pub views: &'a dyn Views,
    /// Full-resolution width over the working width: maps curve pixels to the working camera.
    pub downscale: f32,
    pub body: &'a BodyModel,
    pub shaped: &'a ShapedBody,
    pub captured: Vec<([f32; POSE_LEN], [f32; 3])>,
    pub garments: Vec<GarmentInput<'a>>,
    pub curves: Vec<Vec<Vec<[f32; 2]>>>,
    /// Per frame the body's silhouette target at the working size (empty: no body term).
    pub body_targets: Vec<Vec<bool>>,
    /// Per frame its colours at the working size, 0..1 as stored (empty: no photometric term).
    pub images: Vec<Vec<[f32; 3]>>,
}

/// The loop's result: refined poses, and per garment and frame each canonical vertex's offset.
#[derive(Debug, Clone)]
pub struct Motions {
    pub poses: Vec<([f32; POSE_LEN], [f32; 3])>,
    /// `[garment][frame][vertex]`, metres.
    pub offsets: Vec<Vec<Vec<[f32; 3]>>>,
    /// Mean mask loss over the batch per iteration.
    pub history: Vec<f64>,
    /// What the offsets and poses were computed from (None: the unmoved meshes).
    pub weights: Option<MotionWeights>,
}

impl Scene<'_> {
    fn frames(&self) -> usize {
        self.captured.len()
    }

    fn skeleton(&self) -> Skeleton {
        Skeleton {
            parents: self.body.parents,
            rest_joints: self.shaped.joints.map(|j| j.map(|x| x as f32)),
        }
    }

    fn meshes(&self) -> Vec<&Mesh> {
        self.garments.iter().map(|g| g.mesh).collect()
    }

    /// Per garment, the captured poses' posing of the registered mesh (no offsets): where the loop starts.
    pub fn unmoved(&self) -> Motions {
        Motions {
            poses: self.captured.clone(),
            offsets: self
                .garments
                .iter()
                .map(|g| vec![vec![[0.0; 3]; g.mesh.vertices.len()]; self.frames()])
                .collect(),
            history: Vec::new(),
            weights: None,
        }
    }

    /// Every garment in frame `t` under `motions`, and the body.
    pub fn posed(&self, motions: &Motions, t: usize) -> (Vec<Vec<[f32; 3]>>, Vec<[f32; 3]>) {
        let garments: Vec<(&Mesh, &dyn WeightSource)> =
            self.garments.iter().map(|g| (g.mesh, g.weights)).collect();
        pose_moved(self.body, self.shaped, &garments, motions, t)
    }
}

/// Frame `t` under `motions`: each garment's canonical mesh displaced by its offsets, weighted at the
/// displaced point, skinned with the frame's refined parameters and kept outside the body; and the body
/// skinned with them.
pub fn pose_moved(
    body: &BodyModel,
    shaped: &ShapedBody,
    garments: &[(&Mesh, &dyn WeightSource)],
    motions: &Motions,
    t: usize,
) -> (Vec<Vec<[f32; 3]>>, Vec<[f32; 3]>) {
    let (pose, trans) = &motions.poses[t];
    let (_, skin, _) = body.joint_transforms(&shaped.joints, pose, *trans);
    let mut posed = garments
        .iter()
        .zip(&motions.offsets)
        .map(|((mesh, weights), offsets)| {
            mesh.vertices
                .par_iter()
                .zip(&offsets[t])
                .map(|(v, o)| {
                    let x = [v[0] + o[0], v[1] + o[1], v[2] + o[2]];
                    skin.apply(&weights.weights_at(x), x)
                })
                .collect()
        })
        .collect::<Vec<_>>();
    let posed_body = skin.apply_all(&shaped.vertices, &body.weights);
    Skin::push_garments_out(&posed_body, &body.faces, &mut posed, POSED_CLEARANCE);
    (posed, posed_body)
}

fn tensor2(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn values(t: Tensor<2>) -> Vec<[f32; 3]> {
    let flat = t.into_data().try_to_vec::<f32>().unwrap_or_default();
    flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// A frame's mean garment mask loss, each garment's world gradient per vertex, and the body's.
type FrameGradients = (f64, Vec<Vec<[f32; 3]>>, Vec<[f32; 3]>);

/// The vertices a tracked evaluation needs, each once, in the order first asked for.
struct Rows {
    ids: Vec<u32>,
    row_of: Vec<u32>,
}

impl Rows {
    fn new(vertices: usize) -> Self {
        Self {
            ids: Vec::new(),
            row_of: vec![u32::MAX; vertices],
        }
    }

    /// The row of vertex `v`, added when new.
    fn add(&mut self, v: u32) -> u32 {
        let slot = &mut self.row_of[v as usize];
        if *slot == u32::MAX {
            *slot = self.ids.len() as u32;
            self.ids.push(v);
        }
        *slot
    }
}

/// Per garment its mesh's unique edges, for the rigidity term.
fn edges(mesh: &Mesh) -> Vec<[u32; 2]> {
    edge_faces(&mesh.faces)
        .into_iter()
        .map(|(edge, _)| edge)
        .collect()
}

/// Runs the loop. `iteration_done(i, loss)` is called after each iteration and cancels when it returns false.
pub fn optimize(
    scene: &Scene,
    options: &DynamicsOptions,
    device: &Device,
    mut iteration_done: impl FnMut(usize, f64) -> bool,
) -> Result<Motions, DynamicsError> {
    let frames = scene.frames();
    let garments = scene.garments.len();
    if frames == 0 || garments == 0 || options.iterations == 0 {
        return Ok(scene.unmoved());
    }
    let mut motion = Motion::new(&options.field, garments, frames, options.seed, device);
    let (mut net_optim, mut code_optim, mut pose_optim) = (
        AdamConfig::new().init(),
        AdamConfig::new().init(),
        AdamConfig::new().init(),
    );
    let mut rng = SplitMix64::new(options.seed);
    let loop_cx = LoopContext::new(scene, options, device);
    let mut history = Vec::with_capacity(options.iterations);
    for it in 0..options.iterations {
        let mut batch: Vec<usize> = (0..options.frames_per_iteration.min(frames))
            .map(|k| (it * options.frames_per_iteration + k) * 7919 % frames)
            .collect();
        batch.sort_unstable();
        batch.dedup();
        let (loss, mask_loss) = loop_cx.loss(&motion, &batch, &mut rng)?;
        let mut grads = loss.backward();
        let poses = GradientsParams::from_params(&mut grads, &motion, &[motion.pose.id, motion.trans.id]);
        let codes = GradientsParams::from_params(&mut grads, &motion, &[motion.codes.id]);
        let net = GradientsParams::from_module(&mut grads, &motion);
        let rate = |start: f64| cosine_rate(start, it, options.iterations);
        motion = net_optim.step(rate(options.learning_rate), motion, net);
        motion = code_optim.step(rate(options.code_learning_rate), motion, codes);
        if options.refine_pose {
            motion = pose_optim.step(rate(options.pose_learning_rate), motion, poses);
        }
        history.push(mask_loss);
        if !iteration_done(it, mask_loss) {
            return Err(DynamicsError::Cancelled);
        }
    }
    let trained = motion.valid();
    let mut motions = evaluate(&scene.meshes(), &scene.captured, &trained, options.refine_pose);
    motions.history = history;
    motions.weights = Some(trained.to_weights(options.field));
    Ok(motions)
}

/// One box around every garment: the shared network reads all of them in one space.
fn normalization(meshes: &[&Mesh]) -> Normalization {
    let all: Vec<[f32; 3]> = meshes.iter().flat_map(|m| m.vertices.iter().copied()).collect();
    Normalization::around(&all, 0.1)
}

/// The plain result of a trained `motion` on the garments `meshes` (in the order it was trained on):
/// refined poses (the captured ones unless `refine_pose`) and every garment's offsets in every frame.
pub fn evaluate(
    meshes: &[&Mesh],
    captured: &[([f32; POSE_LEN], [f32; 3])],
    motion: &Motion,
    refine_pose: bool,
) -> Motions {
    let frames = captured.len();
    let box_ = normalization(meshes);
    let (dp, dt) = motion.corrections(0, frames);
    let dp = dp.into_data().try_to_vec::<f32>().unwrap_or_default();
    let dt = dt.into_data().try_to_vec::<f32>().unwrap_or_default();
    let corrected = |values: &[f32], i: usize| {
        if refine_pose {
            values.get(i).copied().unwrap_or(0.0)
        } else {
            0.0
        }
    };
    let poses = captured
        .iter()
        .enumerate()
        .map(|(t, (p, tr))| {
            let pose = std::array::from_fn(|k| p[k] + corrected(&dp, t * POSE_LEN + k));
            let trans = std::array::from_fn(|k| tr[k] + corrected(&dt, t * 3 + k));
            (pose, trans)
        })
        .collect();
    let offsets = meshes
        .iter()
        .enumerate()
        .map(|(g, mesh)| {
            (0..frames)
                .map(|t| values(motion.offsets(&mesh.vertices, &box_, g * frames + t)))
                .collect()
        })
        .collect();
    Motions {
        poses,
        offsets,
        history: Vec::new(),
        weights: None,
    }
}

/// What every iteration shares: the scene, the skeleton, the box, the edges and the constant tensors.
struct LoopContext<'a> {
    scene: &'a Scene<'a>,
    options: &'a DynamicsOptions,
    device: Device,
    skeleton: Skeleton,
    normalization: Normalization,
    edges: Vec<Vec<[u32; 2]>>,
    /// Per garment each edge with its faces: where the outline can run.
    edge_faces: Vec<Vec<([u32; 2], [u32; 2])>>,
    /// `[frames, 72]` and `[frames, 3]`.
    captured_pose: Tensor<2>,
    captured_trans: Tensor<2>,
    /// DCT rows above the smooth band, `[high, frames]`.
    high_band: Option<Tensor<2>>,
    /// What the photometric term compares against, re-estimated every frame it sees.
    appearance: std::sync::Mutex<Appearance>,
}

impl<'a> LoopContext<'a> {
    fn new(scene: &'a Scene<'a>, options: &'a DynamicsOptions, device: &Device) -> Self {
        let frames = scene.frames();
        let poses: Vec<f32> = scene
            .captured
            .iter()
            .flat_map(|(p, _)| p.iter().copied())
            .collect();
        let trans: Vec<f32> = scene
            .captured
            .iter()
            .flat_map(|(_, t)| t.iter().copied())
            .collect();
        // REC-MV penalizes frequencies 10..29 of 30-frame windows: the upper two thirds of the band.
        let cut = frames.div_ceil(3);
        let high_band = (frames > cut && frames >= 6).then(|| {
            let basis = dct_basis(frames, frames);
            tensor2(basis[cut * frames..].to_vec(), [frames - cut, frames], device)
        });
        Self {
            scene,
            options,
            device: device.clone(),
            skeleton: scene.skeleton(),
            normalization: normalization(&scene.meshes()),
            edges: scene.garments.iter().map(|g| edges(g.mesh)).collect(),
            edge_faces: scene.garments.iter().map(|g| edge_faces(&g.mesh.faces)).collect(),
            captured_pose: tensor2(poses, [frames, POSE_LEN], device),
            captured_trans: tensor2(trans, [frames, 3], device),
            high_band,
            appearance: std::sync::Mutex::new(Appearance::new(
                &scene
                    .garments
                    .iter()
                    .map(|g| g.mesh.vertices.len())
                    .collect::<Vec<_>>(),
            )),
        }
    }

    /// Poses and translations (captured plus corrections) of `batch`, as tensors `[b, 72]`, `[b, 3]`.
    fn batch_poses(&self, motion: &Motion, batch: &[usize]) -> (Tensor<2>, Tensor<2>) {
        let rows = |t: usize| {
            let captured = (
                self.captured_pose.clone().narrow(0, t, 1),
                self.captured_trans.clone().narrow(0, t, 1),
            );
            if !self.options.refine_pose {
                return captured;
            }
            let (dp, dt) = motion.corrections(t, 1);
            (captured.0 + dp, captured.1 + dt)
        };
        let (p, t): (Vec<_>, Vec<_>) = batch.iter().map(|&t| rows(t)).unzip();
        (Tensor::cat(p, 0), Tensor::cat(t, 0))
    }

    /// The batch's total loss (tracked) and its mean mask loss.
    ///
    /// Every vertex is posed by the plain network; only the vertices the images pull on (those on the
    /// silhouettes and the curves) and a sample for the regularizers go through the tracked one, since
    /// inside a silhouette the mask's gradient is zero and those rows would cost the network for nothing.
    fn loss(
        &self,
        motion: &Motion,
        batch: &[usize],
        rng: &mut SplitMix64,
    ) -> Result<(Tensor<1>, f64), DynamicsError> {
        let plain = motion.valid();
        let (pose, trans) = self.batch_poses(motion, batch);
        let transforms = self.skeleton.skinning(pose, trans);
        let mut total = Tensor::<1>::zeros([1], &self.device);
        let mut mask_loss = 0.0;
        let per_frame = 1.0 / batch.len() as f32;
        for (b, &t) in batch.iter().enumerate() {
            let (pose_t, trans_t) = self.plain_pose(&plain, t);
            let (_, skin_t, _) =
                self.scene
                    .body
                    .joint_transforms(&self.scene.shaped.joints, &pose_t, trans_t);
            let mut moved = Vec::with_capacity(self.scene.garments.len());
            let mut worlds = Vec::with_capacity(self.scene.garments.len());
            for (g, garment) in self.scene.garments.iter().enumerate() {
                let offsets =
                    values(plain.offsets(&garment.mesh.vertices, &self.normalization, self.code_row(g, t)));
                let displaced: Vec<[f32; 3]> = garment
                    .mesh
                    .vertices
                    .iter()
                    .zip(&offsets)
                    .map(|(v, o)| [v[0] + o[0], v[1] + o[1], v[2] + o[2]])
                    .collect();
                let weights: Vec<[f32; NUM_JOINTS]> = displaced
                    .par_iter()
                    .map(|&x| garment.weights.weights_at(x))
                    .collect();
                worlds.push(
                    displaced
                        .iter()
                        .zip(&weights)
                        .map(|(x, w)| skin_t.apply(w, *x))
                        .collect::<Vec<_>>(),
                );
                moved.push(weights);
            }
            let body = skin_t.apply_all(&self.scene.shaped.vertices, &self.scene.body.weights);
            let (losses, gradients, body_gradient) = self.image_gradients(t, &worlds, &body, rng)?;
            mask_loss += losses / batch.len() as f64;
            let skin_b = transforms.clone().narrow(0, b, 1).reshape([NUM_JOINTS, 12]);
            if self.options.refine_pose {
                total = total
                    + self
                        .body_terms(motion, t, &body_gradient, skin_b.clone())
                        .mul_scalar(per_frame);
            }
            for (g, (gradient, weights)) in gradients.into_iter().zip(moved).enumerate() {
                let tracked = self.tracked_terms(motion, (g, t), &gradient, &weights, skin_b.clone(), rng);
                total = total + tracked.mul_scalar(per_frame);
            }
        }
        if self.options.refine_pose {
            total = total + self.smoothness(motion);
        }
        Ok((total, mask_loss))
    }

    fn code_row(&self, garment: usize, frame: usize) -> usize {
        garment * self.scene.frames() + frame
    }

    /// Frame `t`'s pose and translation under the plain motion.
    fn plain_pose(&self, plain: &Motion, t: usize) -> ([f32; POSE_LEN], [f32; 3]) {
        let (pose, trans) = self.scene.captured[t];
        if !self.options.refine_pose {
            return (pose, trans);
        }
        let (dp, dt) = plain.corrections(t, 1);
        let (dp, dt) = (dp.into_data().try_to_vec::<f32>().unwrap_or_default(), values(dt));
        let dt = dt.first().copied().unwrap_or([0.0; 3]);
        (
            std::array::from_fn(|k| pose[k] + dp.get(k).copied().unwrap_or(0.0)),
            std::array::from_fn(|k| trans[k] + dt[k]),
        )
    }

    /// One garment in one frame through the tracked network: the image surrogate on the vertices with a
    /// gradient, and the regularizers on a sample of vertices and edges.
    fn tracked_terms(
        &self,
        motion: &Motion,
        (g, t): (usize, usize),
        gradient: &[[f32; 3]],
        weights: &[[f32; NUM_JOINTS]],
        skin_b: Tensor<2>,
        rng: &mut SplitMix64,
    ) -> Tensor<1> {
        let o = self.options;
        let vertices = &self.scene.garments[g].mesh.vertices;
        let n = vertices.len() as u64;
        let edges = &self.edges[g];
        let drawn_edges: Vec<[u32; 2]> = (0..o.rigidity_edges.min(edges.len()))
            .map(|_| edges[(rng.next_u64() % edges.len() as u64) as usize])
            .collect();
        let drawn: Vec<u32> = (0..o.regularizer_points)
            .map(|_| (rng.next_u64() % n) as u32)
            .collect();
        let mut rows = Rows::new(vertices.len());
        let pulled: Vec<u32> = (0..vertices.len() as u32)
            .filter(|&v| gradient[v as usize] != [0.0; 3])
            .map(|v| rows.add(v))
            .collect();
        let sample: Vec<u32> = drawn.iter().map(|&v| rows.add(v)).collect();
        let edge_rows: Vec<[u32; 2]> = drawn_edges
            .iter()
            .map(|e| [rows.add(e[0]), rows.add(e[1])])
            .collect();
        let ids = rows.ids;
        let m = ids.len();
        let rest = tensor2(
            ids.iter().flat_map(|&v| vertices[v as usize]).collect(),
            [m, 3],
            &self.device,
        );
        let offsets = motion.offsets(
            &ids.iter().map(|&v| vertices[v as usize]).collect::<Vec<_>>(),
            &self.normalization,
            self.code_row(g, t),
        );
        let displaced = rest.clone() + offsets.clone();
        let mut total = Tensor::<1>::zeros([1], &self.device);
        if !pulled.is_empty() {
            let w = tensor2(
                pulled
                    .iter()
                    .flat_map(|&r| weights[ids[r as usize] as usize])
                    .collect(),
                [pulled.len(), NUM_JOINTS],
                &self.device,
            );
            let index = self.index(&pulled);
            let world = skin(displaced.clone().select(0, index), w, skin_b);
            let g = tensor2(
                pulled
                    .iter()
                    .flat_map(|&r| gradient[ids[r as usize] as usize])
                    .collect(),
                [pulled.len(), 3],
                &self.device,
            );
            total = total + (world * g).sum();
        }
        total + self.regularizers(&offsets, (&rest, &displaced), &sample, &edge_rows)
    }

    /// Deformation consistency (Geman-McClure of |D|²) on the `sample` rows and rigidity (edge strain of
    /// the displaced mesh) on the `edges` rows of one tracked evaluation.
    fn regularizers(
        &self,
        offsets: &Tensor<2>,
        (rest, displaced): (&Tensor<2>, &Tensor<2>),
        sample: &[u32],
        edges: &[[u32; 2]],
    ) -> Tensor<1> {
        let o = self.options;
        let mut total = Tensor::<1>::zeros([1], &self.device);
        let c2 = o.offset_scale * o.offset_scale;
        if !sample.is_empty() {
            let x = offsets
                .clone()
                .select(0, self.index(sample))
                .powi_scalar(2)
                .sum_dim(1)
                .div_scalar(c2);
            total = total
                + (x.clone().mul_scalar(2.0) / x.add_scalar(4.0))
                    .mean()
                    .mul_scalar(o.offset_weight);
        }
        if !edges.is_empty() && o.rigidity_weight > 0.0 {
            let (a, b) = (
                self.index(&edges.iter().map(|e| e[0]).collect::<Vec<_>>()),
                self.index(&edges.iter().map(|e| e[1]).collect::<Vec<_>>()),
            );
            let length2 = |p: &Tensor<2>| {
                (p.clone().select(0, a.clone()) - p.clone().select(0, b.clone()))
                    .powi_scalar(2)
                    .sum_dim(1)
            };
            let strain = (length2(displaced) / length2(rest).add_scalar(1e-12))
                .sub_scalar(1.0)
                .powi_scalar(2)
                .mean();
            total = total + strain.mul_scalar(o.rigidity_weight);
        }
        total
    }

    fn index(&self, rows: &[u32]) -> Tensor<1, Int> {
        let ids: Vec<i32> = rows.iter().map(|&r| r as i32).collect();
        Tensor::<1, Int>::from_data(TensorData::new(ids, [rows.len()]), &self.device)
    }

    /// One frame's body silhouette surrogate through the tracked skinning (its pulled vertices only) and
    /// the prior on the frame's corrections.
    fn body_terms(&self, motion: &Motion, t: usize, gradient: &[[f32; 3]], skin_b: Tensor<2>) -> Tensor<1> {
        let o = self.options;
        let (dp, dt) = motion.corrections(t, 1);
        let prior = dp.div_scalar(o.pose_sigma).powi_scalar(2).mean()
            + dt.div_scalar(o.trans_sigma).powi_scalar(2).mean();
        let mut total = prior.mul_scalar(o.pose_prior_weight);
        let pulled: Vec<u32> = (0..gradient.len() as u32)
            .filter(|&v| gradient[v as usize] != [0.0; 3])
            .collect();
        if pulled.is_empty() {
            return total;
        }
        let body = self.scene.body;
        let rest = &self.scene.shaped.vertices;
        let m = pulled.len();
        let points = tensor2(
            pulled.iter().flat_map(|&v| rest[v as usize]).collect(),
            [m, 3],
            &self.device,
        );
        let weights = tensor2(
            pulled.iter().flat_map(|&v| body.weights[v as usize]).collect(),
            [m, NUM_JOINTS],
            &self.device,
        );
        let g = tensor2(
            pulled.iter().flat_map(|&v| gradient[v as usize]).collect(),
            [m, 3],
            &self.device,
        );
        total = total
            + (skin(points, weights, skin_b) * g)
                .sum()
                .mul_scalar(o.body_weight);
        total
    }

    /// Skeleton smoothness over all frames: the DCT high band of the posed joints' trajectory.
    fn smoothness(&self, motion: &Motion) -> Tensor<1> {
        let frames = self.scene.frames();
        let Some(high) = &self.high_band else {
            return Tensor::<1>::zeros([1], &self.device);
        };
        let (dp, dt) = motion.corrections(0, frames);
        let transforms = self
            .skeleton
            .skinning(self.captured_pose.clone() + dp, self.captured_trans.clone() + dt);
        // A joint's world position is its skinning transform applied to its rest position.
        let joints: Vec<Tensor<2>> = (0..NUM_JOINTS)
            .map(|j| {
                let a = transforms.clone().narrow(1, j, 1).reshape([frames, 3, 4]);
                let r = self.skeleton.rest_joints[j];
                let h = Tensor::<3>::from_data(
                    TensorData::new(vec![r[0], r[1], r[2], 1.0], [1, 4, 1]),
                    &self.device,
                );
                a.matmul(h).reshape([frames, 3])
            })
            .collect();
        let trajectory = Tensor::cat(joints, 1);
        high.clone()
            .matmul(trajectory)
            .abs()
            .mean()
            .mul_scalar(self.options.smoothness_weight)
    }

    /// Per garment the mask loss of frame `t` and the world gradient of mask and curve losses at its vertices.
    fn image_gradients(
        &self,
        t: usize,
        worlds: &[Vec<[f32; 3]>],
        body: &[[f32; 3]],
        rng: &mut SplitMix64,
    ) -> Result<FrameGradients, DynamicsError> {
        let views = self.scene.views;
        let (width, height) = views.size();
        let camera = views.camera(t);
        let faces: Vec<&[[u32; 3]]> = self
            .scene
            .garments
            .iter()
            .map(|g| g.mesh.faces.as_slice())
            .collect();
        // One z-buffer per mesh, combined by minimum: each garment's occluders are the others and the body.
        let mut meshes: Vec<MeshView> = vec![(body, &self.scene.body.faces)];
        meshes.extend(worlds.iter().zip(&faces).map(|(w, f)| (w.as_slice(), *f)));
        let depths = meshes
            .iter()
            .map(|m| {
                Ok(rasterize_world(
                    &[*m],
                    |p| camera.screen(p),
                    width,
                    height,
                    &RasterOptions::default(),
                )?
                .depth)
            })
            .collect::<Result<Vec<Vec<f32>>, RenderError>>()?;
        let nearest = |skip: usize| -> Vec<f32> {
            (0..width * height)
                .map(|i| {
                    let garment = (1..depths.len())
                        .filter(|&m| m - 1 != skip)
                        .map(|m| depths[m][i])
                        .fold(f32::INFINITY, f32::min);
                    layered_occluder(depths[0][i], garment, &self.options.splat)
                })
                .collect()
        };
        // The curves' visibility test has its own tolerance, against the nearest surface as drawn.
        let all: Vec<f32> = (0..width * height)
            .map(|i| depths.iter().map(|d| d[i]).fold(f32::INFINITY, f32::min))
            .collect();
        let labels: Vec<Vec<bool>> = (0..worlds.len())
            .map(|g| undilate(views.target(t, g), width, height, DILATION))
            .collect();
        let mut loss = 0.0;
        let mut gradients = Vec::with_capacity(worlds.len());
        for (g, world) in worlds.iter().enumerate() {
            let depth = nearest(g);
            let mask = silhouette_loss(
                camera,
                width,
                height,
                world,
                &depth,
                views.target(t, g),
                &self.options.splat,
            )?;
            loss += mask.loss / worlds.len() as f64;
            let mut gradient = mask.gradient;
            self.add_curve_gradients(t, g, world, &all, camera, &mut gradient);
            self.add_contour_gradients((g, world), (&depths, &labels), camera, &mut gradient);
            let posed = PosedGarment {
                garment: g,
                world,
                faces: faces[g],
                depth: &all,
                label: &labels[g],
            };
            self.add_photometric_gradients(t, &posed, rng, &mut gradient);
            gradients.push(gradient);
        }
        let body_gradient = match self.scene.body_targets.get(t).filter(|b| !b.is_empty()) {
            Some(target) if self.options.refine_pose => {
                let garments: Vec<f32> = (0..width * height)
                    .map(|i| depths[1..].iter().map(|d| d[i]).fold(f32::INFINITY, f32::min))
                    .collect();
                silhouette_loss(
                    camera,
                    width,
                    height,
                    body,
                    &garments,
                    target,
                    &self.options.splat,
                )?
                .gradient
            }
            _ => Vec::new(),
        };
        Ok((loss, gradients, body_gradient))
    }

    /// The colour residual of one garment in frame `t`, its gradient added to `gradient`.
    fn add_photometric_gradients(
        &self,
        t: usize,
        posed: &PosedGarment,
        rng: &mut SplitMix64,
        gradient: &mut [[f32; 3]],
    ) {
        let options = &self.options.photometric;
        let Some(rgb) = self.scene.images.get(t).filter(|_| options.weight > 0.0) else {
            return;
        };
        let (width, height) = self.scene.views.size();
        if rgb.len() != width * height {
            return;
        }
        let image = Image { width, height, rgb };
        let camera = self.scene.views.camera(t);
        let mut appearance = self.appearance.lock().unwrap_or_else(|e| e.into_inner());
        appearance.frame(posed, (&image, camera), options, rng, gradient);
    }

    /// The outline Chamfer of garment `g` (its vertices `world`) against its label, its gradient added
    /// to `gradient`. `depths` are the body's z-buffer and each garment's, `labels` the parsed labels.
    fn add_contour_gradients(
        &self,
        (g, world): (usize, &[[f32; 3]]),
        (depths, labels): (&[Vec<f32>], &[Vec<bool>]),
        camera: &Camera,
        gradient: &mut [[f32; 3]],
    ) {
        if self.options.contour_weight <= 0.0 {
            return;
        }
        let (width, height) = self.scene.views.size();
        let pixels = width * height;
        let other_depth: Vec<f32> = (0..pixels)
            .map(|i| {
                (0..depths.len())
                    .filter(|&m| m != g + 1)
                    .map(|m| depths[m][i])
                    .fold(f32::INFINITY, f32::min)
            })
            .collect();
        let other_labels: Vec<bool> = (0..pixels)
            .map(|i| (0..labels.len()).any(|k| k != g && labels[k][i]))
            .collect();
        let layers = Layers {
            width,
            height,
            own_depth: &depths[g + 1],
            other_depth: &other_depth,
            label: &labels[g],
            other_labels: &other_labels,
        };
        let outline = layers.drawn_outline();
        let projected: Vec<([f32; 2], f32)> = world.iter().map(|&p| camera.project_with_depth(p)).collect();
        let uv: Vec<[f32; 2]> = projected.iter().map(|(uv, _)| *uv).collect();
        let rim = rim_vertices(&self.scene.garments[g].mesh.faces, &self.edge_faces[g], &uv);
        let seen = |z: f32, i: usize| z <= depths[g + 1][i].min(other_depth[i]) + CURVE_DEPTH_TOLERANCE;
        let on_outline: Vec<(usize, [f32; 2])> = projected
            .iter()
            .enumerate()
            .filter(|&(v, _)| rim[v])
            .filter_map(|(v, &([u, w], z))| {
                let (px, py) = (u.round(), w.round());
                if z <= 0.0 || px < 0.0 || py < 0.0 || px >= width as f32 || py >= height as f32 {
                    return None;
                }
                let i = py as usize * width + px as usize;
                (outline[i] && seen(z, i)).then_some((v, [u, w]))
            })
            .collect();
        let points: Vec<[f32; 2]> = on_outline.iter().map(|(_, uv)| *uv).collect();
        let (_, guv) = chamfer(&points, &layers.target_points());
        let weight = self.options.contour_weight;
        for ((v, _), d) in on_outline.iter().zip(guv) {
            let jac = camera.pixel_jacobian(world[*v]);
            let gw = &mut gradient[*v];
            for c in 0..3 {
                gw[c] += weight * (jac[0][c] * d[0] + jac[1][c] * d[1]);
            }
        }
    }

    /// The curve projection Chamfer of garment `g` in frame `t` (visible loop vertices against the detected
    /// pieces, both ways, Huber), its gradient added to `gradient`.
    fn add_curve_gradients(
        &self,
        t: usize,
        g: usize,
        world: &[[f32; 3]],
        depth: &[f32],
        camera: &Camera,
        gradient: &mut [[f32; 3]],
    ) {
        let Some(observed) = self.scene.curves.get(t) else {
            return;
        };
        let (width, height) = self.scene.views.size();
        let s = self.scene.downscale;
        for (target_index, ring) in &self.scene.garments[g].loops {
            let Some(targets) = target_index
                .and_then(|i| observed.get(i))
                .filter(|t| !t.is_empty())
            else {
                continue;
            };
            let targets: Vec<[f32; 2]> = targets.iter().map(|p| p.map(|c| (c + 0.5) / s - 0.5)).collect();
            let visible: Vec<(u32, [f32; 2], [[f32; 3]; 2])> = ring
                .iter()
                .filter_map(|&v| {
                    let p = world[v as usize];
                    let ([u, w], z) = camera.project_with_depth(p);
                    let (px, py) = (u.round(), w.round());
                    if z <= 0.0 || px < 0.0 || py < 0.0 || px >= width as f32 || py >= height as f32 {
                        return None;
                    }
                    let front = depth[py as usize * width + px as usize];
                    (z <= front + CURVE_DEPTH_TOLERANCE).then(|| (v, [u, w], camera.pixel_jacobian(p)))
                })
                .collect();
            if visible.is_empty() {
                continue;
            }
            let mut guv = vec![[0.0f32; 2]; visible.len()];
            let nearest = |p: [f32; 2], set: &mut dyn Iterator<Item = [f32; 2]>| {
                set.enumerate()
                    .map(|(j, q)| (j, (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)))
                    .fold((0, f32::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
            };
            let w_p = self.options.curve_weight * CURVE_TO_TARGET_WEIGHT / visible.len() as f32;
            for (k, (_, uv, _)) in visible.iter().enumerate() {
                let (j, d2) = nearest(*uv, &mut targets.iter().copied());
                let scale = w_p * huber_slope(d2);
                guv[k][0] += 2.0 * scale * (uv[0] - targets[j][0]);
                guv[k][1] += 2.0 * scale * (uv[1] - targets[j][1]);
            }
            let w_q = self.options.curve_weight / targets.len() as f32;
            for q in &targets {
                let (k, d2) = nearest(*q, &mut visible.iter().map(|v| v.1));
                let scale = w_q * huber_slope(d2);
                guv[k][0] += 2.0 * scale * (visible[k].1[0] - q[0]);
                guv[k][1] += 2.0 * scale * (visible[k].1[1] - q[1]);
            }
            for ((v, _, jac), d) in visible.iter().zip(guv) {
                let gw = &mut gradient[*v as usize];
                for c in 0..3 {
                    gw[c] += jac[0][c] * d[0] + jac[1][c] * d[1];
                }
            }
        }
    }
}

/// A loop vertex counts as seen when it is at most this far behind the nearest surface at its pixel.
const CURVE_DEPTH_TOLERANCE: f32 = 0.01;
/// Weight of the Chamfer direction from projected loop vertices to the detected pieces: detection finds
/// only part of what is visible, so that direction would shrink loops towards what was found.
const CURVE_TO_TARGET_WEIGHT: f32 = 0.2;
/// Residuals past this many working pixels pull linearly, past three times it not at all.
const CURVE_HUBER_PX: f32 = 4.0;

/// d(rho)/d(d²) of the Huber-then-flat penalty on a squared residual.
fn huber_slope(d2: f32) -> f32 {
    let d = d2.sqrt();
    if d <= CURVE_HUBER_PX {
        1.0
    } else if d > 3.0 * CURVE_HUBER_PX {
        0.0
    } else {
        CURVE_HUBER_PX / d
    }
}
