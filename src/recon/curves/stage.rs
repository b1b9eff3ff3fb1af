//! The curve stages of the pipeline: 3D curves from the templates, surface-aware visibility per keyframe,
//! rigid then non-rigid fitting to the 2D visible curves, and curve-aware Laplacian alignment of templates.

use rayon::prelude::*;
use serde::Serialize;

use super::fit::{CurveObservation, FitLosses, FitOptions, Keyframe, fit_nonrigid, fit_rigid, hangs_level};
use super::model::{CURVE_POINTS, Curve3d, resample_closed};
use crate::body::{BodyModel, ShapedBody, SkinningField, WeightSource};
use crate::camera::Camera;
use crate::garment::{CurveName, GarmentType, GarmentWeights, Hanging, Skin, Template, hang_top, hangs};
use crate::geometry::PointGrid;
use crate::geometry::laplacian::{HandleOptions, Solve, deform_with_handles};
use crate::render::{DepthSampling, MeshView, RasterOptions, point_visible_with, rasterize_world};

/// The 2D visible pieces of each feature curve in one frame: polylines in pixels.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FrameCurves {
    pub frame: usize,
    pub curves: Vec<(CurveName, Vec<Vec<[f32; 2]>>)>,
}

impl FrameCurves {
    pub fn get(&self, name: CurveName) -> Option<&[Vec<[f32; 2]>]> {
        self.curves
            .iter()
            .find(|(c, _)| *c == name)
            .map(|(_, p)| p.as_slice())
    }
}

/// A loss value with its name, as progress events carry them.
pub type NamedLoss = (String, f64);

/// Visibility tolerances (metres): a curve point may sit this far behind the body's or the garments'
/// nearest surface and still count as seen, since it lies on the garment's own boundary.
const BODY_TOLERANCE: f32 = 0.01;
const GARMENT_TOLERANCE: f32 = 0.015;
/// Target sampling along 2D polylines, pixels.
const TARGET_SPACING: f32 = 2.0;

/// What the curve stages produced, and how well the curves explain the images.
#[derive(Debug, Clone)]
pub struct CurveFit {
    pub curves: Vec<Curve3d>,
    pub templates: Vec<Template>,
    /// Per template: how the handle solve that aligned it went (None when no curve moved it).
    pub solves: Vec<Option<Solve>>,
    pub per_curve: Vec<CurveReport>,
}

/// One template aligned to its curves, and how the handle solve went (None when nothing moved it).
#[derive(Debug, Clone)]
pub struct Aligned {
    pub template: Template,
    pub solve: Option<Solve>,
}

/// The warnings for aligned garments whose handle solve stopped short of its tolerance: their loops
/// may not be where the curves are.
pub fn solve_warnings(templates: &[Template], solves: &[Option<Solve>]) -> Vec<String> {
    templates
        .iter()
        .zip(solves)
        .filter_map(|(t, s)| s.filter(|s| !s.converged).map(|s| (t, s)))
        .map(|(t, s)| {
            format!(
                "{}: the alignment's Laplacian solve did not converge in {} iterations \
                 (largest handle error {:.1} mm)",
                t.garment_type,
                s.iterations,
                s.max_handle_error * 1000.0
            )
        })
        .collect()
}

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct CurveReport {
    pub garment: GarmentType,
    pub curve: CurveName,
    pub keyframes_seen: usize,
    pub rigid: FitLosses,
    pub nonrigid: FitLosses,
    /// This curve stayed where the template had it: no keyframe observed it, or the job's mask check
    /// found that aligning the garment to it explained the parsing masks worse.
    #[serde(default)]
    pub held: bool,
}

/// Everything the curve stages need about the subject and the video.
pub struct CurveContext<'a> {
    pub body: &'a BodyModel,
    pub shaped: &'a ShapedBody,
    pub field: &'a SkinningField,
    /// The shaped body's skin, which aligned garments stay outside.
    pub skin: &'a Skin,
    pub camera: &'a Camera,
    pub image_size: [u32; 2],
    /// Per frame: SMPL pose and translation.
    pub poses: Vec<([f32; 72], [f32; 3])>,
}

