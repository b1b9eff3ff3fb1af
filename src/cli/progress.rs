//! What the command line shows while a run goes: one indicatif bar per stage with its losses and ETA when
//! stderr is a terminal, plain log lines (a few per stage) when it is not, so CI logs stay readable.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use recmv::recon::{ProgressEvent, ProgressSink};

/// Bar positions per stage: fine enough for a smooth bar and a steady ETA.
const TICKS: u64 = 1000;
/// Without a terminal, a running stage logs its progress at most this often.
const LINE_EVERY: Duration = Duration::from_secs(5);

/// Bars or lines, chosen once from whether stderr is a terminal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Bars,
    Lines,
}

impl Mode {
    pub fn detect() -> Self {
        if std::io::stderr().is_terminal() {
            Mode::Bars
        } else {
            Mode::Lines
        }
    }
}

fn style(template: &str) -> ProgressStyle {
    // The templates are constants of this file; a bad one is a bug caught by the tests below.
    ProgressStyle::with_template(template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

const STAGE_TEMPLATE: &str = "{prefix:>10} [{bar:30}] {percent:>3}% {elapsed_precise} ETA {eta} {msg}";
const STEPS_TEMPLATE: &str = "{prefix:>10} [{bar:30}] {pos}/{len} {elapsed_precise} ETA {eta}";

/// The running stage as it is shown.
struct Running {
    stage: String,
    bar: Option<ProgressBar>,
    last_line: Instant,
}

/// A [`ProgressSink`] for the pipeline's events: a bar per stage, or log lines.
pub struct StageProgress {
    mode: Mode,
    running: Mutex<Option<Running>>,
}

impl StageProgress {
    pub fn new(mode: Mode) -> Self {
        Self {
            mode,
            running: Mutex::new(None),
        }
    }

    fn start(&self, running: &mut Option<Running>, stage: &str) {
        if let Some(r) = running.take()
            && let Some(bar) = r.bar
        {
            end(&bar, None);
        }
        let bar = match self.mode {
            Mode::Bars => {
                let bar = ProgressBar::with_draw_target(Some(TICKS), ProgressDrawTarget::stderr())
                    .with_style(style(STAGE_TEMPLATE))
                    .with_prefix(stage.to_string());
                bar.enable_steady_tick(Duration::from_millis(200));
                Some(bar)
            }
            Mode::Lines => {
                eprintln!("  {stage}: started");
                None
            }
        };
        *running = Some(Running {
            stage: stage.to_string(),
            bar,
            last_line: Instant::now(),
        });
    }
}

/// Leaves a bar drawn as it ends (finished with `message`, or abandoned where it stopped) and moves to
/// the next line: a bar keeps the cursor at the end of its own line, where the next output would follow.
fn end(bar: &ProgressBar, message: Option<String>) {
    match message {
        Some(m) => bar.finish_with_message(m),
        None => bar.abandon(),
    }
    eprintln!();
}

/// `name=value` pairs, values in four significant digits.
pub fn format_losses(losses: &[(String, f64)]) -> String {
    losses
        .iter()
        .map(|(name, v)| format!("{name}={v:.4e}"))
        .collect::<Vec<_>>()
        .join(" ")
}

impl ProgressSink for StageProgress {
    fn report(&self, event: ProgressEvent) {
        let Ok(mut running) = self.running.lock() else {
            return;
        };
        match event {
            ProgressEvent::StageStarted { stage, .. } => self.start(&mut running, &stage),
            ProgressEvent::Progress {
                stage,
                fraction,
                overall,
                losses,
            } => {
                if running.as_ref().is_none_or(|r| r.stage != stage) {
                    self.start(&mut running, &stage);
                }
                let Some(r) = running.as_mut() else {
                    return;
                };
                match &r.bar {
                    Some(bar) => {
                        bar.set_position((fraction.clamp(0.0, 1.0) * TICKS as f64) as u64);
                        bar.set_message(format_losses(&losses));
                    }
                    None if r.last_line.elapsed() >= LINE_EVERY => {
                        r.last_line = Instant::now();
                        let losses = format_losses(&losses);
                        eprintln!(
                            "  {stage}: {:.0}% (run {:.0}%){}{losses}",
                            100.0 * fraction,
                            100.0 * overall,
                            if losses.is_empty() { "" } else { " " }
                        );
                    }
                    None => {}
                }
            }
            ProgressEvent::StageFinished { stage, seconds, .. } => match running.take().and_then(|r| r.bar) {
                Some(bar) => {
                    bar.set_position(TICKS);
                    end(&bar, Some(format!("{seconds:.2} s")));
                }
                None => eprintln!("  {stage}: {seconds:.2} s"),
            },
            ProgressEvent::Warning { message } => match running.as_ref().and_then(|r| r.bar.as_ref()) {
                Some(bar) => bar.println(format!("  warning: {message}")),
                None => eprintln!("  warning: {message}"),
            },
            ProgressEvent::Artifact { .. } => {}
        }
    }
}

impl Drop for StageProgress {
    fn drop(&mut self) {
        // A run that failed mid-stage leaves its bar where it stopped rather than erasing it.
        if let Ok(mut running) = self.running.lock()
            && let Some(bar) = running.take().and_then(|r| r.bar)
        {
            end(&bar, None);
        }
    }
}

/// A counted step outside the pipeline (rendering synthetic frames): a bar, or one line when done.
pub struct Steps {
    name: String,
    bar: Option<ProgressBar>,
    started: Instant,
}

impl Steps {
    pub fn new(mode: Mode, name: &str, total: u64) -> Self {
        let bar = (mode == Mode::Bars).then(|| {
            ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr())
                .with_style(style(STEPS_TEMPLATE))
                .with_prefix(name.to_string())
        });
        Self {
            name: name.to_string(),
            bar,
            started: Instant::now(),
        }
    }

    /// One more step done; safe from any thread.
    pub fn inc(&self) {
        if let Some(bar) = &self.bar {
            bar.inc(1);
        }
    }

    pub fn finish(self) {
        let seconds = self.started.elapsed().as_secs_f64();
        match self.bar {
            Some(bar) => end(&bar, Some(format!("{seconds:.2} s"))),
            None => eprintln!("  {}: {seconds:.2} s", self.name),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_parse() {
        for t in [STAGE_TEMPLATE, STEPS_TEMPLATE] {
            assert!(ProgressStyle::with_template(t).is_ok(), "{t}");
        }
    }

    #[test]
    fn losses_read_as_name_value_pairs() {
        let losses = vec![("iou".to_string(), 0.25), ("eikonal".to_string(), 1.5e-3)];
        assert_eq!(format_losses(&losses), "iou=2.5000e-1 eikonal=1.5000e-3");
        assert_eq!(format_losses(&[]), "");
    }

    #[test]
    fn line_mode_follows_stages_without_a_terminal() {
        let p = StageProgress::new(Mode::Lines);
        p.report(ProgressEvent::StageStarted {
            stage: "curves".into(),
            overall: 0.0,
        });
        p.report(ProgressEvent::Progress {
            stage: "curves".into(),
            fraction: 0.5,
            overall: 0.2,
            losses: vec![],
        });
        assert_eq!(
            p.running.lock().unwrap().as_ref().map(|r| r.stage.as_str()),
            Some("curves")
        );
        p.report(ProgressEvent::StageFinished {
            stage: "curves".into(),
            seconds: 1.0,
            overall: 0.4,
        });
        assert!(p.running.lock().unwrap().is_none());
    }
}
