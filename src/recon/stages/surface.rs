//! Stage `surface`: per garment an SDF network, initialized by IGR to the curve-aligned template closed by
//! caps across its curve loops, refined by mask-guided consistency; its marching-cubes surface out.

use burn::prelude::Device;

use super::super::pipeline::ReconError;
use super::super::pipeline::keyframe_indices;
use super::super::runner::{Stage, StageCx, StageInfo};
use super::super::surface::consistency::{self, Anchors, ConsistencyError};
use super::super::surface::igr::{self, OrientedSamples};
use super::super::surface::net::{Normalization, Sdf, SdfWeights};
use super::super::surface::views::CaptureViews;
use super::super::surface::{SurfaceOptions, proxy};
use super::curves::Fitted;
use super::templates::Prepared;
use crate::garment::{CurveName, GarmentType, Template};
use crate::geometry::Mesh;
use crate::geometry::caps::cap_loops;

pub struct Surface;

/// A mesh as its checkpoint keeps it: vertices and faces.
type SavedMesh = (Vec<[f32; 3]>, Vec<[u32; 3]>);

/// Each garment's implicit surface and its marching-cubes mesh (canonical); both empty when the options
/// give no surface sizes (`recon::run` then skips this stage; a direct caller gets the empty value).
pub struct Surfaces {
    pub sdfs: Vec<SdfWeights>,
    pub meshes: Vec<Mesh>,
}

impl Surfaces {
    pub fn is_empty(&self) -> bool {
        self.sdfs.is_empty()
    }
}

impl StageInfo for Surface {
    fn name(&self) -> &'static str {
        "surface"
    }
}

/// Margin of the network's box around the capped template, as a fraction of its half-extent: room for
/// the surface to grow where the masks say the garment is wider.
const BOX_MARGIN: f32 = 0.25;

fn surface_error(garment: GarmentType, message: impl ToString) -> ReconError {
    ReconError::Surface {
        garment,
        message: message.to_string(),
    }
}

/// Samples across the cap of a bottom garment's waist: REC-MV's closed surface of a curve, which keeps the
/// top of pants or a skirt where the curve is though a top hides it from every mask.
fn waist_cap(template: &Template, count: usize) -> Vec<[f32; 3]> {
    let Some(waist) = template
        .curve(CurveName::UpperBottom)
        .filter(|_| template.garment_type.is_bottom())
    else {
        return Vec::new();
    };
    let Ok(capped) = cap_loops(&template.mesh, &[waist.to_vec()]) else {
        return Vec::new();
    };
    let cap = Mesh::new(
        capped.mesh.vertices,
        capped.mesh.faces[capped.first_cap_face..].to_vec(),
    );
    crate::metrics::sample_surface(&cap.vertices, &cap.faces, count, 17).unwrap_or_default()
}

/// What each garment's SDF must keep on its zero set while the masks move it: its curve loops (where the
/// curve stage put them) and its waist cap.
fn anchors(templates: &[Template]) -> Vec<Anchors> {
    templates
        .iter()
        .map(|t| Anchors {
            curves: t
                .curves
                .iter()
                .flat_map(|(_, l)| l.iter().map(|&v| t.mesh.vertices[v as usize]))
                .collect(),
            caps: waist_cap(t, 2000),
        })
        .collect()
}

/// The template closed by a cap across each of its curve loops, as oriented samples.
fn capped_samples(template: &Template, count: usize, seed: u64) -> Result<OrientedSamples, ReconError> {
    let loops: Vec<Vec<u32>> = template.curves.iter().map(|(_, l)| l.clone()).collect();
    let capped = cap_loops(&template.mesh, &loops).map_err(|e| surface_error(template.garment_type, e))?;
    OrientedSamples::of_mesh(&capped.mesh, count, seed).map_err(|e| surface_error(template.garment_type, e))
}

impl Surface {
    /// IGR of one garment; progress runs from `start` to `start + span` of the stage.
    fn initialize(
        &self,
        cx: &StageCx,
        template: &Template,
        options: &SurfaceOptions,
        device: &Device,
        (start, span): (f64, f64),
    ) -> Result<Sdf, ReconError> {
        let seed = template.garment_type as u64 + 1;
        let samples = capped_samples(template, options.template_samples, seed)?;
        let normalization = Normalization::around(&samples.points, BOX_MARGIN);
        let sdf = Sdf::new(options.sdf, normalization, seed, device);
        let steps = options.igr.steps.max(1) as f64;
        let (sdf, losses) = igr::fit(sdf, &samples, &options.igr, |step, losses| {
            if step % 10 == 9 {
                let name = template.garment_type.as_str();
                cx.progress(
                    start + span * (step + 1) as f64 / steps,
                    &[(format!("{name}_igr_surface"), losses.surface as f64)],
                );
            }
            !cx.is_cancelled()
        });
        cx.check_cancel()?;
        if !losses.surface.is_finite() {
            return Err(surface_error(template.garment_type, "the SDF fit diverged"));
        }
        Ok(sdf)
    }
}

