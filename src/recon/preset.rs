//! Presets: named trade-offs between time and accuracy, the sizes each stage uses under them, and each
//! stage's expected share of a run's time (measured) for overall progress.

use serde::{Deserialize, Serialize};

use super::curves::fit::FitOptions;
use super::dynamics::DynamicsOptions;
use super::dynamics::photometric::PhotometricOptions;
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
    /// `recmv demo` (60 frames at 512x512, top and pants, 2 threads) took 92 s under standard and 521 s
    /// under high (the high run shared the machine with a build); its CD went from 1.100 (top) and 0.472
    /// (pants) cm under preview to 0.524 and 0.380 under standard and 0.326 and 0.439 under high.
    pub fn surface(self) -> Option<SurfaceOptions> {
        let (igr_steps, batch, iterations, cells, final_cells, vertices) = match self {
            Preset::Preview => return None,
            Preset::Standard => (150, 1024, 60, 64, 96, 12_000),
            Preset::High => (300, 2048, 150, 96, 128, 24_000),
        };
        Some(SurfaceOptions {
            igr: IgrOptions {
                steps: igr_steps,
                surface_batch: batch,
                space_batch: batch / 2,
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
        })
    }

    /// The dynamics stage's sizes (per-frame deformation and pose refinement); `None` poses the
    /// registered meshes by skinning alone.
    pub fn dynamics(self) -> Option<DynamicsOptions> {
        // Top and pants rotating at noise 1 (seed 3, 60 frames, 512 px), CD pants / top: 0.812 / 0.683 cm
        // at 100 iterations, 0.799 / 0.674 at 200, 0.747 / 0.661 at 300, accel 0.196-0.199 cm/frame²
        // throughout (truth 0.193); a walking dress (seed 3, noise 0): 1.047, 1.048, 1.034 cm.
        let iterations = match self {
            Preset::Preview => return None,
            Preset::Standard => 300,
            Preset::High => 300,
        };
        Some(DynamicsOptions {
            iterations,
            photometric: PhotometricOptions {
                weight: PHOTOMETRIC_WEIGHT,
                ..PhotometricOptions::default()
            },
            ..DynamicsOptions::default()
        })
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

/// Weight of the dynamics loop's photometric term under `standard` and `high`, chosen on a walking dress
/// (seed 3, noise 0, 60 frames, 512 px): CD 0.850 cm without it, 0.843 / 0.753 / 0.752 / 0.881 at
/// 10 / 100 / 300 / 1000. At 100 on the other tuning captures, CD without -> with: top and pants rotating
/// (seed 3) 0.283 / 0.327 -> 0.222 / 0.214 at noise 0 and 0.542 / 0.611 -> 0.554 / 0.628 at noise 1; top and
/// skirt walking (seed 5) 0.558 / 0.820 -> 0.456 / 0.873 and 0.840 / 1.056 -> 0.852 / 1.036. On the twelve
/// seed-7 captures of `scripts/fidelity-table.sh`, held out, 17 of 20 garments improved (top walking at
/// noise 0: 1.020 -> 0.762) and 3 got worse by at most 0.04 (dress walking at noise 1: 1.134 -> 1.172);
/// `recmv demo`'s dynamics stage took 85 s instead of 75.
const PHOTOMETRIC_WEIGHT: f32 = 100.0;

/// Each stage's share of a run's wall time, per preset, measured with `recmv demo --preset P` (60 frames at
/// 512x512, 2 threads, the release build) from report.json's stage timings: preview as the mean of the
/// rotate and walk motions before the surface stages existed, standard on rotate with 300 dynamics steps
/// and the outline term (158 s), high on rotate. Preview does not run the surface stages; a stage not listed weighs as little as the
/// least listed one.
const STAGE_SHARES: [(&str, [f64; 3]); 8] = [
    // (stage, [preview, standard, high])
    ("templates", [0.098, 0.0015, 0.0020]),
    ("curves2d", [0.031, 0.0007, 0.0009]),
    ("curves", [0.848, 0.021, 0.016]),
    ("surface", [0.011, 0.129, 0.870]),
    ("register", [0.011, 0.077, 0.109]),
    // High: against surface's share, 64 s of dynamics (150 iterations, 12k vertices) to 80 s of surface in
    // one demo run, scaled to its iterations and twice the vertices; not measured under high.
    ("dynamics", [0.011, 0.77, 0.50]),
    ("pose", [0.012, 0.0032, 0.0004]),
    ("report", [0.011, 0.0014, 0.0016]),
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
