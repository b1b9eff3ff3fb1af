//! Canonical garment templates made from a shaped body's rest surface: the body offset outward by a
//! per-type ease, cut along each feature curve, and for dresses and skirts a free-hanging tube below the hips.
//!
//! Every cut is a continuous function of the rest position built from the body's joints, so templates
//! follow any body shape (the embedded body, SMPL, any betas). The boundary loops of a template are exactly
//! its type's feature curves, each an ordered closed loop of boundary vertices.

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::types::{CurveName, GarmentType};
use crate::body::{BodyModel, ShapedBody, joint_index};
use crate::geometry::clip::{VertexOrigin, clip_by_values, component_of_face};
use crate::geometry::mesh::{add, norm, normalize, scale, sub, vertex_normals};
use crate::geometry::{Mesh, MeshError};

/// A garment template in canonical space.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    pub garment_type: GarmentType,
    pub mesh: Mesh,
    /// Feature curves in the type's declared order, each a closed loop of boundary vertex indices.
    pub curves: Vec<(CurveName, Vec<u32>)>,
}

#[derive(Debug, thiserror::Error)]
pub enum TemplateError {
    #[error("{garment}: the cuts left no surface")]
    Empty { garment: GarmentType },
    #[error("{garment}: {source}")]
    Topology { garment: GarmentType, source: MeshError },
    #[error("{garment}: boundary loops {found:?} do not match the declared curves {declared:?}")]
    Curves {
        garment: GarmentType,
        found: Vec<String>,
        declared: Vec<String>,
    },
    #[error("{garment}: the body model lacks joint {joint}")]
    Joint {
        garment: GarmentType,
        joint: &'static str,
    },
    #[error("{file}: {message}")]
    File { file: String, message: String },
}

/// How one cut is labelled: a curve, or part of the coat's single opening loop.
#[derive(Clone, Copy)]
struct Cut {
    curve: CurveName,
}

/// The body landmarks every cut is made from (rest pose, metres, +y up, +x the subject's left).
struct Landmarks {
    j: [[f32; 3]; 24],
}

impl Landmarks {
    fn new(shaped: &ShapedBody) -> Self {
        Self {
            j: shaped.joints.map(|p| p.map(|x| x as f32)),
        }
    }
    fn joint(&self, name: &'static str) -> [f32; 3] {
        joint_index(name).map_or([0.0; 3], |i| self.j[i])
    }
}

/// Per-type shape choices: how far the cloth stands off the skin, and where hems end.
fn ease(g: GarmentType) -> f32 {
    match g {
        GarmentType::ShortSleeveUpper | GarmentType::NoSleeveUpper | GarmentType::Tube => 0.012,
        GarmentType::LongSleeveUpper => 0.015,
        GarmentType::Dress => 0.015,
        GarmentType::Skirt => 0.015,
        GarmentType::LongPants | GarmentType::ShortPants => 0.012,
        GarmentType::Coat => 0.03,
    }
}

/// A signed cut: positive keeps. Each is a plane or a plane bent away from parts it must not touch.
type CutFn = Box<dyn Fn([f32; 3]) -> f32 + Sync>;

fn plane(point: [f32; 3], keep_dir: [f32; 3]) -> CutFn {
    let n = normalize(keep_dir);
    Box::new(move |p| crate::geometry::mesh::dot(sub(p, point), n))
}

struct Design {
    cuts: Vec<(Cut, CutFn)>,
    /// A point the garment surely covers, to pick the right piece after cutting.
    anchor: [f32; 3],
    /// For dresses and skirts: the height where the body slice ends and the hanging tube starts,
    /// and the hem height of the tube.
    tube: Option<(f32, f32)>,
    /// For bottoms: the height about which the ease tapers to the waistband's, which lies on the skin; the
    /// taper ends at an upper garment's hem, so the band is under the top wherever one covers it.
    waistband: Option<f32>,
}

/// How far a waistband stands off the skin: less than any upper garment's ease, so that where a top
/// hangs over the waist the band is under it, as it is worn.
const WAISTBAND_EASE: f32 = 0.004;
/// Height over which a bottom's ease tapers from its own to the waistband's.
const WAISTBAND_TAPER: f32 = 0.03;

