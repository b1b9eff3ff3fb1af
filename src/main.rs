//! The `recmv` command line: reconstruct or check a capture, make garment templates, synthesize and evaluate
//! captures, run the demo. A thin layer: every command calls the library.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};

mod cli;
use cli::progress::{Mode, StageProgress, Steps};

use recmv::body::BodyModel;
use recmv::capture::{self, Limits};
use recmv::check;
use recmv::garment::{GarmentType, make_template};
use recmv::recon::{self, CancelToken, DirCheckpoints, Preset, ReconOptions};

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
        /// Skip the curve stages and keep every template's outline (the baseline).
        #[arg(long)]
        no_curves: bool,
        /// Also put the posed body into result.glb, as its own animated node.
        #[arg(long)]
        include_body: bool,
        #[arg(long)]
        out: PathBuf,
    },
    /// Check a capture as the service does at upload: its summary, the body's agreement with the video per
    /// frame, and its problems; exits non-zero when the service would refuse it.
    Check {
        capture: PathBuf,
        /// Also write the contact sheet (frames, labels coloured, the posed body outlined) as PNG.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary and the check as one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Write a synthetic capture with ground truth (gt/ beside capture.json).
    Synth {
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        options: recmv::synth::SynthOptions,
    },
    /// Compare a result folder (meshes.zip) with ground truth (gt/): CD, CCV, accel, mask IoU.
    Eval {
        #[arg(long)]
        result: PathBuf,
        #[arg(long)]
        gt: PathBuf,
        /// The capture the result came from, for mask IoU (default: the folder holding gt/).
        #[arg(long)]
        capture: Option<PathBuf>,
        /// Evaluate CD and IoU on every k-th frame (CCV always uses all).
        #[arg(long, default_value_t = 1)]
        frame_stride: usize,
    },
    /// The main job on the embedded default: synthesize a capture, reconstruct it, evaluate it, print the
    /// table with timings, write the .glb.
    Demo {
        #[arg(long, default_value = "demo-out")]
        out: PathBuf,
        #[arg(long, default_value_t = 60)]
        frames: usize,
        #[arg(long, default_value = "rotate")]
        motion: recmv::synth::Motion,
        #[arg(long, default_value = "standard")]
        preset: Preset,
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

fn evaluate(
    result: &std::path::Path,
    gt: &std::path::Path,
    capture: Option<&std::path::Path>,
    frame_stride: usize,
    body: &BodyModel,
) -> Result<recmv::metrics::EvalReport, Box<dyn std::error::Error + Send + Sync>> {
    let capture_dir = capture
        .map(std::path::Path::to_path_buf)
        .or_else(|| gt.parent().map(|p| p.to_path_buf()));
    let cap = match capture_dir {
        Some(dir) if dir.join("capture.json").exists() => Some(capture::load(&dir, &Limits::default())?),
        _ => None,
    };
    let masks = match &cap {
        Some(c) => Some(recon::evaluate::CaptureMasks::new(c, body)?),
        None => None,
    };
    let options = recmv::metrics::EvalOptions {
        frame_stride,
        ..Default::default()
    };
    Ok(recmv::metrics::eval(
        result,
        gt,
        &options,
        masks.as_ref().map(|m| m as &dyn recmv::metrics::MaskSource),
    )?)
}

/// Synthesize, reconstruct, evaluate: the first thing a new user runs.
fn demo(out: &std::path::Path, frames: usize, motion: recmv::synth::Motion, preset: Preset) -> CliResult {
    let total = Instant::now();
    let body = BodyModel::embedded()?;
    let options = recmv::synth::SynthOptions {
        frames,
        motion,
        ..Default::default()
    };
    let capture_dir = out.join("capture");
    let result_dir = out.join("result");
    let t = Instant::now();
    let mode = Mode::detect();
    let synth = synthesize(&body, &options, mode)?;
    recmv::synth::write(&synth, &capture_dir)?;
    let synth_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let cap = capture::load(&capture_dir, &Limits::default())?;
    let load_s = t.elapsed().as_secs_f64();
    let recon_options = ReconOptions {
        garments: options.garments.clone(),
        preset,
        template_only: false,
        sizes: None,
        dynamics_sizes: None,
    };
    let t = Instant::now();
    let result = recon::run(
        &cap,
        &body,
        &recon_options,
        &StageProgress::new(mode),
        &CancelToken::new(),
        &recon::MemoryCheckpoints::default(),
    )?;
    let recon_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    recon::write_artifacts(&result, &result_dir)?;
    let export_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let report = evaluate(&result_dir, &capture_dir.join("gt"), Some(&capture_dir), 3, &body)?;
    report.write_json(&result_dir.join("eval.json"))?;
    let eval_s = t.elapsed().as_secs_f64();
    println!(
        "recmv demo: {} frames of {}x{}, {} ({:?}), method: {}",
        cap.frames.len(),
        cap.image_size[0],
        cap.image_size[1],
        options
            .garments
            .iter()
            .map(|g| g.as_str())
            .collect::<Vec<_>>()
            .join("+"),
        motion,
        result.report.method
    );
    print!("{}", report.to_table());
    println!(
        "timings (s): synth {synth_s:.2}, load {load_s:.2}, reconstruct {recon_s:.2}, export {export_s:.2}, eval {eval_s:.2}, total {:.2}",
        total.elapsed().as_secs_f64()
    );
    for s in &result.report.stages {
        println!("  stage {:<10} {:.2} s", s.stage, s.seconds);
    }
    println!("result: {}", result_dir.join("result.glb").display());
    Ok(())
}

type CliResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

/// `synth::generate` with a bar over the frames as they are rendered.
fn synthesize(
    body: &BodyModel,
    options: &recmv::synth::SynthOptions,
    mode: Mode,
) -> Result<recmv::synth::Synth, recmv::synth::SynthError> {
    let steps = Steps::new(mode, "synth", options.frames as u64);
    let synth = recmv::synth::generate_observed(body, options, &|| steps.inc())?;
    steps.finish();
    Ok(synth)
}

/// `recmv check`: the summary and the check's report, printed; an error when the service would refuse.
fn check_capture(
    path: &std::path::Path,
    out: Option<&std::path::Path>,
    json: bool,
    body: &BodyModel,
) -> CliResult {
    let cap = capture::load(path, &Limits::default())?;
    let summary = capture::summarize(&cap);
    let report = check::measure(&cap, body, &check::CheckOptions::default())?;
    if let Some(out) = out {
        let sheet = check::contact_sheet(&cap, body, &check::SheetOptions::default())?;
        check::save_png(&sheet, out)?;
    }
    if json {
        let value = serde_json::json!({ "summary": summary, "check": report, "refused": report.refused() });
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        print!("{}", check_text(&summary, &report));
    }
    if report.refused() {
        return Err(format!(
            "the service would refuse this capture ({} problem{})",
            report.problems.len(),
            if report.problems.len() == 1 { "" } else { "s" }
        )
        .into());
    }
    Ok(())
}

fn check_text(s: &capture::CaptureSummary, report: &check::CheckReport) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let names = |g: &[GarmentType]| g.iter().map(|g| g.as_str()).collect::<Vec<_>>().join(", ");
    let _ = writeln!(
        t,
        "capture: {}, {} frames of {}x{} at {} fps, {} labels, body {}",
        match s.format {
            capture::CaptureFormat::Bundle => "recmv bundle",
            capture::CaptureFormat::RecMv => "REC-MV layout",
        },
        s.frames,
        s.image_size[0],
        s.image_size[1],
        s.fps,
        s.scheme.as_str(),
        s.body_model
    );
    let _ = writeln!(t, "labels (share of the person):");
    for l in s.labels.iter().filter(|l| l.label != 0) {
        let _ = writeln!(
            t,
            "  {:>2} {:<16} {:>5.1}%  in {} frames",
            l.label,
            l.name,
            100.0 * l.person_fraction,
            l.frames
        );
    }
    let _ = writeln!(
        t,
        "garments named: {}",
        if s.garments.is_empty() {
            "none".into()
        } else {
            names(s.garments.as_slice())
        }
    );
    let _ = writeln!(t, "suggested garments:");
    for g in &s.suggested_garments {
        let _ = writeln!(t, "  {} ({})", g.garment, g.evidence);
    }
    match &report.body_agreement {
        None => {
            let _ = writeln!(t, "body agreement: not measured (the numbers are out of range)");
        }
        Some(a) => {
            let _ = writeln!(
                t,
                "body agreement: mean IoU {:.3}; {} of {} frames under {}",
                a.mean_iou,
                a.disagreeing_frames.len(),
                a.frames.len(),
                a.min_frame_iou
            );
            let _ = writeln!(t, "  frame    IoU  offset px");
            for f in &a.frames {
                let offset = f.offset_px.map_or("-".to_string(), |o| format!("{o:.1}"));
                let flag = if f.iou < a.min_frame_iou {
                    "  disagrees"
                } else {
                    ""
                };
                let _ = writeln!(t, "  {:>5}  {:.3}  {offset:>9}{flag}", f.frame, f.iou);
            }
            if let Some(d) = &a.diagnosis {
                let _ = writeln!(t, "diagnosis: {d}");
            }
        }
    }
    if report.problems.is_empty() {
        let _ = writeln!(t, "problems: none");
    } else {
        let _ = writeln!(t, "problems:");
        for p in &report.problems {
            let _ = writeln!(t, "  {p}");
        }
    }
    t
}

fn run(cli: Cli) -> CliResult {
    let body = || BodyModel::resolve(cli.body_model.as_deref());
    match cli.command {
        Command::Reconstruct {
            capture,
            garments,
            preset,
            no_curves,
            include_body,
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
            let options = ReconOptions {
                garments,
                preset,
                template_only: no_curves,
                sizes: None,
                dynamics_sizes: None,
            };
            let progress = StageProgress::new(Mode::detect());
            let checkpoints = DirCheckpoints(out.join(".checkpoints"));
            let result = recon::run(
                &cap,
                &body,
                &options,
                &progress,
                &CancelToken::new(),
                &checkpoints,
            )?;
            let artifacts =
                recon::write_artifacts_with(&result, &out, recon::ArtifactOptions { include_body })?;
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
        Command::Check { capture, out, json } => check_capture(&capture, out.as_deref(), json, &body()?),
        Command::Synth { out, options } => {
            let t0 = Instant::now();
            let synth = synthesize(&BodyModel::embedded()?, &options, Mode::detect())?;
            recmv::synth::write(&synth, &out)?;
            println!(
                "wrote {} frames of {}x{} ({}) to {} in {:.2} s",
                synth.capture.frames.len(),
                synth.capture.image_size[0],
                synth.capture.image_size[1],
                options
                    .garments
                    .iter()
                    .map(|g| g.as_str())
                    .collect::<Vec<_>>()
                    .join("+"),
                out.display(),
                t0.elapsed().as_secs_f64()
            );
            Ok(())
        }
        Command::Eval {
            result,
            gt,
            capture,
            frame_stride,
        } => {
            let report = evaluate(&result, &gt, capture.as_deref(), frame_stride, &body()?)?;
            report.write_json(&result.join("eval.json"))?;
            print!("{}", report.to_table());
            Ok(())
        }
        Command::Demo {
            out,
            frames,
            motion,
            preset,
        } => demo(&out, frames, motion, preset),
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
