//! The pipeline's stages, one module each: a unit value implementing [`super::runner::Stage`] with its
//! typed input and output. `recon::run` lists them in order.

pub mod curves;
pub mod curves2d;
pub mod dynamics;
pub mod evaluate;
pub mod pose;
pub mod register;
pub mod surface;
pub mod templates;

/// A garment template as checkpoints keep it.
#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct SavedTemplate {
    garment_type: crate::garment::GarmentType,
    vertices: Vec<[f32; 3]>,
    faces: Vec<[u32; 3]>,
    curves: Vec<(crate::garment::CurveName, Vec<u32>)>,
}

impl SavedTemplate {
    pub(crate) fn of(t: &crate::garment::Template) -> Self {
        SavedTemplate {
            garment_type: t.garment_type,
            vertices: t.mesh.vertices.clone(),
            faces: t.mesh.faces.clone(),
            curves: t.curves.clone(),
        }
    }

    pub(crate) fn into_template(self) -> crate::garment::Template {
        crate::garment::Template {
            garment_type: self.garment_type,
            mesh: crate::geometry::Mesh::new(self.vertices, self.faces),
            curves: self.curves,
        }
    }
}

pub(crate) fn encode_templates(templates: &[crate::garment::Template]) -> Option<serde_json::Value> {
    let saved: Vec<SavedTemplate> = templates.iter().map(SavedTemplate::of).collect();
    serde_json::to_value(saved).ok()
}

/// The saved templates, when they are the `garments` in order.
pub(crate) fn decode_templates(
    value: serde_json::Value,
    garments: &[crate::garment::GarmentType],
) -> Option<Vec<crate::garment::Template>> {
    let saved: Vec<SavedTemplate> = serde_json::from_value(value).ok()?;
    let same = saved.len() == garments.len() && saved.iter().zip(garments).all(|(s, g)| s.garment_type == *g);
    same.then(|| saved.into_iter().map(SavedTemplate::into_template).collect())
}