/// Which 2D curve observes a garment's curve. The shared `upper_bottom` belongs to the upper garment when
/// there is one: under it, a bottom garment's waist is hidden.
pub fn observed_name(garment: GarmentType, curve: CurveName, outfit: &[GarmentType]) -> Option<CurveName> {
    let has_upper = outfit.iter().any(|g| !g.is_bottom());
    if curve == CurveName::UpperBottom && garment.is_bottom() && has_upper {
        None
    } else {
        Some(curve)
    }
}

/// Initial 3D curves: every template loop, resampled.
pub fn curves_from_templates(templates: &[Template]) -> Vec<Curve3d> {
    templates
        .iter()
        .flat_map(|t| {
            t.curves.iter().map(move |(name, lp)| {
                let pts: Vec<[f32; 3]> = lp.iter().map(|&v| t.mesh.vertices[v as usize]).collect();
                Curve3d::from_loop(t.garment_type, *name, &pts, CURVE_POINTS)
            })
        })
        .collect()
}

/// Densely sampled targets of one curve in one frame.
pub(crate) fn targets(polylines: &[Vec<[f32; 2]>]) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for line in polylines {
        for w in line.windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            let steps = (len / TARGET_SPACING).ceil().max(1.0) as usize;
            for s in 0..steps {
                let t = s as f32 / steps as f32;
                out.push([
                    (a[0] + (b[0] - a[0]) * t) as f64,
                    (a[1] + (b[1] - a[1]) * t) as f64,
                ]);
            }
        }
        if let Some(last) = line.last() {
            out.push([last[0] as f64, last[1] as f64]);
        }
    }
    out
}

/// Builds the keyframes' observations: targets per curve and the surface-aware visibility of every curve
/// point (in front of the posed body, and in front of the posed garments, each within its tolerance).
pub fn observe(
    ctx: &CurveContext,
    curves: &[Curve3d],
    templates: &[Template],
    frames: &[FrameCurves],
    outfit: &[GarmentType],
    hanging: &[Option<Hanging>],
) -> Vec<Keyframe> {
    let [w, h] = ctx.image_size;
    let (w, h) = (w as usize, h as usize);
    let source = |g: GarmentType| weight_source(ctx.field, outfit, hanging, g);
    let template_weights: Vec<Vec<[f32; 24]>> = templates
        .iter()
        .map(|t| {
            let s = source(t.garment_type);
            t.mesh.vertices.iter().map(|p| s.weights_at(*p)).collect()
        })
        .collect();
    frames
        .par_iter()
        .filter(|fc| fc.frame < ctx.poses.len())
        .map(|fc| {
            let (pose, trans) = ctx.poses[fc.frame];
            let (_, skinning, _) = ctx.body.joint_transforms(&ctx.shaped.joints, &pose, trans);
            let body_posed = skinning.apply_all(&ctx.shaped.vertices, &ctx.body.weights);
            let garments_posed: Vec<Vec<[f32; 3]>> = templates
                .iter()
                .zip(&template_weights)
                .map(|(t, wt)| skinning.apply_all(&t.mesh.vertices, wt))
                .collect();
            let opts = RasterOptions {
                parallel: false,
                ..Default::default()
            };
            let project = |p| ctx.camera.screen(p);
            let body_raster = rasterize_world(&[(&body_posed, &ctx.body.faces)], project, w, h, &opts).ok();
            let garment_meshes: Vec<MeshView> = garments_posed
                .iter()
                .zip(templates)
                .map(|(v, t)| (v.as_slice(), t.mesh.faces.as_slice()))
                .collect();
            let garment_raster = rasterize_world(&garment_meshes, project, w, h, &opts).ok();
            let observations = curves
                .iter()
                .map(|c| {
                    let name = observed_name(c.garment, c.name, outfit)?;
                    let polylines = fc.get(name)?;
                    let t = targets(polylines);
                    if t.is_empty() {
                        return None;
                    }
                    let weights = source(c.garment);
                    let visible = c
                        .points()
                        .iter()
                        .map(|p| {
                            let pf = p.map(|x| x as f32);
                            let s = ctx.camera.screen(skinning.apply(&weights.weights_at(pf), pf));
                            let seen = |r: &Option<crate::render::Raster>, tol: f32| {
                                r.as_ref()
                                    .is_some_and(|r| point_visible_with(r, s, tol, DepthSampling::Nearest))
                            };
                            seen(&body_raster, BODY_TOLERANCE) && seen(&garment_raster, GARMENT_TOLERANCE)
                        })
                        .collect();
                    Some(CurveObservation { targets: t, visible })
                })
                .collect();
            Keyframe {
                frame: fc.frame,
                skinning,
                observations,
            }
        })
        .collect()
}