/// The ease at height `y`: a bottom's own below its waistband, the band's above, smooth between.
fn vertex_ease(ease: f32, waistband: Option<f32>, y: f32) -> f32 {
    let Some(band) = waistband else {
        return ease;
    };
    let t = ((y - band) / WAISTBAND_TAPER + 0.5).clamp(0.0, 1.0);
    let smooth = t * t * (3.0 - 2.0 * t);
    ease + (WAISTBAND_EASE - ease) * smooth
}

/// Where a bottom's waist sits on the body: three quarters of the way from the pelvis joint to spine1,
/// a little below the top of the hip bones that spine1 marks, where mid-rise trousers and skirts sit.
/// Under a top nothing shows the waist, so this is all that places it.
fn bottom_waist_y(pelvis: [f32; 3], spine1: [f32; 3]) -> f32 {
    pelvis[1] + 0.75 * (spine1[1] - pelvis[1])
}

fn design(g: GarmentType, l: &Landmarks) -> Design {
    let pelvis = l.joint("pelvis");
    let spine1 = l.joint("spine1");
    let spine3 = l.joint("spine3");
    let neck = l.joint("neck");
    let (ls, rs) = (l.joint("left_shoulder"), l.joint("right_shoulder"));
    let (le, re) = (l.joint("left_elbow"), l.joint("right_elbow"));
    let (lw, rw) = (l.joint("left_wrist"), l.joint("right_wrist"));
    let (lh, rh) = (l.joint("left_hip"), l.joint("right_hip"));
    let (lk, rk) = (l.joint("left_knee"), l.joint("right_knee"));
    let (la, ra) = (l.joint("left_ankle"), l.joint("right_ankle"));
    let lerp3 = crate::geometry::mesh::lerp;
    let chest = lerp3(spine3, neck, 0.2);

    // The neckline: a plane through the neck's base, lower in front, bent upward away from the neck so
    // the shoulders never reach it.
    let neck_cut = {
        let base_y = neck[1] + 0.012;
        let neck_z = neck[2];
        let half_width = 0.07;
        Box::new(move |p: [f32; 3]| {
            let cut_y = base_y - 0.35 * (p[2] - neck_z).max(0.0) + 1.5 * (p[0].abs() - half_width).max(0.0);
            cut_y - p[1]
        }) as CutFn
    };
    // An upper garment's hem; a bottom's waist is higher, under the top's hem when both are worn.
    let waist_y = pelvis[1] - 0.01;
    let hem = move |keep_up: bool| -> CutFn {
        Box::new(move |p: [f32; 3]| if keep_up { p[1] - waist_y } else { waist_y - p[1] })
    };
    let bottom_waist = bottom_waist_y(pelvis, spine1);
    let waist = move || -> CutFn { Box::new(move |p: [f32; 3]| bottom_waist - p[1]) };
    let cuff = |shoulder: [f32; 3], elbow: [f32; 3], wrist: [f32; 3], long: bool| -> CutFn {
        if long {
            let c = lerp3(elbow, wrist, 0.8);
            plane(c, sub(elbow, wrist))
        } else {
            let c = lerp3(shoulder, elbow, 0.45);
            plane(c, sub(shoulder, elbow))
        }
    };
    // Armholes: a plane across the arm's root, bent away below the chest so wide hips stay uncut.
    let armhole = |shoulder: [f32; 3], elbow: [f32; 3]| -> CutFn {
        let c = lerp3(shoulder, elbow, 0.08);
        let base = plane(c, sub(shoulder, elbow));
        let below = spine3[1] - 0.05;
        Box::new(move |p: [f32; 3]| base(p) + 3.0 * (below - p[1]).max(0.0))
    };
    // One leg's hem: the other leg never reaches the hem's height, so the half-space split is seamless.
    let pant = |hip: [f32; 3], knee: [f32; 3], ankle: [f32; 3], long: bool, left: bool| -> CutFn {
        let y = if long {
            ankle[1] + 0.06
        } else {
            lerp3(hip, knee, 0.55)[1]
        };
        Box::new(move |p: [f32; 3]| if (p[0] >= 0.0) == left { p[1] - y } else { 1.0 })
    };
    let c = |curve| Cut { curve };
    use CurveName::*;
    match g {
        GarmentType::ShortSleeveUpper | GarmentType::LongSleeveUpper | GarmentType::Coat => {
            let long = g != GarmentType::ShortSleeveUpper;
            let mut cuts = vec![
                (c(if g == GarmentType::Coat { Opening } else { Neck }), neck_cut),
                (c(LeftCuff), cuff(ls, le, lw, long)),
                (c(RightCuff), cuff(rs, re, rw, long)),
                (
                    c(if g == GarmentType::Coat {
                        Opening
                    } else {
                        UpperBottom
                    }),
                    hem(true),
                ),
            ];
            if g == GarmentType::Coat {
                // The open front: a strip down the front's centre line, joined to neck and hem.
                let front_z = spine3[2];
                let half_gap = 0.012;
                cuts.push((
                    c(Opening),
                    Box::new(move |p: [f32; 3]| (p[0].abs() - half_gap).max(front_z - p[2])) as CutFn,
                ));
            }
            Design {
                cuts,
                anchor: add(chest, [0.0, 0.0, -0.12]),
                tube: None,
                waistband: None,
            }
        }
        GarmentType::NoSleeveUpper => Design {
            cuts: vec![
                (c(Neck), neck_cut),
                (c(LeftCuff), armhole(ls, le)),
                (c(RightCuff), armhole(rs, re)),
                (c(BottomCurve), hem(true)),
            ],
            anchor: add(chest, [0.0, 0.0, -0.12]),
            tube: None,
            waistband: None,
        },
        GarmentType::Tube => {
            let top = spine3[1] - 0.01;
            Design {
                cuts: vec![
                    (c(Neck), Box::new(move |p: [f32; 3]| top - p[1])),
                    (c(BottomCurve), hem(true)),
                ],
                anchor: add(lerp3(pelvis, spine3, 0.5), [0.0, 0.0, -0.12]),
                tube: None,
                waistband: None,
            }
        }
        GarmentType::Dress => {
            let hip_y = waist_y - 0.06;
            Design {
                cuts: vec![
                    (c(Neck), neck_cut),
                    (c(LeftCuff), armhole(ls, le)),
                    (c(RightCuff), armhole(rs, re)),
                    (c(BottomCurve), Box::new(move |p: [f32; 3]| p[1] - hip_y)),
                ],
                anchor: add(chest, [0.0, 0.0, -0.12]),
                tube: Some((hip_y, lerp3(lk, la, 0.15)[1])),
                waistband: None,
            }
        }
        GarmentType::Skirt => {
            let hip_y = waist_y - 0.06;
            Design {
                cuts: vec![
                    (c(UpperBottom), waist()),
                    (c(BottomCurve), Box::new(move |p: [f32; 3]| p[1] - hip_y)),
                ],
                anchor: add(lerp3(pelvis, [0.0, hip_y, pelvis[2]], 0.5), [0.0, 0.0, -0.12]),
                tube: Some((hip_y, lerp3(lh, lk, 0.85)[1])),
                waistband: Some(waist_y - 0.5 * WAISTBAND_TAPER),
            }
        }
        GarmentType::LongPants | GarmentType::ShortPants => {
            let long = g == GarmentType::LongPants;
            Design {
                cuts: vec![
                    (c(UpperBottom), waist()),
                    (c(LeftPant), pant(lh, lk, la, long, true)),
                    (c(RightPant), pant(rh, rk, ra, long, false)),
                ],
                anchor: lerp3(lh, lk, 0.3),
                tube: None,
                waistband: Some(waist_y - 0.5 * WAISTBAND_TAPER),
            }
        }
    }
}

