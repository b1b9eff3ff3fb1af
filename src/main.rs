//! The `recmv` command line: reconstruct a capture, make garment templates, synthesize and evaluate captures,
//! run the demo. A thin layer: every command calls the library.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};

use recmv::body::BodyModel;
use recmv::capture::{self, Limits};
use recmv::garment::{GarmentType, make_template};
use recmv::recon::{self, CancelToken, DirCheckpoints, Preset, ProgressEvent, ReconOptions};

#[derive(Parser)]
#[command(
    name = "recmv",
    version,
    about = "Dynamic 3D garments with open boundaries from a monocular video"
)]
struct Cli {
    /// SMPL-layout body model (.npz); default: RECMV_BODY_MODEL, else the embedded open body.
    #[arg(long, global = true, env = "RECMV_BODY_MODEL")]
    body_model: Option<PathBuf>,
    /// Threads for this run (its own pool; 0 = all cores).
    #[arg(long, global = true, default_value_t = 0)]
    threads: usize,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reconstruct the garments of a capture (folder, .zip or .tar.gz; recmv bundle or REC-MV layout).
    Reconstruct {
        capture: PathBuf,
        /// Garment types, comma separated (default: the capture's list).
        #[arg(long, value_delimiter = ',')]
        garments: Vec<GarmentType>,
        #[arg(long, default_value = "standard")]
        preset: Preset,
        #[arg(long)]
        out: PathBuf,
    },
    /// Write the garment templates of a body model (OBJ plus curve loops) for every garment type.
    Templates {
        #[arg(long)]
        out: PathBuf,
        /// Shape coefficients, comma separated (default: the mean shape).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        betas: Vec<f32>,
    },
    /// Run the reconstruction service (HTTP API, durable queue, workers).
    Serve(Box<recmv::service::ServeConfig>),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if let Command::Serve(mut config) = cli.command {
        // The service gives each job its own pool; the global --threads pool is the command line's.
        config.body_model = cli.body_model;
        return match recmv::service::serve(*config) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let pool = match rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads)
        .thread_name(|i| format!("recmv-{i}"))
        .build()
    {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: cannot start {} threads: {e}", cli.threads);
            return ExitCode::FAILURE;
        }
    };
    match pool.install(|| run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

type CliResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

fn run(cli: Cli) -> CliResult {
    let body = || BodyModel::resolve(cli.body_model.as_deref());
    match cli.command {
        Command::Reconstruct {
            capture,
            garments,
            preset,
            out,
        } => {
            let t0 = Instant::now();
            let cap = capture::load(&capture, &Limits::default())?;
            eprintln!(
                "loaded {} frames of {}x{} in {:.2} s",
                cap.frames.len(),
                cap.image_size[0],
                cap.image_size[1],
                t0.elapsed().as_secs_f64()
            );
            let body = body()?;
            let options = ReconOptions { garments, preset };
            let progress = |e: ProgressEvent| match e {
                ProgressEvent::StageFinished { stage, seconds } => eprintln!("  {stage}: {seconds:.2} s"),
                ProgressEvent::Warning { message } => eprintln!("  warning: {message}"),
                _ => {}
            };
            let checkpoints = DirCheckpoints(out.join(".checkpoints"));
            let result = recon::run(
                &cap,
                &body,
                &options,
                &progress,
                &CancelToken::new(),
                &checkpoints,
            )?;
            let artifacts = recon::write_artifacts(&result, &out)?;
            for a in &artifacts {
                println!("{:>12} bytes  {}", a.bytes, a.path.display());
            }
            for g in &result.report.garments {
                println!(
                    "{}: mask IoU {:.3} over {} frames",
                    g.name,
                    g.mask_iou_mean,
                    g.mask_iou.len()
                );
            }
            Ok(())
        }
        Command::Templates { out, betas } => {
            let body = body()?;
            let shaped = body.shaped(&betas)?;
            for g in GarmentType::ALL {
                let t = make_template(&body, &shaped, g)?;
                t.save(&out)?;
                println!(
                    "{g}: {} vertices, {} faces, curves {}",
                    t.mesh.vertices.len(),
                    t.mesh.faces.len(),
                    t.curves
                        .iter()
                        .map(|(c, l)| format!("{c} ({})", l.len()))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
            Ok(())
        }
        Command::Serve(_) => Err("serve runs before the command-line pool starts".into()),
    }
}
