//! The true garments of a synthetic capture: randomised shape parameters, canonical meshes cut from the
//! offset rest body (skirts and dresses with a hanging tube), wrinkles, skinning weights and swing weights.

// Independent of the project's templates on purpose: the reconstruction must not be graded against
// its own starting point. Canonical space is the shaped body's rest pose (metres, +y up, faces +z,
// the subject's left at +x). Every mesh is an open manifold whose boundary loops are exactly its type's
// feature curves, each kept as an ordered loop of vertex ids.

use std::collections::HashMap;

use serde::Serialize;

use super::rng::Rng;
use crate::body::{NUM_JOINTS, ShapedBody, SkinningField, joint_index};
use crate::garment::{CurveName, GarmentType};
use crate::geometry::clip::{VertexOrigin, clip_by_values, component_of_face};
use crate::geometry::mesh::{add, dot, lerp, norm, normalize, scale, sub, vertex_normals};
use crate::geometry::{Mesh, PointGrid};

/// Vertex budget per garment (body piece and tube together).
pub const MAX_VERTICES: usize = 15_000;
/// Vertical spacing of a hanging tube's rings; the budget may widen it.
const RING_SPACING: f32 = 0.015;
/// Extra stand-off of an upper garment over the bottom it covers, so the bottom's waist stays hidden.
const LAYER_GAP: f32 = 0.008;

/// One sinusoid of the wrinkle field: `sin(2π (direction · p) / wavelength + phase)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Wave {
    pub direction: [f32; 3],
    pub wavelength: f32,
    pub phase: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PatternKind {
    Stripes,
    Checks,
    Noise,
}

/// The procedural texture of a garment, evaluated at canonical positions so it moves with the cloth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pattern {
    pub kind: PatternKind,
    pub base: [u8; 3],
    pub accent: [u8; 3],
    /// Period (stripes, checks) or feature size (noise), metres.
    pub scale: f32,
    pub direction: [f32; 3],
}

/// A garment's randomised shape. Heights are canonical y (metres) of the shaped body's rest pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GarmentParams {
    #[serde(rename = "type")]
    pub garment_type: GarmentType,
    /// Stand-off from the skin before wrinkles (looseness), metres.
    pub ease: f32,
    /// Peak-to-peak height of the wrinkle field along the normal, metres.
    pub wrinkle_amplitude: f32,
    pub waves: Vec<Wave>,
    /// Upper garments: the hem; pants: the leg hems; skirts and dresses: the hanging hem.
    pub hem_y: f32,
    /// Bottoms: the waist line.
    pub waist_y: Option<f32>,
    /// Skirts and dresses: where the body piece ends and the hanging tube starts.
    pub hip_y: Option<f32>,
    /// Sleeves: the cuff's fraction along shoulder-elbow (short) or elbow-wrist (long).
    pub sleeve_fraction: Option<f32>,
    /// Skirts and dresses: extra radius at the hem.
    pub flare: f32,
    /// How far the neckline dips in front, metres.
    pub neck_drop: f32,
    /// Coat: half-width of the open front, metres.
    pub front_gap: f32,
    /// Upper garment over a bottom: the stand-off it keeps below the bottom's waist line.
    pub layer: Option<Layer>,
    pub pattern: Pattern,
}

/// How an upper garment covers the bottom under it: below `waist_y` (with a 5 cm blend band above it)
/// its stand-off is at least `offset`, more than the bottom's largest, so the bottom's waist stays hidden.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Layer {
    pub offset: f32,
    pub waist_y: f32,
}

/// A true garment in canonical space with everything needed to pose it.
#[derive(Debug, Clone)]
pub struct TrueGarment {
    pub params: GarmentParams,
    pub mesh: Mesh,
    /// Feature curves in the type's declared order, each a closed loop of boundary vertex ids.
    pub curves: Vec<(CurveName, Vec<u32>)>,
    /// Skinning weights per vertex.
    pub weights: Vec<[f32; NUM_JOINTS]>,
    /// How much secondary (swing) motion each vertex gets: 0 on the body, growing to 1 at a hanging hem.
    pub swing: Vec<f32>,
    /// Centre (x, z) and top height of the hanging tube, the pivot of its swing.
    pub swing_pivot: [f32; 3],
    /// Length of the hanging tube (0 without one).
    pub swing_length: f32,
}