/// Makes the template of `garment` for a shaped body.
pub fn make_template(
    body: &BodyModel,
    shaped: &ShapedBody,
    garment: GarmentType,
) -> Result<Template, TemplateError> {
    for name in [
        "pelvis",
        "spine1",
        "spine3",
        "neck",
        "left_shoulder",
        "left_knee",
        "left_ankle",
    ] {
        if joint_index(name).is_none() {
            return Err(TemplateError::Joint { garment, joint: name });
        }
    }
    let landmarks = Landmarks::new(shaped);
    let d = design(garment, &landmarks);
    let rest = &shaped.vertices;
    let normals = vertex_normals(rest, &body.faces);
    let e = ease(garment);
    let offset: Vec<[f32; 3]> = rest
        .iter()
        .zip(&normals)
        .map(|(p, n)| add(*p, scale(*n, vertex_ease(e, d.waistband, p[1]))))
        .collect();

    // Which cut is the tightest at each vertex tells, later, which curve a boundary loop is.
    let eval = |p: [f32; 3]| -> (f32, usize) {
        d.cuts
            .iter()
            .enumerate()
            .map(|(i, (_, f))| (f(p), i))
            .fold((f32::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
    };
    let values: Vec<f32> = rest.iter().map(|p| eval(*p).0).collect();
    let body_mesh = Mesh::new(offset, body.faces.clone());
    let (clipped, origins) = clip_by_values(&body_mesh, &values);
    if clipped.faces.is_empty() {
        return Err(TemplateError::Empty { garment });
    }
    let rest_of = |o: &VertexOrigin| -> [f32; 3] {
        match *o {
            VertexOrigin::Original(i) => rest[i as usize],
            VertexOrigin::Edge { a, b, t } => {
                crate::geometry::mesh::lerp(rest[a as usize], rest[b as usize], t)
            }
        }
    };
    // Keep the piece around the anchor: cuts also leave the head, hands, legs or torso as pieces.
    let seed = clipped
        .faces
        .iter()
        .enumerate()
        .map(|(fi, f)| (fi, norm(sub(rest_of(&origins[f[0] as usize]), d.anchor))))
        .fold((0, f32::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
        .0;
    let keep = component_of_face(&clipped, seed);
    let mut mesh = Mesh::new(
        clipped.vertices.clone(),
        keep.iter().map(|&f| clipped.faces[f]).collect(),
    );
    let map = mesh.compact();
    let mut kept_origins = vec![VertexOrigin::Original(0); mesh.vertices.len()];
    for (old, new) in map.iter().enumerate() {
        if let Some(n) = new {
            kept_origins[*n as usize] = origins[old];
        }
    }
    let mut loop_label: HashMap<Vec<u32>, CurveName> = HashMap::new();
    let loops = mesh
        .boundary_loops()
        .map_err(|source| TemplateError::Topology { garment, source })?;
    for lp in &loops {
        let mut votes: HashMap<CurveName, usize> = HashMap::new();
        for &v in lp {
            let (_, cut) = eval(rest_of(&kept_origins[v as usize]));
            *votes.entry(d.cuts[cut].0.curve).or_insert(0) += 1;
        }
        let label = votes
            .into_iter()
            .max_by_key(|(c, n)| (*n, std::cmp::Reverse(*c)))
            .map(|(c, _)| c);
        if let Some(label) = label {
            loop_label.insert(lp.clone(), label);
        }
    }
    let mut curves: Vec<(CurveName, Vec<u32>)> = Vec::new();
    if let Some((hip_y, hem_y)) = d.tube {
        let hip_loop = loops
            .iter()
            .find(|l| loop_label.get(*l) == Some(&CurveName::BottomCurve))
            .cloned()
            .ok_or_else(|| TemplateError::Curves {
                garment,
                found: loops
                    .iter()
                    .filter_map(|l| loop_label.get(l))
                    .map(|c| c.to_string())
                    .collect(),
                declared: garment.curves().iter().map(|c| c.to_string()).collect(),
            })?;
        let bottom = hang_tube(&mut mesh, &hip_loop, rest, hip_y, hem_y, e, garment);
        loop_label.remove(&hip_loop);
        loop_label.insert(bottom, CurveName::BottomCurve);
    }
    push_outside_body(&mut mesh.vertices, rest, &normals, |p| {
        0.5 * vertex_ease(e, d.waistband, p[1])
    });
    for (lp, name) in loop_label {
        curves.push((name, lp));
    }
    let order = |c: &CurveName| garment.curves().iter().position(|x| x == c).unwrap_or(usize::MAX);
    curves.sort_by_key(|(c, _)| order(c));
    let template = Template {
        garment_type: garment,
        mesh,
        curves,
    };
    template.check()?;
    Ok(template)
}

/// Adds a tube hanging from `top_loop` down to `hem_y`: rings that enclose the legs (the support of the
/// body's cross-section plus ease), never narrower than the ring above, flaring slightly. Returns the
/// bottom ring, the new boundary.
fn hang_tube(
    mesh: &mut Mesh,
    top_loop: &[u32],
    body_rest: &[[f32; 3]],
    top_y: f32,
    hem_y: f32,
    ease: f32,
    garment: GarmentType,
) -> Vec<u32> {
    const RING_SPACING: f32 = 0.02;
    let n = top_loop.len();
    let top: Vec<[f32; 3]> = top_loop.iter().map(|&i| mesh.vertices[i as usize]).collect();
    let cx = top.iter().map(|p| p[0]).sum::<f32>() / n as f32;
    let cz = top.iter().map(|p| p[2]).sum::<f32>() / n as f32;
    let y0 = top.iter().map(|p| p[1]).sum::<f32>() / n as f32;
    let angle: Vec<f32> = top.iter().map(|p| (p[2] - cz).atan2(p[0] - cx)).collect();
    let mut radius: Vec<f32> = top
        .iter()
        .map(|p| ((p[0] - cx).powi(2) + (p[2] - cz).powi(2)).sqrt())
        .collect();
    let length = (y0 - hem_y).max(RING_SPACING);
    let rings = (length / RING_SPACING).ceil() as usize;
    let flare = if garment == GarmentType::Dress { 0.10 } else { 0.08 };
    let mut prev: Vec<u32> = top_loop.to_vec();
    for k in 1..=rings {
        let t = k as f32 / rings as f32;
        let y = y0 - t * length;
        // The body's support in each direction at this height: the legs, the buttocks, the belly.
        let slab: Vec<[f32; 2]> = body_rest
            .iter()
            .filter(|p| (p[1] - y).abs() < RING_SPACING && p[1] < top_y + 0.05)
            .map(|p| [p[0] - cx, p[2] - cz])
            .collect();
        let mut next_radius: Vec<f32> = angle
            .iter()
            .zip(&radius)
            .map(|(a, r)| {
                let dir = [a.cos(), a.sin()];
                let support = slab
                    .iter()
                    .map(|q| q[0] * dir[0] + q[1] * dir[1])
                    .fold(0.0f32, f32::max);
                r.max(support + ease) + flare * RING_SPACING / length * (0.5 + t)
            })
            .collect();
        // Smooth around the ring so it drapes instead of following every bump of the hips.
        for _ in 0..3 {
            let r = next_radius.clone();
            for i in 0..n {
                next_radius[i] = 0.25 * r[(i + n - 1) % n] + 0.5 * r[i] + 0.25 * r[(i + 1) % n];
            }
        }
        radius = next_radius;
        let ring: Vec<u32> = (0..n)
            .map(|i| {
                mesh.vertices.push([
                    cx + radius[i] * angle[i].cos(),
                    y,
                    cz + radius[i] * angle[i].sin(),
                ]);
                (mesh.vertices.len() - 1) as u32
            })
            .collect();
        for i in 0..n {
            let j = (i + 1) % n;
            mesh.faces.push([prev[i], ring[i], ring[j]]);
            mesh.faces.push([prev[i], ring[j], prev[j]]);
        }
        prev = ring;
    }
    // The slice's boundary loop runs with the surface on its left, and each quad above holds the loop's
    // edge in the opposite direction, so the tube continues the slice's (outward) orientation.
    // The bottom ring as a boundary loop in face order.
    let bottom: Vec<u32> = prev;
    let loops = mesh.boundary_loops().unwrap_or_default();
    loops
        .into_iter()
        .find(|l| l.iter().all(|v| bottom.contains(v)) && l.len() == bottom.len())
        .unwrap_or(bottom)
}

/// Where the offset surface folds into the body (inner thighs of heavy bodies, armpits), moves vertices
/// back out along the nearest body normal, so the cloth never starts inside the skin.
fn push_outside_body(
    points: &mut [[f32; 3]],
    body: &[[f32; 3]],
    normals: &[[f32; 3]],
    clearance: impl Fn([f32; 3]) -> f32,
) {
    Skin::with_normals(body, normals).push_out_by(points, clearance);
}

/// Posed garment vertices keep this far outside the posed skin (metres), the clearance the curve-aware
/// alignment keeps in canonical space. A dress walking (seed 5, noise 1, 60 frames, 512 px), where the
/// knees showed through the skinned dress and the dynamics stage's check dropped its motion: kept now,
/// CD 1.387 -> 1.252 cm, mask IoU 0.902 -> 0.943 (the truth's 0.945), posed hem 3.40 -> 2.87 cm.
pub const POSED_CLEARANCE: f32 = 0.004;

/// The subject's skin as cloth sees it: a garment vertex must stay outside it.
pub struct Skin {
    vertices: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    grid: crate::geometry::PointGrid,
}

impl Skin {
    /// The skin of a body mesh (canonical vertices of the shaped body and the model's faces).
    pub fn new(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Self {
        Self::with_normals(vertices, &vertex_normals(vertices, faces))
    }

    fn with_normals(vertices: &[[f32; 3]], normals: &[[f32; 3]]) -> Self {
        Self {
            vertices: vertices.to_vec(),
            normals: normals.to_vec(),
            grid: crate::geometry::PointGrid::new(vertices, None),
        }
    }

    /// Moves points closer than `clearance` (metres) to the skin, or inside it, out along the nearest
    /// skin vertex's normal; three rounds, since a move can bring a point nearer another part.
    pub fn push_out(&self, points: &mut [[f32; 3]], clearance: f32) {
        self.push_out_by(points, |_| clearance);
    }

    /// Every garment of one posed frame moved out of that frame's posed body (`body` with the model's
    /// `faces`) to `clearance`: skinning lets a knee or an elbow swing through cloth that hangs from
    /// elsewhere, and a garment drawn inside the skin shows the skin through it.
    pub fn push_garments_out(
        body: &[[f32; 3]],
        faces: &[[u32; 3]],
        garments: &mut [Vec<[f32; 3]>],
        clearance: f32,
    ) {
        let skin = Self::new(body, faces);
        for g in garments {
            skin.push_out(g, clearance);
        }
    }

    /// `push_out` with a clearance that depends on where the point is.
    pub fn push_out_by(&self, points: &mut [[f32; 3]], clearance: impl Fn([f32; 3]) -> f32) {
        // Points move independently, and one that a round leaves where it is stays there: its next
        // rounds are skipped, which is most of the cost when few points are inside.
        for p in points.iter_mut() {
            for _ in 0..3 {
                let Some((i, _)) = self.grid.nearest(*p) else {
                    return;
                };
                let n = self.normals[i as usize];
                let d = crate::geometry::mesh::dot(sub(*p, self.vertices[i as usize]), n);
                let c = clearance(*p);
                if d >= c {
                    break;
                }
                *p = add(*p, scale(n, c - d));
            }
        }
    }
}

impl Template {
    /// Checks the template's contract: an oriented manifold open mesh whose boundary loops are exactly its
    /// declared curves, each closed and ordered.
    pub fn check(&self) -> Result<(), TemplateError> {
        let garment = self.garment_type;
        self.mesh
            .check_manifold()
            .map_err(|source| TemplateError::Topology { garment, source })?;
        let loops = self
            .mesh
            .boundary_loops()
            .map_err(|source| TemplateError::Topology { garment, source })?;
        let declared: Vec<CurveName> = garment.curves().to_vec();
        let named: Vec<CurveName> = self.curves.iter().map(|(c, _)| *c).collect();
        let mismatch = || TemplateError::Curves {
            garment,
            found: named.iter().map(|c| c.to_string()).collect(),
            declared: declared.iter().map(|c| c.to_string()).collect(),
        };
        if named != declared || loops.len() != declared.len() {
            return Err(mismatch());
        }
        for (_, curve) in &self.curves {
            // Same cycle as one of the mesh's loops, up to its starting vertex.
            let matches = loops.iter().any(|l| {
                l.len() == curve.len()
                    && l.iter()
                        .position(|&v| v == curve[0])
                        .is_some_and(|s| (0..l.len()).all(|k| l[(s + k) % l.len()] == curve[k]))
            });
            if !matches {
                return Err(mismatch());
            }
        }
        Ok(())
    }

    pub fn curve(&self, name: CurveName) -> Option<&[u32]> {
        self.curves
            .iter()
            .find(|(c, _)| *c == name)
            .map(|(_, l)| l.as_slice())
    }

    /// Writes `<type>.obj` and `<type>.curves.json` into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), TemplateError> {
        let io = |file: &Path, e: std::io::Error| TemplateError::File {
            file: file.display().to_string(),
            message: e.to_string(),
        };
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let obj_path = dir.join(format!("{}.obj", self.garment_type));
        let mut obj = String::with_capacity(self.mesh.vertices.len() * 40);
        obj.push_str(&format!("# recmv garment template: {}\n", self.garment_type));
        for v in &self.mesh.vertices {
            obj.push_str(&format!("v {:.6} {:.6} {:.6}\n", v[0], v[1], v[2]));
        }
        for f in &self.mesh.faces {
            obj.push_str(&format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1));
        }
        std::fs::write(&obj_path, obj).map_err(|e| io(&obj_path, e))?;
        let json_path = dir.join(format!("{}.curves.json", self.garment_type));
        let file = CurvesFile {
            garment_type: self.garment_type,
            curves: self
                .curves
                .iter()
                .map(|(c, l)| CurveEntry {
                    name: *c,
                    vertices: l.clone(),
                })
                .collect(),
        };
        let text = serde_json::to_string_pretty(&file).map_err(|e| TemplateError::File {
            file: json_path.display().to_string(),
            message: e.to_string(),
        })?;
        std::fs::write(&json_path, text).map_err(|e| io(&json_path, e))
    }

    /// Reads a template written by `save`, and checks it.
    pub fn load(dir: &Path, garment: GarmentType) -> Result<Self, TemplateError> {
        let obj_path = dir.join(format!("{garment}.obj"));
        let json_path = dir.join(format!("{garment}.curves.json"));
        let err = |file: &Path, message: String| TemplateError::File {
            file: file.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(&obj_path).map_err(|e| err(&obj_path, e.to_string()))?;
        let mut vertices = Vec::new();
        let mut faces = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let mut parts = line.split_whitespace();
            match parts.next() {
                Some("v") => {
                    let c: Vec<f32> = parts.take(3).filter_map(|s| s.parse().ok()).collect();
                    if c.len() != 3 || c.iter().any(|x| !x.is_finite()) {
                        return Err(err(&obj_path, format!("line {}: bad vertex", n + 1)));
                    }
                    vertices.push([c[0], c[1], c[2]]);
                }
                Some("f") => {
                    let c: Vec<u32> = parts
                        .take(3)
                        .filter_map(|s| s.split('/').next().and_then(|i| i.parse::<u32>().ok()))
                        .collect();
                    if c.len() != 3 || c.contains(&0) {
                        return Err(err(&obj_path, format!("line {}: bad face", n + 1)));
                    }
                    faces.push([c[0] - 1, c[1] - 1, c[2] - 1]);
                }
                _ => {}
            }
        }
        let json = std::fs::read_to_string(&json_path).map_err(|e| err(&json_path, e.to_string()))?;
        let file: CurvesFile = serde_json::from_str(&json).map_err(|e| err(&json_path, e.to_string()))?;
        if file.garment_type != garment {
            return Err(err(
                &json_path,
                format!("garment_type is {}, expected {garment}", file.garment_type),
            ));
        }
        let t = Template {
            garment_type: garment,
            mesh: Mesh::new(vertices, faces),
            curves: file.curves.into_iter().map(|c| (c.name, c.vertices)).collect(),
        };
        t.mesh
            .validate_indices()
            .map_err(|e| err(&obj_path, e.to_string()))?;
        t.check()?;
        Ok(t)
    }
}

#[derive(Serialize, Deserialize)]
struct CurvesFile {
    garment_type: GarmentType,
    curves: Vec<CurveEntry>,
}

#[derive(Serialize, Deserialize)]
struct CurveEntry {
    name: CurveName,
    vertices: Vec<u32>,
}
