//! Presets: named trade-offs between time and accuracy, the sizes each stage uses under them, and each
//! stage's expected share of a run's time (measured) for overall progress.

use serde::{Deserialize, Serialize};

use super::curves::fit::FitOptions;
use super::surface::SurfaceOptions;
use super::surface::consistency::ConsistencyOptions;
use super::surface::igr::IgrOptions;
use crate::body::skinning;

/// Named trade-offs between time and accuracy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    Preview,
    #[default]
    Standard,
    High,
}

impl Preset {
    /// Cells on the long side of the skinning grid.
    pub fn skinning_resolution(self) -> usize {
        match self {
            Preset::Preview => 48,
            Preset::Standard => skinning::DEFAULT_RESOLUTION,
            Preset::High => 96,
        }
    }
    /// Keyframes the curve stages fit to.
    pub fn curve_keyframes(self) -> usize {
        match self {
            Preset::Preview => 10,
            Preset::Standard => 20,
            Preset::High => 40,
        }
    }
    pub fn curve_fit(self) -> FitOptions {
        let (rigid_steps, nonrigid_steps) = match self {
            Preset::Preview => (60, 80),
            Preset::Standard => (150, 200),
            Preset::High => (300, 400),
        };
        FitOptions {
            rigid_steps,
            nonrigid_steps,
            ..FitOptions::default()
        }
    }
    /// The implicit-surface and registration stages' sizes; `None` runs the curve stages alone.
    ///
    /// No preset runs them yet. At `surface_sizes(Standard)` on four synthetic captures (20 frames, 256 px,
    /// noise 0; CD in cm, surfaces vs curves) they won on three garments and lost on three: top 0.838 vs
    /// 0.963 and pants 0.788 vs 0.796 (rotate, seed 3), skirt 1.528 vs 1.556 but its top 1.147 vs 1.091
    /// (walk, seed 11), dress 1.459 vs 0.988 (rotate, seed 5); and a run took 95-192 s where the curve
    /// stages take 5-10 s. The pipeline keeps the curve stages until the surface stages win everywhere.
    pub fn surface(self) -> Option<SurfaceOptions> {
        None
    }

    /// The sizes the surface stages are meant to run at under this preset, once enabled.
    pub fn surface_sizes(self) -> SurfaceOptions {
        let (igr_steps, iterations, cells, final_cells, vertices) = match self {
            Preset::Preview => (150, 30, 48, 64, 6_000),
            Preset::Standard => (300, 60, 64, 96, 12_000),
            Preset::High => (600, 150, 96, 128, 24_000),
        };
        SurfaceOptions {
            igr: IgrOptions {
                steps: igr_steps,
                ..IgrOptions::default()
            },
            consistency: ConsistencyOptions {
                iterations,
                cells,
                ..ConsistencyOptions::default()
            },
            final_cells,
            registered_vertices: vertices,
            ..SurfaceOptions::default()
        }
    }

    /// Evaluate mask IoU on every k-th frame.
    pub fn report_stride(self) -> usize {
        match self {
            Preset::Preview => 10,
            Preset::Standard => 3,
            Preset::High => 1,
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "preview" => Ok(Preset::Preview),
            "standard" => Ok(Preset::Standard),
            "high" => Ok(Preset::High),
            _ => Err(format!(
                "unknown preset {s:?}; known presets: preview, standard, high"
            )),
        }
    }
}

/// Each stage's share of a run's wall time, per preset, measured with `recmv demo --preset P` (60 frames at
/// 512x512, 2 threads, the release build), as the mean of the rotate and walk motions' report.json stage
/// timings. Curve fitting dominates; a stage not listed weighs as little as the least listed one.
const STAGE_SHARES: [(&str, [f64; 3]); 5] = [
    // (stage, [preview, standard, high])
    ("templates", [0.098, 0.086, 0.092]),
    ("curves2d", [0.031, 0.049, 0.051]),
    ("curves", [0.848, 0.827, 0.814]),
    ("pose", [0.012, 0.010, 0.005]),
    ("report", [0.011, 0.028, 0.040]),
];

/// The expected share of `stage` under `preset`.
pub fn stage_weight(stage: &str, preset: Preset) -> f64 {
    let column = match preset {
        Preset::Preview => 0,
        Preset::Standard => 1,
        Preset::High => 2,
    };
    let least = STAGE_SHARES
        .iter()
        .map(|(_, w)| w[column])
        .fold(f64::INFINITY, f64::min);
    STAGE_SHARES
        .iter()
        .find(|(s, _)| *s == stage)
        .map_or(least, |(_, w)| w[column])
}