/// Garment vertices keep this far from the skin after alignment (metres): cloth lies on the skin, and a
/// hem pulled tight onto a leg must not drag the tube above it into the leg.
pub const ALIGN_CLEARANCE: f32 = 0.004;

/// Half-height of the band of a skirt's or dress's vertices held in place at the top of its hanging
/// tube during alignment (metres).
pub const HANG_ANCHOR_BAND: f32 = 0.01;

/// Moves each template so its curve loops land on the curves (Laplacian handle deformation), then out
/// of the `skin`. A loop with no curve in `curves` moves with the rest of the mesh; a template with none
/// stays as it is. A skirt or dress stays where it rests on the hips (the subject's `pelvis` joint sets
/// the height, canonical).
pub fn align_templates(
    templates: &[Template],
    curves: &[Curve3d],
    skin: &Skin,
    pelvis: [f32; 3],
) -> Vec<Aligned> {
    templates
        .par_iter()
        .map(|t| {
            let mut handles = Vec::new();
            for (name, lp) in &t.curves {
                let Some(curve) = curves
                    .iter()
                    .find(|c| c.garment == t.garment_type && c.name == *name)
                else {
                    continue;
                };
                let pts: Vec<[f32; 3]> = lp.iter().map(|&v| t.mesh.vertices[v as usize]).collect();
                let m = pts.len();
                let seg: Vec<f64> = (0..m)
                    .map(|i| {
                        let (a, b) = (pts[i], pts[(i + 1) % m]);
                        (((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)) as f64)
                            .sqrt()
                    })
                    .collect();
                let total: f64 = seg.iter().sum::<f64>().max(1e-12);
                let mut fractions = Vec::with_capacity(m);
                let mut walked = 0.0;
                for s in &seg {
                    fractions.push(walked / total);
                    walked += s;
                }
                let (offset, direction) = loop_correspondence(curve, &pts, &fractions);
                for (k, &v) in lp.iter().enumerate() {
                    let target = curve.at_fraction(offset + direction * fractions[k]);
                    handles.push((v, target.map(|x| x as f32)));
                }
            }
            if handles.is_empty() {
                return Aligned {
                    template: t.clone(),
                    solve: None,
                };
            }
            if hangs(t.garment_type) {
                // Cloth above the tube lies on the body, so a longer or shorter hem stretches only the
                // hanging part; a free solve would slide the hips down the thighs.
                let top = hang_top(pelvis);
                let mut is_handle = vec![false; t.mesh.vertices.len()];
                for &(v, _) in &handles {
                    is_handle[v as usize] = true;
                }
                for (v, p) in t.mesh.vertices.iter().enumerate() {
                    if !is_handle[v] && (p[1] - top).abs() <= HANG_ANCHOR_BAND {
                        handles.push((v as u32, *p));
                    }
                }
            }
            let deformed = deform_with_handles(&t.mesh, &handles, &HandleOptions::default());
            let mut out = t.clone();
            out.mesh.vertices = deformed.vertices;
            skin.push_out(&mut out.mesh.vertices, ALIGN_CLEARANCE);
            Aligned {
                template: out,
                solve: Some(deformed.solve),
            }
        })
        .collect()
}

/// Where along `curve` a template loop's vertices (`pts`, at arc-length `fractions` from vertex 0) land:
/// the start offset and direction (+1 or -1) that move them least. The fits may turn a curve about its
/// axis or reverse it, and a loop pulled onto its curve from the wrong start twists the garment's tube.
fn loop_correspondence(curve: &Curve3d, pts: &[[f32; 3]], fractions: &[f64]) -> (f64, f64) {
    let k = (pts.len() * 4).clamp(16, 1024);
    let samples: Vec<[f64; 3]> = (0..k).map(|i| curve.at_fraction(i as f64 / k as f64)).collect();
    let mut best = (f64::INFINITY, 0.0, 1.0);
    for direction in [1.0f64, -1.0] {
        for start in 0..k {
            let mut cost = 0.0;
            for (p, f) in pts.iter().zip(fractions) {
                let i = (start as f64 + direction * f * k as f64)
                    .round()
                    .rem_euclid(k as f64) as usize
                    % k;
                let q = samples[i];
                cost += (0..3).map(|d| (q[d] - p[d] as f64).powi(2)).sum::<f64>();
                if cost >= best.0 {
                    break;
                }
            }
            if cost < best.0 {
                best = (cost, start as f64 / k as f64, direction);
            }
        }
    }
    (best.1, best.2)
}