impl Stage for Surface {
    type Input<'i> = (&'i Prepared, &'i Fitted);
    type Output = Surfaces;
    const CHECKPOINT_VERSION: Option<u32> = Some(1);

    fn run(&self, cx: &StageCx, &(prepared, fitted): &Self::Input<'_>) -> Result<Surfaces, ReconError> {
        let Some(options) = cx.run.options.surface() else {
            return Ok(Surfaces {
                sdfs: Vec::new(),
                meshes: Vec::new(),
            });
        };
        let device = Device::flex().autodiff();
        let garments = fitted.templates.len().max(1) as f64;
        let mut sdfs = Vec::with_capacity(fitted.templates.len());
        for (g, template) in fitted.templates.iter().enumerate() {
            let span = 0.4 / garments;
            sdfs.push(self.initialize(cx, template, &options, &device, (g as f64 * span, span))?);
        }
        let (capture, body) = (cx.run.capture, cx.run.body);
        let keyframes = keyframe_indices(capture.frames.len(), cx.run.options.preset.curve_keyframes());
        let views = CaptureViews::new(
            capture,
            body,
            &prepared.shaped,
            &keyframes,
            &fitted.templates,
            &prepared.weights,
            options.working_side,
        );
        let iterations = options.consistency.iterations.max(1) as f64;
        let names: Vec<&str> = fitted.templates.iter().map(|t| t.garment_type.as_str()).collect();
        consistency::optimize(
            &mut sdfs,
            &anchors(&fitted.templates),
            &views,
            &options.consistency,
            |it, losses| {
                let named: Vec<(String, f64)> = names
                    .iter()
                    .zip(losses)
                    .map(|(n, l)| (format!("{n}_mask"), *l))
                    .collect();
                cx.progress(0.4 + 0.5 * (it + 1) as f64 / iterations, &named);
                !cx.is_cancelled()
            },
        )
        .map_err(|e| match e {
            ConsistencyError::Cancelled => ReconError::Cancelled,
            other => ReconError::Surface {
                garment: fitted
                    .templates
                    .first()
                    .map_or(GarmentType::LongSleeveUpper, |t| t.garment_type),
                message: other.to_string(),
            },
        })?;
        let mut meshes = Vec::with_capacity(sdfs.len());
        for (sdf, template) in sdfs.iter().zip(&fitted.templates) {
            let surface = proxy::extract(sdf, options.final_cells)
                .map_err(|e| surface_error(template.garment_type, e))?;
            if surface.mesh.faces.is_empty() {
                return Err(surface_error(template.garment_type, "the SDF has no zero set"));
            }
            meshes.push(surface.mesh);
            cx.progress(0.9 + 0.1 * meshes.len() as f64 / garments, &[]);
        }
        Ok(Surfaces {
            sdfs: sdfs.iter().map(Sdf::weights).collect(),
            meshes,
        })
    }

    fn checkpoint_key(&self, cx: &StageCx, (prepared, fitted): &Self::Input<'_>) -> serde_json::Value {
        serde_json::json!({
            "garments": prepared.garments,
            "preset": cx.run.options.preset,
            "template_only": cx.run.options.template_only,
            "curves": fitted.curves,
        })
    }
    fn encode(&self, out: &Surfaces) -> Option<serde_json::Value> {
        let meshes: Vec<crate::render::MeshView> = out
            .meshes
            .iter()
            .map(|m| (m.vertices.as_slice(), m.faces.as_slice()))
            .collect();
        Some(serde_json::json!({ "sdfs": out.sdfs, "meshes": meshes }))
    }
    fn decode(
        &self,
        _: &StageCx,
        _: &Self::Input<'_>,
        mut saved: serde_json::Value,
    ) -> Option<Result<Surfaces, ReconError>> {
        let sdfs = serde_json::from_value(saved.get_mut("sdfs")?.take()).ok()?;
        let meshes: Vec<SavedMesh> = serde_json::from_value(saved.get_mut("meshes")?.take()).ok()?;
        Some(Ok(Surfaces {
            sdfs,
            meshes: meshes.into_iter().map(|(v, f)| Mesh::new(v, f)).collect(),
        }))
    }
}
