//! Stage `curves`: 3D feature curves fitted to the keyframes' 2D curves (rigid, then non-rigid), the
//! templates aligned to them, and the job's mask check, which holds a curve where the template had it
//! when aligning to it explains the parsing masks worse.

use super::super::curves::Curve3d;
use super::super::curves::stage::{
    Aligned, CurveContext, CurveFit, CurveReport, align_templates, curves_from_templates, fit_curves,
    solve_warnings,
};
use super::super::pipeline::ReconError;
use super::super::runner::{Stage, StageCx, StageInfo};
use super::curves2d::Observed;
use super::pose::mean_mask_ious;
use super::templates::Prepared;
use super::{decode_templates, encode_templates};
use crate::garment::{GarmentType, Skin, Template};
use crate::geometry::laplacian::Solve;

pub struct Curves;

/// The garments' canonical meshes after alignment, with the curves they were aligned to.
pub struct Fitted {
    pub templates: Vec<Template>,
    /// Empty when no curves were observed (or the run is the template baseline).
    pub curves: Vec<Curve3d>,
    pub reports: Vec<CurveReport>,
    /// Per garment, how its alignment solve ended (`None`: it kept its template).
    pub solves: Vec<Option<Solve>>,
}

impl StageInfo for Curves {
    fn name(&self) -> &'static str {
        "curves"
    }
}

impl Stage for Curves {
    type Input<'i> = (&'i Prepared, &'i Observed);
    type Output = Fitted;
    const CHECKPOINT_VERSION: Option<u32> = Some(6);

    fn run(&self, cx: &StageCx, &(prepared, observed): &Self::Input<'_>) -> Result<Fitted, ReconError> {
        let unchanged = || Fitted {
            templates: prepared.templates.clone(),
            curves: Vec::new(),
            reports: Vec::new(),
            solves: Vec::new(),
        };
        if cx.run.options.template_only {
            return Ok(unchanged());
        }
        if observed.pieces == 0 {
            cx.warn(
                "no feature curves were found in the parsing maps; the garments keep their template outlines"
                    .into(),
            );
            return Ok(unchanged());
        }
        let (capture, body) = (cx.run.capture, cx.run.body);
        let skin = Skin::new(&prepared.shaped.vertices, &body.faces);
        let ctx = CurveContext {
            body,
            shaped: &prepared.shaped,
            field: &prepared.field,
            skin: &skin,
            camera: &capture.camera,
            image_size: capture.image_size,
            poses: capture.frames.iter().map(|f| (f.pose, f.trans)).collect(),
        };
        let mut fit = fit_curves(
            &ctx,
            &prepared.templates,
            &observed.frames,
            &cx.run.options.preset.curve_fit(),
            &|fraction, losses| cx.progress(fraction, losses),
            &|| cx.is_cancelled(),
        );
        cx.check_cancel()?;
        let check = MaskCheck {
            cx,
            prepared,
            skin: &skin,
            frames: &observed.keyframes,
        };
        select_curves(&check, &mut fit);
        for message in solve_warnings(&fit.templates, &fit.solves) {
            cx.warn(message);
        }
        Ok(Fitted {
            templates: fit.templates,
            curves: fit.curves,
            reports: fit.per_curve,
            solves: fit.solves,
        })
    }

    fn checkpoint_key(&self, cx: &StageCx, (prepared, _): &Self::Input<'_>) -> serde_json::Value {
        let o = cx.run.options;
        serde_json::json!({
            "garments": prepared.garments,
            "betas": cx.run.capture.body.betas,
            "preset": o.preset,
            "template_only": o.template_only,
        })
    }
    fn encode(&self, out: &Fitted) -> Option<serde_json::Value> {
        Some(serde_json::json!({
            "templates": encode_templates(&out.templates)?,
            "curves": serde_json::to_value(&out.curves).ok()?,
            "reports": serde_json::to_value(&out.reports).ok()?,
            "solves": serde_json::to_value(&out.solves).ok()?,
        }))
    }
    fn decode(
        &self,
        _: &StageCx,
        (prepared, _): &Self::Input<'_>,
        mut saved: serde_json::Value,
    ) -> Option<Result<Fitted, ReconError>> {
        let templates = decode_templates(saved.get_mut("templates")?.take(), &prepared.garments)?;
        let curves = serde_json::from_value(saved.get_mut("curves")?.take()).ok()?;
        let reports = serde_json::from_value(saved.get_mut("reports")?.take()).ok()?;
        let solves = serde_json::from_value(saved.get_mut("solves")?.take()).ok()?;
        Some(Ok(Fitted {
            templates,
            curves,
            reports,
            solves,
        }))
    }
}