/// The weights a garment's points are skinned with: the field, leaning towards the pelvis down a skirt's
/// or dress's hanging tube (garment::weights), as the pose stage skins the garment itself.
fn weight_source<'a>(
    field: &'a SkinningField,
    outfit: &[GarmentType],
    hanging: &[Option<Hanging>],
    garment: GarmentType,
) -> GarmentWeights<'a> {
    GarmentWeights {
        field,
        hanging: outfit
            .iter()
            .position(|&g| g == garment)
            .and_then(|i| hanging.get(i).copied().flatten()),
    }
}

/// Points to pull curves onto: the garment's vertices, edge midpoints and face centroids.
fn surface_samples(t: &Template) -> PointGrid {
    let v = &t.mesh.vertices;
    let mut pts = v.clone();
    for f in &t.mesh.faces {
        let [a, b, c] = f.map(|i| v[i as usize]);
        pts.push([
            (a[0] + b[0] + c[0]) / 3.0,
            (a[1] + b[1] + c[1]) / 3.0,
            (a[2] + b[2] + c[2]) / 3.0,
        ]);
        pts.push([(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0, (a[2] + b[2]) / 2.0]);
    }
    PointGrid::new(&pts, None)
}

/// Keeps a skirt's or dress's hem centred where its template has it across the floor plane (x, z): at
/// rest, hanging cloth falls plumb below the hips. The fits see only the posed hem, which swings in
/// motion and is poorly placed in depth by one view at a time; its length and outline they may change.
fn plumb_hem(curve: &mut Curve3d, initial: &Curve3d) {
    if !hangs_level(curve) {
        return;
    }
    let (now, then) = (curve.centroid(), initial.centroid());
    curve.center[0] += then[0] - now[0];
    curve.center[2] += then[2] - now[2];
}

/// Runs the rigid and non-rigid curve fits and the alignment. `progress(fraction, losses)` is called as
/// curves finish; `cancelled()` stops early (the caller turns that into a cancelled run).
pub fn fit_curves(
    ctx: &CurveContext,
    templates: &[Template],
    frames: &[FrameCurves],
    options: &FitOptions,
    progress: &dyn Fn(f64, &[NamedLoss]),
    cancelled: &dyn Fn() -> bool,
) -> CurveFit {
    let outfit: Vec<GarmentType> = templates.iter().map(|t| t.garment_type).collect();
    let pelvis = ctx.shaped.pelvis();
    let hanging: Vec<Option<Hanging>> = templates
        .iter()
        .map(|t| Hanging::of(t, ctx.field, pelvis))
        .collect();
    let source = |g: GarmentType| weight_source(ctx.field, &outfit, &hanging, g);
    let initial = curves_from_templates(templates);
    let mut curves = initial.clone();
    let total = (curves.len() * 2).max(1) as f64;
    let keyframes = observe(ctx, &curves, templates, frames, &outfit, &hanging);
    let mut rigid_losses = Vec::with_capacity(curves.len());
    for i in 0..curves.len() {
        let (rigid, losses) = fit_rigid(
            &curves[i],
            i,
            &keyframes,
            &source(curves[i].garment),
            ctx.camera,
            options,
            cancelled,
        );
        curves[i].apply_rigid(&rigid);
        plumb_hem(&mut curves[i], &initial[i]);
        rigid_losses.push(losses);
        progress(
            (i + 1) as f64 / total,
            &[(format!("{}_rigid_px", curves[i].name), losses.reprojection_px)],
        );
    }
    let aligned: Vec<Template> = align_templates(templates, &curves, ctx.skin, pelvis)
        .into_iter()
        .map(|a| a.template)
        .collect();
    let keyframes = observe(ctx, &curves, &aligned, frames, &outfit, &hanging);
    let surfaces: Vec<PointGrid> = aligned.iter().map(surface_samples).collect();
    let mut nonrigid_losses = Vec::with_capacity(curves.len());
    let n = curves.len();
    for i in 0..n {
        let g = outfit.iter().position(|&g| g == curves[i].garment).unwrap_or(0);
        let weights = source(curves[i].garment);
        let losses = fit_nonrigid(
            &mut curves[i],
            i,
            &keyframes,
            &weights,
            ctx.camera,
            &surfaces[g],
            options,
            cancelled,
        );
        plumb_hem(&mut curves[i], &initial[i]);
        nonrigid_losses.push(losses);
        progress(
            (n + i + 1) as f64 / total,
            &[(format!("{}_px", curves[i].name), losses.reprojection_px)],
        );
    }
    let mut per_curve: Vec<CurveReport> = curves
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let keyframes_seen = keyframes
                .iter()
                .filter(|k| {
                    k.observations[i]
                        .as_ref()
                        .is_some_and(|o| o.visible.iter().any(|v| *v))
                })
                .count();
            CurveReport {
                garment: c.garment,
                curve: c.name,
                keyframes_seen,
                rigid: rigid_losses[i],
                nonrigid: nonrigid_losses[i],
                // Nothing observed it (a waist under a shirt): it stays where the template has it.
                held: keyframes_seen == 0,
            }
        })
        .collect();
    for (curve, (report, initial)) in curves.iter_mut().zip(per_curve.iter().zip(&initial)) {
        if report.held {
            *curve = initial.clone();
        }
    }
    lift_hidden_waists(&mut curves, &mut per_curve);
    let observed: Vec<Curve3d> = curves
        .iter()
        .zip(&per_curve)
        .filter(|(_, r)| !r.held)
        .map(|(c, _)| c.clone())
        .collect();
    let (templates, solves) = align_templates(templates, &observed, ctx.skin, pelvis)
        .into_iter()
        .map(|a| (a.template, a.solve))
        .unzip();
    CurveFit {
        templates,
        solves,
        curves,
        per_curve,
    }
}