impl TrueGarment {
    pub fn garment_type(&self) -> GarmentType {
        self.params.garment_type
    }
}

/// Body joints in the rest pose and a few heights read off the surface.
pub(crate) struct Landmarks {
    joints: [[f32; 3]; NUM_JOINTS],
    /// Lowest point of the torso's mid-line: the crotch.
    pub crotch_y: f32,
}

impl Landmarks {
    pub fn new(shaped: &ShapedBody) -> Self {
        let joints = shaped.joints.map(|p| p.map(|x| x as f32));
        let knee = joints[joint_index("left_knee").unwrap_or(4)][1];
        let crotch_y = shaped
            .vertices
            .iter()
            .filter(|v| v[0].abs() < 0.012 && v[1] > knee)
            .map(|v| v[1])
            .fold(f32::INFINITY, f32::min);
        let pelvis = joints[0][1];
        Self {
            joints,
            crotch_y: if crotch_y.is_finite() {
                crotch_y
            } else {
                pelvis - 0.1
            },
        }
    }

    pub fn joint(&self, name: &str) -> [f32; 3] {
        joint_index(name).map_or([0.0; 3], |i| self.joints[i])
    }
}

/// The stand-off of a garment point: ease plus wrinkles, never below the ease.
fn offset_at(params: &GarmentParams, p: [f32; 3]) -> f32 {
    let o = params.ease + params.wrinkle_amplitude * 0.5 * (1.0 + wrinkle(params, p));
    match params.layer {
        Some(layer) => {
            let t = ((layer.waist_y + 0.09 - p[1]) / 0.05).clamp(0.0, 1.0);
            o.max(layer.offset * t * t * (3.0 - 2.0 * t))
        }
        None => o,
    }
}

/// The largest stand-off a garment can have (ease plus full wrinkle).
pub fn max_offset(params: &GarmentParams) -> f32 {
    params.ease + params.wrinkle_amplitude
}

const PALETTE: [[u8; 3]; 10] = [
    [40, 70, 150],
    [160, 40, 45],
    [40, 120, 70],
    [200, 170, 60],
    [90, 60, 130],
    [30, 30, 35],
    [210, 210, 205],
    [180, 90, 40],
    [60, 130, 160],
    [130, 120, 100],
];

fn pattern(rng: &mut Rng, kind: PatternKind) -> Pattern {
    let base = PALETTE[rng.below(PALETTE.len())];
    let shift = if base.iter().map(|&c| c as u32).sum::<u32>() > 380 {
        -1.0
    } else {
        1.0
    };
    let amount = rng.range(0.25, 0.45);
    let accent = base.map(|c| {
        let c = c as f32;
        let target = if shift > 0.0 { 255.0 } else { 0.0 };
        (c + (target - c) * amount).round() as u8
    });
    let scale = match kind {
        PatternKind::Stripes => rng.range(0.03, 0.08),
        PatternKind::Checks => rng.range(0.04, 0.09),
        PatternKind::Noise => rng.range(0.03, 0.07),
    };
    let mut direction = rng.direction();
    if kind == PatternKind::Stripes {
        // Mostly horizontal or vertical stripes, as clothes have.
        direction = if rng.unit() < 0.6 {
            normalize([direction[0] * 0.2, 1.0, direction[2] * 0.2])
        } else {
            normalize([1.0, direction[1] * 0.2, direction[2] * 0.2])
        };
    }
    Pattern {
        kind,
        base,
        accent,
        scale,
        direction,
    }
}