/// Mask IoU of canonical garments skinned with the body, on a set of frames: the job's own measure of
/// whether a stage made a garment explain the parsing maps better.
struct MaskCheck<'a> {
    cx: &'a StageCx<'a>,
    prepared: &'a Prepared,
    skin: &'a Skin,
    frames: &'a [usize],
}

impl MaskCheck<'_> {
    /// Mean IoU per garment over the check's frames.
    fn ious(&self, templates: &[Template]) -> Vec<f64> {
        let (capture, body, p) = (self.cx.run.capture, self.cx.run.body, self.prepared);
        mean_mask_ious(capture, body, &p.shaped, (templates, &p.weights), self.frames)
    }
}

/// An IoU change smaller than this is noise of the rasterization, not evidence.
pub(super) const IOU_SLACK: f64 = 0.005;

/// The job's own check on the alignment: per garment, fitted curves are held where the template had
/// them, one at a time, while holding one explains the parsing masks better (a wrong 2D curve must
/// not make a garment worse, and one bad hem must not cost the good neckline); a garment that still
/// matches its masks worse than its template did keeps the template.
fn select_curves(check: &MaskCheck, fit: &mut CurveFit) {
    let templates = &check.prepared.templates;
    // The fit starts from these, in the same order, so curve i's template loop is originals[i].
    let originals = curves_from_templates(templates);
    // Loops with no curve among the handles stay exactly where the template has them.
    let fitted = |fit: &CurveFit, g: GarmentType, without: usize| -> Vec<Curve3d> {
        (0..fit.curves.len())
            .filter(|&i| fit.curves[i].garment == g && !fit.per_curve[i].held && i != without)
            .map(|i| fit.curves[i].clone())
            .collect()
    };
    let before = check.ious(templates);
    let mut iou = check.ious(&fit.templates);
    for (g, template) in templates.iter().enumerate() {
        let mine: Vec<usize> = (0..fit.curves.len())
            .filter(|&i| fit.curves[i].garment == template.garment_type)
            .collect();
        loop {
            let mut best: Option<(usize, f64, Aligned)> = None;
            for &i in mine.iter().filter(|&&i| !fit.per_curve[i].held) {
                let Aligned {
                    template: moved,
                    solve,
                } = align_templates(
                    std::slice::from_ref(template),
                    &fitted(fit, template.garment_type, i),
                    check.skin,
                    check.prepared.shaped.pelvis(),
                )
                .swap_remove(0);
                let mut trial = fit.templates.clone();
                trial[g] = moved;
                let v = check.ious(&trial)[g];
                if v > iou[g] + IOU_SLACK && best.as_ref().is_none_or(|b| v > b.1) {
                    let template = trial.swap_remove(g);
                    best = Some((i, v, Aligned { template, solve }));
                }
            }
            let Some((i, v, aligned)) = best else { break };
            check.cx.warn(format!(
                "{} {}: held at the template's outline (mask IoU {:.3} -> {v:.3} without it)",
                template.garment_type, fit.curves[i].name, iou[g]
            ));
            fit.curves[i] = originals[i].clone();
            fit.per_curve[i].held = true;
            fit.templates[g] = aligned.template;
            fit.solves[g] = aligned.solve;
            iou[g] = v;
        }
        if iou[g] + IOU_SLACK < before[g] {
            check.cx.warn(format!(
                "{}: the curve-aligned mesh matched the parsing masks worse (IoU {:.3} vs {:.3}); \
                 keeping the template",
                template.garment_type, iou[g], before[g]
            ));
            fit.templates[g] = template.clone();
            fit.solves[g] = None;
            for &i in &mine {
                fit.curves[i] = originals[i].clone();
                fit.per_curve[i].held = true;
            }
        }
    }
}
