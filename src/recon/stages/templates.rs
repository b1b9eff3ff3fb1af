//! Stage `templates`: the subject's shaped body, the skinning field around it, and one template per
//! garment on that body, with the weights every later stage poses the garments with.

use super::super::pipeline::ReconError;
use super::super::runner::{Stage, StageCx, StageInfo};
use super::{decode_templates, encode_templates};
use crate::body::{NUM_JOINTS, ShapedBody, SkinningField, skinning};
use crate::garment::{GarmentType, Template, garment_weights, make_template};

pub struct Templates;

/// The subject and the garments' starting shapes.
pub struct Prepared {
    pub garments: Vec<GarmentType>,
    pub shaped: ShapedBody,
    pub field: SkinningField,
    pub templates: Vec<Template>,
    /// Per template vertex; alignment moves vertices, not what they hang from.
    pub weights: Vec<Vec<[f32; NUM_JOINTS]>>,
}

impl StageInfo for Templates {
    fn name(&self) -> &'static str {
        "templates"
    }
}

impl Templates {
    fn prepare(
        &self,
        cx: &StageCx,
        garments: &[GarmentType],
        shaped: ShapedBody,
        templates: Vec<Template>,
    ) -> Prepared {
        let field = SkinningField::build(
            &shaped.vertices,
            &cx.run.body.weights,
            cx.run.options.preset.skinning_resolution(),
            skinning::DEFAULT_MARGIN,
        );
        let weights = templates
            .iter()
            .map(|t| garment_weights(t, &field, shaped.pelvis()))
            .collect();
        Prepared {
            garments: garments.to_vec(),
            shaped,
            field,
            templates,
            weights,
        }
    }
}

impl Stage for Templates {
    type Input<'i> = Vec<GarmentType>;
    type Output = Prepared;
    const CHECKPOINT_VERSION: Option<u32> = Some(1);

    fn run(&self, cx: &StageCx, garments: &Vec<GarmentType>) -> Result<Prepared, ReconError> {
        let shaped = cx.run.body.shaped(&cx.run.capture.body.betas)?;
        let mut templates = Vec::new();
        for (i, &g) in garments.iter().enumerate() {
            templates.push(make_template(cx.run.body, &shaped, g)?);
            cx.progress((i + 1) as f64 / garments.len() as f64 * 0.5, &[]);
            cx.check_cancel()?;
        }
        Ok(self.prepare(cx, garments, shaped, templates))
    }

    fn checkpoint_key(&self, cx: &StageCx, garments: &Vec<GarmentType>) -> serde_json::Value {
        serde_json::json!({ "garments": garments, "betas": cx.run.capture.body.betas })
    }
    fn encode(&self, output: &Prepared) -> Option<serde_json::Value> {
        encode_templates(&output.templates)
    }
    fn decode(
        &self,
        cx: &StageCx,
        garments: &Vec<GarmentType>,
        saved: serde_json::Value,
    ) -> Option<Result<Prepared, ReconError>> {
        let templates = decode_templates(saved, garments)?;
        let shaped = cx.run.body.shaped(&cx.run.capture.body.betas);
        Some(
            shaped
                .map_err(ReconError::from)
                .map(|s| self.prepare(cx, garments, s, templates)),
        )
    }
}