/// Samples the shape of `g`. `covers` is the bottom this upper garment is worn over.
pub(crate) fn sample_params(
    g: GarmentType,
    l: &Landmarks,
    rng: &mut Rng,
    kind: PatternKind,
    covers: Option<&GarmentParams>,
) -> GarmentParams {
    use GarmentType as G;
    let pelvis = l.joint("pelvis")[1];
    let hip = l.joint("left_hip")[1];
    let knee = l.joint("left_knee")[1];
    let ankle = l.joint("left_ankle")[1];
    let ease = match g {
        G::ShortSleeveUpper | G::LongSleeveUpper => rng.range(0.015, 0.03),
        G::NoSleeveUpper | G::Tube => rng.range(0.01, 0.02),
        G::Coat => rng.range(0.03, 0.04),
        G::Dress => rng.range(0.012, 0.025),
        G::Skirt => rng.range(0.01, 0.015),
        G::LongPants | G::ShortPants => rng.range(0.01, 0.022),
    };
    let wrinkle_amplitude = rng.range(0.005, 0.02);
    let waves = (0..4)
        .map(|_| Wave {
            direction: rng.direction(),
            wavelength: rng.range(0.1, 0.35),
            phase: rng.range(0.0, std::f32::consts::TAU),
        })
        .collect();
    // Clothes never reach into the crotch: every cut near it keeps a margin.
    let above_crotch = l.crotch_y + 0.05;
    let upper_hem = match covers {
        Some(b) => b.waist_y.unwrap_or(pelvis) - rng.range(0.05, 0.1),
        None => pelvis - rng.range(0.0, 0.08),
    }
    .max(above_crotch);
    let (hem_y, waist_y, hip_y, sleeve_fraction, flare) = match g {
        G::ShortSleeveUpper => (upper_hem, None, None, Some(rng.range(0.3, 0.75)), 0.0),
        G::LongSleeveUpper => (upper_hem, None, None, Some(rng.range(0.6, 0.92)), 0.0),
        G::Coat => (upper_hem, None, None, Some(rng.range(0.7, 0.95)), 0.0),
        G::NoSleeveUpper | G::Tube => (upper_hem, None, None, None, 0.0),
        G::Dress => {
            let hip_y = (pelvis - 0.04).max(above_crotch);
            let hem = hip + (knee - hip) * rng.range(0.6, 1.5);
            (hem, None, Some(hip_y), None, rng.range(0.03, 0.16))
        }
        G::Skirt => {
            let hip_y = (pelvis - 0.04).max(above_crotch);
            let hem = hip + (knee - hip) * rng.range(0.5, 1.25);
            (
                hem,
                Some(pelvis + rng.range(0.03, 0.09)),
                Some(hip_y),
                None,
                rng.range(0.02, 0.14),
            )
        }
        G::LongPants => (
            ankle + rng.range(0.03, 0.1),
            Some(pelvis + rng.range(0.03, 0.09)),
            None,
            None,
            0.0,
        ),
        G::ShortPants => (
            (hip + (knee - hip) * rng.range(0.35, 0.8)).min(l.crotch_y - 0.05),
            Some(pelvis + rng.range(0.03, 0.09)),
            None,
            None,
            0.0,
        ),
    };
    let neck_drop = rng.range(0.02, 0.09);
    let front_gap = if g == G::Coat { rng.range(0.01, 0.03) } else { 0.0 };
    let pattern = pattern(rng, kind);
    GarmentParams {
        garment_type: g,
        ease,
        wrinkle_amplitude,
        waves,
        hem_y,
        waist_y,
        hip_y,
        sleeve_fraction,
        flare,
        neck_drop,
        front_gap,
        layer: covers.map(|b| Layer {
            offset: max_offset(b) + LAYER_GAP,
            waist_y: b.waist_y.unwrap_or(pelvis),
        }),
        pattern,
    }
}

/// A signed cut in canonical space: the garment keeps where it is positive.
type Cut = Box<dyn Fn([f32; 3]) -> f32 + Sync + Send>;

