//! Stage `register`: each curve-aligned template, densified, fitted onto its garment's implicit surface
//! by non-rigid ICP with its boundary held on the curves: the open mesh every frame poses.
//!
//! Only surface the views could have seen is a target (REC-MV's 12 views around the garment), so caps and
//! the folds between legs do not pull the mesh. A registered garment that explains its parsing masks worse
//! than its curve-aligned template did keeps the template: on a walking dress (seed 11, 30 frames) the
//! surface stages once took its mask IoU from 0.930 to 0.771.

use super::super::pipeline::{ReconError, keyframe_indices};
use super::super::runner::{Stage, StageCx, StageInfo};
use super::super::surface::visible::seen_from_around;
use super::curves::{Fitted, IOU_SLACK};
use super::pose::mean_mask_ious;
use super::surface::Surfaces;
use super::templates::Prepared;
use super::{decode_templates, encode_templates};
use crate::body::NUM_JOINTS;
use crate::garment::{Template, garment_weights};
use crate::geometry::Mesh;
use crate::geometry::nricp::{NricpOptions, Target, register};
use crate::geometry::subdivide::densify_to;

pub struct Register;

/// The garments' canonical meshes as every frame poses them, with their skinning weights.
pub struct Registered {
    pub templates: Vec<Template>,
    pub weights: Vec<Vec<[f32; NUM_JOINTS]>>,
}

impl StageInfo for Register {
    fn name(&self) -> &'static str {
        "register"
    }
}

/// Views around the garment that decide which of its surface is a target, as REC-MV's 12 (30 degrees).
const VIEWS: usize = 12;

impl Register {
    fn register_one(
        &self,
        template: &Template,
        surface: &Mesh,
        vertices: usize,
    ) -> Result<Template, ReconError> {
        let garment = template.garment_type;
        let fail = |message: String| ReconError::Surface { garment, message };
        let loops: Vec<Vec<u32>> = template.curves.iter().map(|(_, l)| l.clone()).collect();
        let dense = densify_to(&template.mesh, &loops, vertices).map_err(|e| fail(e.to_string()))?;
        let usable = seen_from_around(surface, VIEWS).map_err(|e| fail(e.to_string()))?;
        let mut target = Target::from_mesh(surface);
        target
            .usable
            .iter_mut()
            .zip(usable)
            .for_each(|(u, seen)| *u &= seen);
        let fixed: Vec<(u32, [f32; 3])> = dense
            .loops
            .iter()
            .flatten()
            .map(|&v| (v, dense.mesh.vertices[v as usize]))
            .collect();
        let fitted = register(&dense.mesh, &target, &fixed, &NricpOptions::default())
            .map_err(|e| fail(e.to_string()))?;
        Ok(Template {
            garment_type: garment,
            mesh: Mesh::new(fitted.vertices, dense.mesh.faces.clone()),
            curves: template
                .curves
                .iter()
                .zip(dense.loops)
                .map(|((name, _), l)| (*name, l))
                .collect(),
        })
    }
}

impl Stage for Register {
    type Input<'i> = (&'i Prepared, &'i Fitted, &'i Surfaces);
    type Output = Registered;
    const CHECKPOINT_VERSION: Option<u32> = Some(1);

    fn run(
        &self,
        cx: &StageCx,
        &(prepared, fitted, surfaces): &Self::Input<'_>,
    ) -> Result<Registered, ReconError> {
        let options = cx.run.options.surface();
        let (Some(options), false) = (options, surfaces.is_empty()) else {
            return Ok(Registered {
                templates: fitted.templates.clone(),
                weights: prepared.weights.clone(),
            });
        };
        let mut templates = Vec::with_capacity(fitted.templates.len());
        for (template, surface) in fitted.templates.iter().zip(&surfaces.meshes) {
            cx.check_cancel()?;
            templates.push(self.register_one(template, surface, options.registered_vertices)?);
            cx.progress(templates.len() as f64 / fitted.templates.len() as f64, &[]);
        }
        let registered = self.with_weights(prepared, templates);
        Ok(self.checked(cx, prepared, fitted, registered))
    }

    fn checkpoint_key(&self, cx: &StageCx, (prepared, _, surfaces): &Self::Input<'_>) -> serde_json::Value {
        serde_json::json!({
            "garments": prepared.garments,
            "preset": cx.run.options.preset,
            "sdfs": surfaces.sdfs,
        })
    }
    fn encode(&self, out: &Registered) -> Option<serde_json::Value> {
        encode_templates(&out.templates)
    }
    fn decode(
        &self,
        _: &StageCx,
        (prepared, _, _): &Self::Input<'_>,
        saved: serde_json::Value,
    ) -> Option<Result<Registered, ReconError>> {
        let templates = decode_templates(saved, &prepared.garments)?;
        Some(Ok(self.with_weights(prepared, templates)))
    }
}

impl Register {
    /// Each garment's registered mesh, or its curve-aligned template where that explained the keyframes'
    /// parsing masks better (by more than the rasterization's noise), with a warning.
    fn checked(
        &self,
        cx: &StageCx,
        prepared: &Prepared,
        fitted: &Fitted,
        registered: Registered,
    ) -> Registered {
        let frames = keyframe_indices(
            cx.run.capture.frames.len(),
            cx.run.options.preset.curve_keyframes(),
        );
        let (capture, body, shaped) = (cx.run.capture, cx.run.body, &prepared.shaped);
        let aligned = mean_mask_ious(
            capture,
            body,
            shaped,
            (&fitted.templates, &prepared.weights),
            &frames,
        );
        let surfaced = mean_mask_ious(
            capture,
            body,
            shaped,
            (&registered.templates, &registered.weights),
            &frames,
        );
        let mut templates = registered.templates;
        for (g, template) in templates.iter_mut().enumerate() {
            if surfaced[g] + IOU_SLACK < aligned[g] {
                cx.warn(format!(
                    "{}: the registered surface matched the parsing masks worse (IoU {:.3} vs {:.3}); keeping \
                     the curve-aligned template",
                    template.garment_type, surfaced[g], aligned[g]
                ));
                *template = fitted.templates[g].clone();
            }
        }
        self.with_weights(prepared, templates)
    }

    fn with_weights(&self, prepared: &Prepared, templates: Vec<Template>) -> Registered {
        let weights = templates
            .iter()
            .map(|t| garment_weights(t, &prepared.field, prepared.shaped.pelvis()))
            .collect();
        Registered { templates, weights }
    }
}