/// How far above the hem of the garment over it a waist that no view shows lies at least (canonical
/// metres): a top that covered its bottom by less would show the waistband as the person bends and
/// walks. The template's waist height is a body-proportion guess that can sit under a short top's hem.
pub const HIDDEN_WAIST_COVER: f64 = 0.05;

/// Raises each held bottom waist to [`HIDDEN_WAIST_COVER`] above the observed hem of the upper garment,
/// where the template put it lower; a raised waist is no longer held, so the alignment moves the
/// bottom's waist with it.
fn lift_hidden_waists(curves: &mut [Curve3d], reports: &mut [CurveReport]) {
    let hem = curves
        .iter()
        .zip(reports.iter())
        .filter(|(c, r)| c.name == CurveName::UpperBottom && !c.garment.is_bottom() && !r.held)
        .map(|(c, _)| c.centroid()[1])
        .reduce(f64::min);
    let Some(hem) = hem else { return };
    let hidden_waists = curves
        .iter_mut()
        .zip(reports.iter_mut())
        .filter(|(c, r)| c.name == CurveName::UpperBottom && c.garment.is_bottom() && r.held);
    for (curve, report) in hidden_waists {
        let lift = hem + HIDDEN_WAIST_COVER - curve.centroid()[1];
        if lift > 0.0 {
            curve.center[1] += lift;
            report.held = false;
        }
    }
}

/// One feature curve over the sequence: its loop canonical and in each frame's world coordinates.
#[derive(Debug, Clone)]
pub struct CurveTrack {
    pub garment: GarmentType,
    pub curve: CurveName,
    pub canonical: Vec<[f32; 3]>,
    pub frames: Vec<Vec<[f32; 3]>>,
}