/// The cuts of a garment's body piece, each labelled with the curve it makes, and a point the piece
/// surely covers (to pick the right component after cutting).
fn cuts(p: &GarmentParams, l: &Landmarks) -> (Vec<(CurveName, Cut)>, [f32; 3]) {
    use CurveName as C;
    use GarmentType as G;
    let pelvis = l.joint("pelvis");
    let spine3 = l.joint("spine3");
    let neck = l.joint("neck");
    let neck_cut = || -> Cut {
        let top = neck[1] + 0.012;
        let slope = p.neck_drop / 0.1;
        let (nz, half_width) = (neck[2], 0.075);
        Box::new(move |q: [f32; 3]| {
            top - q[1] - slope * (q[2] - nz).max(0.0) + 2.0 * (q[0].abs() - half_width).max(0.0)
        })
    };
    let hem_keep_above = |y: f32| -> Cut { Box::new(move |q: [f32; 3]| q[1] - y) };
    let keep_below = |y: f32| -> Cut { Box::new(move |q: [f32; 3]| y - q[1]) };
    let cuff = |side: &str| -> Cut {
        let s = l.joint(&format!("{side}_shoulder"));
        let e = l.joint(&format!("{side}_elbow"));
        let w = l.joint(&format!("{side}_wrist"));
        let f = p.sleeve_fraction.unwrap_or(0.5);
        let (at, dir) = if p.garment_type == G::ShortSleeveUpper {
            (lerp(s, e, f), normalize(sub(e, s)))
        } else {
            (lerp(e, w, f), normalize(sub(w, e)))
        };
        Box::new(move |q: [f32; 3]| dot(sub(at, q), dir))
    };
    // An armhole: a plane across the arm's root that bends away below the chest, so the torso's sides
    // are never reached.
    let armhole = |side: &str| -> Cut {
        let s = l.joint(&format!("{side}_shoulder"));
        let e = l.joint(&format!("{side}_elbow"));
        let at = lerp(s, e, 0.06);
        let dir = normalize(sub(e, s));
        let below = spine3[1] - 0.04;
        Box::new(move |q: [f32; 3]| dot(sub(at, q), dir) + 2.5 * (below - q[1]).max(0.0))
    };
    // One leg's hem; the other side's value climbs with |x| so the split at the mid-line is smooth.
    let pant = |left: bool| -> Cut {
        let y = p.hem_y;
        let sign = if left { 1.0 } else { -1.0 };
        Box::new(move |q: [f32; 3]| q[1] - y + 10.0 * (-sign * q[0]).max(0.0))
    };
    let back_of_chest = add(lerp(spine3, neck, 0.1), [0.0, 0.0, -0.1]);
    match p.garment_type {
        G::ShortSleeveUpper | G::LongSleeveUpper => (
            vec![
                (C::Neck, neck_cut()),
                (C::LeftCuff, cuff("left")),
                (C::RightCuff, cuff("right")),
                (C::UpperBottom, hem_keep_above(p.hem_y)),
            ],
            back_of_chest,
        ),
        G::Coat => {
            let (gap, front_z) = (p.front_gap, spine3[2]);
            (
                vec![
                    (C::Opening, neck_cut()),
                    (C::LeftCuff, cuff("left")),
                    (C::RightCuff, cuff("right")),
                    (C::Opening, hem_keep_above(p.hem_y)),
                    (
                        C::Opening,
                        Box::new(move |q: [f32; 3]| (q[0].abs() - gap).max(front_z - q[2])),
                    ),
                ],
                back_of_chest,
            )
        }
        G::NoSleeveUpper => (
            vec![
                (C::Neck, neck_cut()),
                (C::LeftCuff, armhole("left")),
                (C::RightCuff, armhole("right")),
                (C::BottomCurve, hem_keep_above(p.hem_y)),
            ],
            back_of_chest,
        ),
        G::Dress => (
            vec![
                (C::Neck, neck_cut()),
                (C::LeftCuff, armhole("left")),
                (C::RightCuff, armhole("right")),
                (C::BottomCurve, hem_keep_above(p.hip_y.unwrap_or(pelvis[1]))),
            ],
            back_of_chest,
        ),
        G::Tube => (
            vec![
                (C::Neck, keep_below(spine3[1] - 0.02)),
                (C::BottomCurve, hem_keep_above(p.hem_y)),
            ],
            add(lerp(pelvis, spine3, 0.5), [0.0, 0.0, -0.1]),
        ),
        G::Skirt => {
            let (waist, hip) = (p.waist_y.unwrap_or(pelvis[1]), p.hip_y.unwrap_or(pelvis[1]));
            (
                vec![
                    (C::UpperBottom, keep_below(waist)),
                    (C::BottomCurve, hem_keep_above(hip)),
                ],
                [pelvis[0], 0.5 * (waist + hip), pelvis[2] - 0.1],
            )
        }
        G::LongPants | G::ShortPants => (
            vec![
                (C::UpperBottom, keep_below(p.waist_y.unwrap_or(pelvis[1]))),
                (C::LeftPant, pant(true)),
                (C::RightPant, pant(false)),
            ],
            lerp(l.joint("left_hip"), l.joint("left_knee"), 0.3),
        ),
    }
}

