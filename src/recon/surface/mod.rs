//! Implicit garment surfaces (REC-MV stages 5-6): one SDF network per garment in canonical space, its
//! IGR initialization to the capped template, and the marching-cubes proxy the consistency losses move.

pub mod consistency;
pub mod igr;
pub mod net;
pub mod proxy;
pub mod views;
pub mod visible;

use consistency::ConsistencyOptions;
use igr::IgrOptions;
use net::SdfConfig;

/// Sizes and schedules of the surface stages (the presets pick them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceOptions {
    pub sdf: SdfConfig,
    pub igr: IgrOptions,
    /// Samples of the capped template the IGR batches are drawn from.
    pub template_samples: usize,
    pub consistency: ConsistencyOptions,
    /// Longer side of the images the masks are compared at (scaled down by an integer factor).
    pub working_side: usize,
    /// Marching-cubes cells along the garment box's side for the final surface.
    pub final_cells: usize,
    /// Vertices the registered template is densified to.
    pub registered_vertices: usize,
}

impl Default for SurfaceOptions {
    fn default() -> Self {
        Self {
            sdf: SdfConfig::default(),
            igr: IgrOptions::default(),
            template_samples: 50_000,
            consistency: ConsistencyOptions::default(),
            working_side: 256,
            final_cells: 96,
            registered_vertices: 12_000,
        }
    }
}