/// The tracks of `curves`, read off the garment meshes: each curve's boundary loop in the aligned
/// `templates` and in the posed meshes (`posed[frame][template]`). What is written is where the meshes
/// end, however the pose stage skinned them (a hem hangs from the hips) and whether or not a curve was
/// held at its template. A curve whose garment or loop is missing has no track.
pub fn curve_tracks(
    curves: &[Curve3d],
    templates: &[Template],
    posed: &[Vec<Vec<[f32; 3]>>],
) -> Vec<CurveTrack> {
    curves
        .iter()
        .filter_map(|c| {
            let g = templates.iter().position(|t| t.garment_type == c.garment)?;
            let lp = templates[g]
                .curves
                .iter()
                .find(|(n, _)| *n == c.name)?
                .1
                .as_slice();
            let pick = |v: &[[f32; 3]]| lp.iter().filter_map(|&i| v.get(i as usize).copied()).collect();
            Some(CurveTrack {
                garment: c.garment,
                curve: c.name,
                canonical: pick(&templates[g].mesh.vertices),
                frames: posed.iter().filter_map(|f| f.get(g).map(|v| pick(v))).collect(),
            })
        })
        .collect()
}

/// Mean distance (metres) from each point of `a` to the closed polyline `b`, for error measures.
pub fn mean_distance_to_loop(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let f = |v: &[[f64; 3]]| v.iter().map(|p| p.map(|x| x as f32)).collect::<Vec<_>>();
    crate::metrics::curves::mean_distance_to_loop(&f(a), &f(b)).unwrap_or(f64::INFINITY)
}