/// A piece of the rest body surface: positions on the skin, the skin's normals there, and faces.
struct Piece {
    rest: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    faces: Vec<[u32; 3]>,
}

fn cut_body(
    shaped: &ShapedBody,
    faces: &[[u32; 3]],
    normals: &[[f32; 3]],
    cuts: &[(CurveName, Cut)],
    anchor: [f32; 3],
) -> Option<Piece> {
    let rest = &shaped.vertices;
    let values: Vec<f32> = rest
        .iter()
        .map(|&p| cuts.iter().map(|(_, c)| c(p)).fold(f32::INFINITY, f32::min))
        .collect();
    let (clipped, origins) = clip_by_values(&Mesh::new(rest.clone(), faces.to_vec()), &values);
    if clipped.faces.is_empty() {
        return None;
    }
    let seed = clipped
        .faces
        .iter()
        .enumerate()
        .map(|(i, f)| (i, norm(sub(clipped.vertices[f[0] as usize], anchor))))
        .fold((0, f32::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
        .0;
    let keep = component_of_face(&clipped, seed);
    let mut mesh = Mesh::new(
        clipped.vertices.clone(),
        keep.iter().map(|&f| clipped.faces[f]).collect(),
    );
    let map = mesh.compact();
    let mut piece_normals = vec![[0.0f32; 3]; mesh.vertices.len()];
    for (old, new) in map.iter().enumerate() {
        if let Some(n) = new {
            piece_normals[*n as usize] = match origins[old] {
                VertexOrigin::Original(i) => normals[i as usize],
                VertexOrigin::Edge { a, b, t } => {
                    normalize(lerp(normals[a as usize], normals[b as usize], t))
                }
            };
        }
    }
    Some(Piece {
        rest: mesh.vertices,
        normals: piece_normals,
        faces: mesh.faces,
    })
}

/// One 1-to-4 midpoint subdivision; boundary loops stay loops (their edges gain midpoints).
fn subdivide(piece: &Piece) -> Piece {
    let mut rest = piece.rest.clone();
    let mut normals = piece.normals.clone();
    let mut mids: HashMap<(u32, u32), u32> = HashMap::new();
    let mut mid = |a: u32, b: u32, rest: &mut Vec<[f32; 3]>, normals: &mut Vec<[f32; 3]>| -> u32 {
        *mids.entry((a.min(b), a.max(b))).or_insert_with(|| {
            rest.push(lerp(rest[a as usize], rest[b as usize], 0.5));
            normals.push(normalize(add(normals[a as usize], normals[b as usize])));
            (rest.len() - 1) as u32
        })
    };
    let mut faces = Vec::with_capacity(piece.faces.len() * 4);
    for &[a, b, c] in &piece.faces {
        let ab = mid(a, b, &mut rest, &mut normals);
        let bc = mid(b, c, &mut rest, &mut normals);
        let ca = mid(c, a, &mut rest, &mut normals);
        faces.extend_from_slice(&[[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
    }
    Piece { rest, normals, faces }
}

/// Labels each boundary loop with the curve of the cut that is tightest along most of it.
fn label_loops(
    mesh: &Mesh,
    rest: &[[f32; 3]],
    cuts: &[(CurveName, Cut)],
) -> Result<Vec<(CurveName, Vec<u32>)>, String> {
    let loops = mesh.boundary_loops().map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    for lp in loops {
        let mut votes: HashMap<CurveName, usize> = HashMap::new();
        for &v in &lp {
            let p = rest[v as usize];
            let (name, _) = cuts
                .iter()
                .map(|(n, c)| (*n, c(p)))
                .fold((cuts[0].0, f32::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            *votes.entry(name).or_insert(0) += 1;
        }
        let name = votes
            .into_iter()
            .max_by_key(|&(n, c)| (c, std::cmp::Reverse(n)))
            .map(|(n, _)| n)
            .ok_or("an empty boundary loop")?;
        out.push((name, lp));
    }
    Ok(out)
}

/// A hanging tube's result: the hem loop, each new vertex's depth fraction (0 at the top, 1 at the
/// hem), the tube's centre (x, top y, z) and its length.
struct Tube {
    hem: Vec<u32>,
    depth: Vec<(u32, f32)>,
    pivot: [f32; 3],
    length: f32,
}

/// Hangs a tube from `top` (a boundary loop of `mesh`) down to the hem: rings that enclose the legs
/// (the body's support in each ring direction plus ease), never narrowing, flaring towards the hem.
fn hang_tube(
    mesh: &mut Mesh,
    top: &[u32],
    body_rest: &[[f32; 3]],
    params: &GarmentParams,
    budget: usize,
) -> Tube {
    let n = top.len();
    let ring0: Vec<[f32; 3]> = top.iter().map(|&i| mesh.vertices[i as usize]).collect();
    let cx = ring0.iter().map(|p| p[0]).sum::<f32>() / n as f32;
    let cz = ring0.iter().map(|p| p[2]).sum::<f32>() / n as f32;
    let y0 = ring0.iter().map(|p| p[1]).sum::<f32>() / n as f32;
    let dirs: Vec<[f32; 2]> = ring0
        .iter()
        .map(|p| {
            let (dx, dz) = (p[0] - cx, p[2] - cz);
            let r = (dx * dx + dz * dz).sqrt().max(1e-6);
            [dx / r, dz / r]
        })
        .collect();
    let mut radius: Vec<f32> = ring0
        .iter()
        .map(|p| ((p[0] - cx).powi(2) + (p[2] - cz).powi(2)).sqrt())
        .collect();
    let length = (y0 - params.hem_y).max(0.05);
    let room = budget.saturating_sub(mesh.vertices.len()) / n.max(1);
    let rings = ((length / RING_SPACING).ceil() as usize).min(room.max(4)).max(4);
    let stand_off = params.ease + 0.5 * params.wrinkle_amplitude;
    let mut prev = top.to_vec();
    let mut depth = Vec::new();
    for k in 1..=rings {
        let t = k as f32 / rings as f32;
        let y = y0 - t * length;
        // The body's extent in each ring direction within a thin slab at this height.
        let slab: Vec<[f32; 2]> = body_rest
            .iter()
            .filter(|v| (v[1] - y).abs() < 0.015)
            .map(|v| [v[0] - cx, v[2] - cz])
            .collect();
        let mut ring = Vec::with_capacity(n);
        for j in 0..n {
            let d = dirs[j];
            let support = slab
                .iter()
                .map(|q| q[0] * d[0] + q[1] * d[1])
                .fold(0.0f32, f32::max);
            radius[j] = radius[j].max(support + stand_off);
            // The top ring's waviness fades out so the hem is level.
            let yj = y + (1.0 - t) * (ring0[j][1] - y0);
            let base = [cx + d[0] * radius[j], yj, cz + d[1] * radius[j]];
            let r = radius[j]
                + params.flare * t.powf(1.5)
                + 0.5 * params.wrinkle_amplitude * wrinkle(params, base);
            mesh.vertices.push([cx + d[0] * r, yj, cz + d[1] * r]);
            let id = (mesh.vertices.len() - 1) as u32;
            depth.push((id, t));
            ring.push(id);
        }
        for j in 0..n {
            let jn = (j + 1) % n;
            mesh.faces.push([prev[jn], prev[j], ring[j]]);
            mesh.faces.push([prev[jn], ring[j], ring[jn]]);
        }
        prev = ring;
    }
    Tube {
        hem: prev,
        depth,
        pivot: [cx, y0, cz],
        length,
    }
}

/// The wrinkle field alone, in [-1, 1].
fn wrinkle(params: &GarmentParams, p: [f32; 3]) -> f32 {
    let mut w = 0.0;
    for wave in &params.waves {
        w += (std::f32::consts::TAU * dot(wave.direction, p) / wave.wavelength + wave.phase).sin();
    }
    (w / (params.waves.len().max(1) as f32).sqrt()).clamp(-1.0, 1.0)
}

/// Moves points that are closer to the skin than `clearance` (or inside it) out along the skin's normal.
pub(crate) fn push_outside(
    points: &mut [[f32; 3]],
    skin: &PointGrid,
    skin_normals: &[[f32; 3]],
    clearance: f32,
) {
    let skin_points = skin.points();
    for p in points.iter_mut() {
        if let Some((i, _)) = skin.nearest(*p) {
            let n = skin_normals[i as usize];
            let d = dot(sub(*p, skin_points[i as usize]), n);
            if d < clearance {
                *p = add(*p, scale(n, clearance - d));
            }
        }
    }
}

/// Builds the true garment of `params` for a shaped body.
pub(crate) fn build(
    params: GarmentParams,
    shaped: &ShapedBody,
    body_faces: &[[u32; 3]],
    landmarks: &Landmarks,
    field: &SkinningField,
    skin: &PointGrid,
) -> Result<TrueGarment, String> {
    let g = params.garment_type;
    let normals = vertex_normals(&shaped.vertices, body_faces);
    let (cut_list, anchor) = cuts(&params, landmarks);
    let mut piece =
        cut_body(shaped, body_faces, &normals, &cut_list, anchor).ok_or("the cuts left no surface")?;
    let tube = params.hip_y.is_some();
    // Finer than the body where the budget allows; a hanging tube needs room of its own.
    let piece_budget = if tube { MAX_VERTICES / 2 } else { MAX_VERTICES };
    if piece.rest.len() * 4 <= piece_budget {
        piece = subdivide(&piece);
    }
    let canonical: Vec<[f32; 3]> = piece
        .rest
        .iter()
        .zip(&piece.normals)
        .map(|(&p, &n)| add(p, scale(n, offset_at(&params, p))))
        .collect();
    let mut mesh = Mesh::new(canonical, piece.faces.clone());
    let mut loops = label_loops(&mesh, &piece.rest, &cut_list)?;
    let mut depth: Vec<(u32, f32)> = Vec::new();
    let mut pivot = [0.0f32; 3];
    let mut swing_length = 0.0;
    if tube {
        let k = loops
            .iter()
            .position(|(n, _)| *n == CurveName::BottomCurve)
            .ok_or("no hip loop to hang the skirt from")?;
        let tube = hang_tube(&mut mesh, &loops[k].1, &shaped.vertices, &params, MAX_VERTICES);
        loops[k].1 = tube.hem;
        depth = tube.depth;
        pivot = tube.pivot;
        swing_length = tube.length;
    }
    let clearance = 0.5 * params.ease;
    push_outside(&mut mesh.vertices, skin, &normals, clearance);
    mesh.check_manifold().map_err(|e| e.to_string())?;
    let declared = g.curves();
    let mut curves = Vec::with_capacity(declared.len());
    for &name in declared {
        let mut found = loops.iter().filter(|(n, _)| *n == name);
        match (found.next(), found.next()) {
            (Some((_, lp)), None) => curves.push((name, lp.clone())),
            _ => {
                return Err(format!(
                    "boundary loops {:?} do not match the declared curves {:?}",
                    loops
                        .iter()
                        .map(|(n, l)| (n.as_str(), l.len()))
                        .collect::<Vec<_>>(),
                    declared.iter().map(|c| c.as_str()).collect::<Vec<_>>()
                ));
            }
        }
    }
    if loops.len() != declared.len() {
        return Err(format!(
            "{} boundary loops for {} curves",
            loops.len(),
            declared.len()
        ));
    }
    if mesh.vertices.len() > MAX_VERTICES {
        return Err(format!(
            "{} vertices, over the budget of {MAX_VERTICES}",
            mesh.vertices.len()
        ));
    }
    // Tube vertices lean towards the pelvis's weights with depth, so a skirt does not split between
    // the legs; body-piece vertices read the field where they are.
    let mut swing = vec![0.0f32; mesh.vertices.len()];
    let mut blend = vec![0.0f32; mesh.vertices.len()];
    for &(v, t) in &depth {
        swing[v as usize] = t.powf(1.5);
        blend[v as usize] = 0.3 + 0.4 * t;
    }
    let centre_weights = field.weights_at([pivot[0], pivot[1], pivot[2]]);
    let weights = mesh
        .vertices
        .iter()
        .zip(&blend)
        .map(|(&p, &b)| {
            let own = field.weights_at(p);
            if b == 0.0 {
                return own;
            }
            let mut w: [f32; NUM_JOINTS] =
                std::array::from_fn(|j| (1.0 - b) * own[j] + b * centre_weights[j]);
            let s: f32 = w.iter().sum();
            if s > 0.0 {
                w.iter_mut().for_each(|x| *x /= s);
            }
            w
        })
        .collect();
    Ok(TrueGarment {
        params,
        mesh,
        curves,
        weights,
        swing,
        swing_pivot: pivot,
        swing_length,
    })
}