/// A closed loop resampled to `n` points, as f64 (for error measures against true curves).
pub fn loop_points(points: &[[f32; 3]], n: usize) -> Vec<[f64; 3]> {
    resample_closed(points, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::garment::make_template;

    fn moved(c: &Curve3d, by: [f64; 3]) -> Curve3d {
        let mut out = c.clone();
        for k in 0..3 {
            out.center[k] += by[k];
        }
        out
    }

    /// The embedded body's long-sleeved top and long pants templates.
    fn top_and_pants() -> Vec<Template> {
        let body = BodyModel::embedded().unwrap();
        let shaped = body.shaped(&[]).unwrap();
        [GarmentType::LongSleeveUpper, GarmentType::LongPants]
            .iter()
            .map(|&g| make_template(&body, &shaped, g).unwrap())
            .collect()
    }

    /// A waist under a top sits at least the cover above the top's hem, and is left where it is when the
    /// template has it higher or when no hem was seen.
    #[test]
    fn a_hidden_waist_is_raised_above_the_hem_that_covers_it() {
        let templates = top_and_pants();
        let initial = curves_from_templates(&templates);
        let index = |g: GarmentType| {
            initial
                .iter()
                .position(|c| c.garment == g && c.name == CurveName::UpperBottom)
                .unwrap()
        };
        let (hem, waist) = (index(GarmentType::LongSleeveUpper), index(GarmentType::LongPants));
        let waist_y = initial[waist].centroid()[1];
        let reports = |hem_held| -> Vec<CurveReport> {
            (0..initial.len())
                .map(|i| CurveReport {
                    garment: initial[i].garment,
                    curve: initial[i].name,
                    keyframes_seen: 0,
                    rigid: FitLosses::default(),
                    nonrigid: FitLosses::default(),
                    held: i == waist || (i == hem && hem_held),
                })
                .collect()
        };
        for (hem_at, hem_held, want) in [
            (waist_y - 0.01, false, waist_y - 0.01 + HIDDEN_WAIST_COVER),
            (waist_y - 0.08, false, waist_y),
            (waist_y - 0.01, true, waist_y),
        ] {
            let mut curves = initial.clone();
            curves[hem] = moved(&initial[hem], [0.0, hem_at - initial[hem].centroid()[1], 0.0]);
            let mut per_curve = reports(hem_held);
            lift_hidden_waists(&mut curves, &mut per_curve);
            let got = curves[waist].centroid()[1];
            assert!(
                (got - want).abs() < 1e-9,
                "waist at {got}, want {want} (hem at {hem_at})"
            );
            assert_eq!(
                per_curve[waist].held,
                want == waist_y,
                "held only where it stayed"
            );
            let drift = [0, 2].map(|k| (curves[waist].centroid()[k] - initial[waist].centroid()[k]).abs());
            assert!(drift.iter().all(|d| *d < 1e-12), "the waist moves only up");
        }
    }

    #[test]
    fn only_a_solve_that_stopped_short_is_warned_about() {
        let templates = top_and_pants();
        let solve = |converged| Solve {
            iterations: 2000,
            converged,
            max_handle_error: 0.0042,
        };
        let warned = solve_warnings(&templates, &[Some(solve(true)), Some(solve(false))]);
        assert_eq!(warned.len(), 1, "{warned:?}");
        assert!(
            warned[0].starts_with("long_pants: ")
                && warned[0].contains("2000 iterations")
                && warned[0].contains("4.2 mm"),
            "{}",
            warned[0]
        );
        assert!(solve_warnings(&templates, &[None, Some(solve(true))]).is_empty());
    }

    #[test]
    fn a_longer_dress_stretches_below_the_hips_only() {
        let body = BodyModel::embedded().unwrap();
        let shaped = body.shaped(&[]).unwrap();
        let skin = Skin::new(&shaped.vertices, &body.faces);
        let pelvis = shaped.pelvis();
        let dress = make_template(&body, &shaped, GarmentType::Dress).unwrap();
        let curves: Vec<Curve3d> = curves_from_templates(std::slice::from_ref(&dress))
            .iter()
            .map(|c| {
                if c.name == CurveName::BottomCurve {
                    moved(c, [0.0, -0.08, 0.0])
                } else {
                    c.clone()
                }
            })
            .collect();
        let aligned = align_templates(std::slice::from_ref(&dress), &curves, &skin, pelvis).swap_remove(0);
        let solve = aligned.solve.unwrap();
        assert!(solve.converged, "{solve:?}");
        let aligned = aligned.template;
        let top = hang_top(pelvis);
        let hem_y = dress
            .mesh
            .vertices
            .iter()
            .map(|p| p[1])
            .fold(f32::INFINITY, f32::min);
        let shift = |v: usize| -> f32 {
            let (a, b) = (dress.mesh.vertices[v], aligned.mesh.vertices[v]);
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let mean_shift = |lo: f32, hi: f32| -> f32 {
            let vs: Vec<usize> = (0..dress.mesh.vertices.len())
                .filter(|&v| (lo..=hi).contains(&dress.mesh.vertices[v][1]))
                .collect();
            assert!(vs.len() > 10, "band {lo}..{hi} has {} vertices", vs.len());
            vs.iter().map(|&v| shift(v)).sum::<f32>() / vs.len() as f32
        };
        // The hem lands 8 cm lower; the hips, where the tube starts to hang, stay; halfway between them
        // the tube has stretched part of the way.
        let hem = &dress
            .curves
            .iter()
            .find(|(n, _)| *n == CurveName::BottomCurve)
            .unwrap()
            .1;
        let hem_shift = hem.iter().map(|&v| shift(v as usize)).sum::<f32>() / hem.len() as f32;
        assert!((hem_shift - 0.08).abs() < 0.005, "hem moved {hem_shift}");
        let hips = mean_shift(top - HANG_ANCHOR_BAND, top + HANG_ANCHOR_BAND);
        assert!(hips < 0.002, "hips moved {hips}");
        let mid = 0.5 * (top + hem_y);
        let halfway = mean_shift(mid - 0.02, mid + 0.02);
        assert!(halfway > 0.02 && halfway < 0.06, "halfway moved {halfway}");
        // Above the hips the bodice follows neither the hem nor the anchors' pull.
        let bodice = mean_shift(top + 0.1, top + 0.3);
        assert!(bodice < 0.005, "bodice moved {bodice}");
    }

    #[test]
    fn a_hanging_hem_stays_plumb_below_the_hips_and_other_curves_move_freely() {
        let body = BodyModel::embedded().unwrap();
        let shaped = body.shaped(&[]).unwrap();
        let templates: Vec<Template> = [GarmentType::Skirt, GarmentType::LongPants]
            .iter()
            .map(|&g| make_template(&body, &shaped, g).unwrap())
            .collect();
        let by = [0.03, -0.05, -0.06];
        for initial in curves_from_templates(&templates) {
            let mut fitted = moved(&initial, by);
            plumb_hem(&mut fitted, &initial);
            let (was, now) = (initial.centroid(), fitted.centroid());
            let expected = if initial.garment == GarmentType::Skirt && initial.name == CurveName::BottomCurve
            {
                [0.0, by[1], 0.0]
            } else {
                by
            };
            for k in 0..3 {
                assert!(
                    (now[k] - was[k] - expected[k]).abs() < 1e-9,
                    "{} {}: axis {k} moved {} not {}",
                    initial.garment,
                    initial.name,
                    now[k] - was[k],
                    expected[k]
                );
            }
        }
    }
}
