//! The stage runner: every stage is a value with a name, typed input and output, a checkpoint codec with its
//! own version and a progress weight; the runner restores and saves checkpoints, times, reports and cancels.
//!
//! Overall progress is the weighted sum of the finished stages plus the running stage's fraction of its
//! weight, never decreasing; the weights are each stage's measured share of a run's time per preset.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::pipeline::{Preset, ReconError, ReconOptions};
use super::progress::{CancelToken, CheckpointStore, ProgressEvent, ProgressSink};
use super::report::StageTiming;
use crate::body::BodyModel;
use crate::capture::Capture;

/// What every stage may read: the run's inputs, never another stage's output.
pub struct RunContext<'a> {
    pub capture: &'a Capture,
    pub body: &'a BodyModel,
    pub options: &'a ReconOptions,
}

/// A stage's name and weight, all the runner needs to lay out overall progress before anything runs.
pub trait StageInfo {
    fn name(&self) -> &'static str;
    /// Expected share of the run's time under `preset` (any positive scale; the runner normalizes).
    fn weight(&self, preset: Preset) -> f64 {
        super::preset::stage_weight(self.name(), preset)
    }
}

/// One step of the pipeline.
pub trait Stage: StageInfo {
    type Input<'i>;
    type Output;
    /// The checkpoint layout's version: a checkpoint written by another version is recomputed.
    /// `None` for a stage that is cheaper to redo than to store.
    const CHECKPOINT_VERSION: Option<u32>;

    fn run(&self, cx: &StageCx, input: &Self::Input<'_>) -> Result<Self::Output, ReconError>;

    /// What a checkpoint must have been computed from to stand for this run's output.
    fn checkpoint_key(&self, _cx: &StageCx, _input: &Self::Input<'_>) -> serde_json::Value {
        serde_json::Value::Null
    }
    fn encode(&self, _output: &Self::Output) -> Option<serde_json::Value> {
        None
    }
    fn decode(
        &self,
        _cx: &StageCx,
        _input: &Self::Input<'_>,
        _saved: serde_json::Value,
    ) -> Option<Result<Self::Output, ReconError>> {
        None
    }
}

/// A running stage's view of the run: the inputs, its own progress, warnings and the cancel flag.
pub struct StageCx<'a> {
    pub run: &'a RunContext<'a>,
    name: &'static str,
    sink: &'a dyn ProgressSink,
    cancel: &'a CancelToken,
    /// Overall progress when the stage started, and its share.
    base: f64,
    share: f64,
    shown: std::sync::Mutex<f64>,
}

impl StageCx<'_> {
    /// Reports the stage's own fraction done (0..1) with named losses; overall progress never goes back.
    pub fn progress(&self, fraction: f64, losses: &[(String, f64)]) {
        let overall = self.overall(fraction);
        self.sink.report(ProgressEvent::Progress {
            stage: self.name.to_string(),
            fraction: fraction.clamp(0.0, 1.0),
            overall,
            losses: losses.to_vec(),
        });
    }

    fn overall(&self, fraction: f64) -> f64 {
        let f = if fraction.is_finite() {
            fraction.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let mut shown = self.shown.lock().unwrap_or_else(|p| p.into_inner());
        *shown = shown.max(self.base + self.share * f);
        *shown
    }

    pub fn warn(&self, message: String) {
        self.sink.report(ProgressEvent::Warning { message });
    }

    pub fn is_cancelled(&self) -> bool {
        self.cancel.is_cancelled()
    }

    pub fn check_cancel(&self) -> Result<(), ReconError> {
        if self.cancel.is_cancelled() {
            Err(ReconError::Cancelled)
        } else {
            Ok(())
        }
    }

    pub fn cancel_token(&self) -> &CancelToken {
        self.cancel
    }
}

/// A checkpoint as stored: which stage and layout wrote it, from what, and the stage's payload.
#[derive(Serialize, Deserialize)]
struct Envelope {
    stage: String,
    version: u32,
    key: serde_json::Value,
    payload: serde_json::Value,
}

/// Runs stages in the order of its plan.
pub struct Runner<'a> {
    cx: RunContext<'a>,
    sink: &'a dyn ProgressSink,
    cancel: &'a CancelToken,
    checkpoints: &'a dyn CheckpointStore,
    /// (name, normalized weight) per planned stage.
    plan: Vec<(&'static str, f64)>,
    done: f64,
    timings: Vec<StageTiming>,
}

impl<'a> Runner<'a> {
    pub fn new(
        cx: RunContext<'a>,
        plan: &[&dyn StageInfo],
        sink: &'a dyn ProgressSink,
        cancel: &'a CancelToken,
        checkpoints: &'a dyn CheckpointStore,
    ) -> Self {
        let preset = cx.options.preset;
        let total: f64 = plan.iter().map(|s| s.weight(preset).max(0.0)).sum();
        let plan = plan
            .iter()
            .map(|s| {
                let w = if total > 0.0 {
                    s.weight(preset).max(0.0) / total
                } else {
                    1.0 / plan.len() as f64
                };
                (s.name(), w)
            })
            .collect();
        Runner {
            cx,
            sink,
            cancel,
            checkpoints,
            plan,
            done: 0.0,
            timings: Vec::new(),
        }
    }

    pub fn context(&self) -> &RunContext<'a> {
        &self.cx
    }

    pub fn timings(&self) -> Vec<StageTiming> {
        self.timings.clone()
    }

    /// Runs one planned stage, or restores its output from a checkpoint of the same version and inputs.
    pub fn run<S: Stage>(&mut self, stage: &S, input: &S::Input<'_>) -> Result<S::Output, ReconError> {
        if self.cancel.is_cancelled() {
            return Err(ReconError::Cancelled);
        }
        let name = stage.name();
        // An unplanned stage still runs; it just moves no progress.
        let share = self.plan.iter().find(|p| p.0 == name).map_or(0.0, |p| p.1);
        let started = Instant::now();
        self.sink.report(ProgressEvent::StageStarted {
            stage: name.to_string(),
            overall: self.done,
        });
        let cx = StageCx {
            run: &self.cx,
            name,
            sink: self.sink,
            cancel: self.cancel,
            base: self.done,
            share,
            shown: std::sync::Mutex::new(self.done),
        };
        let output = match self.restore(stage, &cx, input) {
            Some(restored) => restored?,
            None => {
                let output = stage.run(&cx, input)?;
                self.save(stage, &cx, input, &output);
                output
            }
        };
        cx.check_cancel()?;
        self.done = (self.done + share).min(1.0);
        let seconds = started.elapsed().as_secs_f64();
        self.sink.report(ProgressEvent::StageFinished {
            stage: name.to_string(),
            seconds,
            overall: self.done,
        });
        self.timings.push(StageTiming {
            stage: name.to_string(),
            seconds,
        });
        Ok(output)
    }

    fn restore<S: Stage>(
        &self,
        stage: &S,
        cx: &StageCx,
        input: &S::Input<'_>,
    ) -> Option<Result<S::Output, ReconError>> {
        let version = S::CHECKPOINT_VERSION?;
        let bytes = self.checkpoints.load(stage.name())?;
        let envelope: Envelope = serde_json::from_slice(&bytes).ok()?;
        let current = envelope.stage == stage.name()
            && envelope.version == version
            && envelope.key == stage.checkpoint_key(cx, input);
        if !current {
            return None;
        }
        stage.decode(cx, input, envelope.payload)
    }

    fn save<S: Stage>(&self, stage: &S, cx: &StageCx, input: &S::Input<'_>, output: &S::Output) {
        let (Some(version), Some(payload)) = (S::CHECKPOINT_VERSION, stage.encode(output)) else {
            return;
        };
        let envelope = Envelope {
            stage: stage.name().to_string(),
            version,
            key: stage.checkpoint_key(cx, input),
            payload,
        };
        let saved = serde_json::to_vec(&envelope)
            .map_err(std::io::Error::other)
            .and_then(|bytes| self.checkpoints.save(stage.name(), &bytes));
        if let Err(e) = saved {
            cx.warn(format!("could not save the {} checkpoint: {e}", stage.name()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::capture::{BodyModelId, BodySpec, CaptureFormat, LabelScheme};
    use crate::recon::progress::{CollectProgress, MemoryCheckpoints};

    /// A stage that counts its runs, reports `fractions` and doubles its input.
    struct Doubler {
        name: &'static str,
        weight: f64,
        fractions: Vec<f64>,
        runs: std::sync::atomic::AtomicUsize,
    }

    impl Doubler {
        fn new(name: &'static str, weight: f64, fractions: &[f64]) -> Self {
            Doubler {
                name,
                weight,
                fractions: fractions.to_vec(),
                runs: Default::default(),
            }
        }
        fn runs(&self) -> usize {
            self.runs.load(std::sync::atomic::Ordering::SeqCst)
        }
    }

    impl StageInfo for Doubler {
        fn name(&self) -> &'static str {
            self.name
        }
        fn weight(&self, _: Preset) -> f64 {
            self.weight
        }
    }

    impl Stage for Doubler {
        type Input<'i> = u64;
        type Output = u64;
        const CHECKPOINT_VERSION: Option<u32> = Some(3);
        fn run(&self, cx: &StageCx, input: &u64) -> Result<u64, ReconError> {
            self.runs.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            for &f in &self.fractions {
                cx.progress(f, &[]);
            }
            Ok(input * 2)
        }
        fn checkpoint_key(&self, _: &StageCx, input: &u64) -> serde_json::Value {
            serde_json::json!(input)
        }
        fn encode(&self, output: &u64) -> Option<serde_json::Value> {
            Some(serde_json::json!(output))
        }
        fn decode(&self, _: &StageCx, _: &u64, saved: serde_json::Value) -> Option<Result<u64, ReconError>> {
            saved.as_u64().map(Ok)
        }
    }

    fn capture() -> Capture {
        Capture {
            fps: 30.0,
            image_size: [4, 4],
            camera: Camera::identity(4.0, 4.0, 2.0, 2.0),
            body: BodySpec {
                model: BodyModelId::OpenBodyV1,
                betas: [0.0; 10],
            },
            scheme: LabelScheme::Atr,
            garments: Vec::new(),
            frames: Vec::new(),
            format: CaptureFormat::Bundle,
        }
    }

    fn overall(events: &[ProgressEvent]) -> Vec<f64> {
        events
            .iter()
            .filter_map(|e| match e {
                ProgressEvent::StageStarted { overall, .. }
                | ProgressEvent::StageFinished { overall, .. }
                | ProgressEvent::Progress { overall, .. } => Some(*overall),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn overall_progress_is_the_weighted_sum_and_never_decreases() {
        let (capture, body) = (capture(), BodyModel::embedded().unwrap());
        let options = ReconOptions {
            garments: vec![],
            preset: Preset::Standard,
            template_only: false,
            sizes: None,
            dynamics_sizes: None,
        };
        // The second stage reports a fraction that goes back (a new phase starting from 0).
        let a = Doubler::new("a", 1.0, &[0.5]);
        let b = Doubler::new("b", 3.0, &[0.4, 0.2, 1.0]);
        let sink = CollectProgress::default();
        let (cancel, store) = (CancelToken::new(), MemoryCheckpoints::default());
        let cx = RunContext {
            capture: &capture,
            body: &body,
            options: &options,
        };
        let mut runner = Runner::new(cx, &[&a, &b], &sink, &cancel, &store);
        let x = runner.run(&a, &5).unwrap();
        assert_eq!(runner.run(&b, &x).unwrap(), 20);
        let got = overall(&sink.0.lock().unwrap());
        // a: start 0, half of 1/4, done 1/4; b: 1/4 + 0.4 * 3/4, held there, then 1.
        let want = [0.0, 0.125, 0.25, 0.25, 0.55, 0.55, 1.0, 1.0];
        assert_eq!(got.len(), want.len(), "{got:?}");
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
        let names: Vec<String> = runner.timings().into_iter().map(|t| t.stage).collect();
        assert_eq!(names, ["a", "b"]);
    }

    #[test]
    fn checkpoints_restore_only_their_own_version_and_inputs_and_cancel_stops_between_stages() {
        let (capture, body) = (capture(), BodyModel::embedded().unwrap());
        let options = ReconOptions {
            garments: vec![],
            preset: Preset::Preview,
            template_only: false,
            sizes: None,
            dynamics_sizes: None,
        };
        let a = Doubler::new("a", 1.0, &[]);
        let store = MemoryCheckpoints::default();
        let cancel = CancelToken::new();
        let run = |input: u64| {
            let cx = RunContext {
                capture: &capture,
                body: &body,
                options: &options,
            };
            Runner::new(cx, &[&a], &crate::recon::NoProgress, &cancel, &store).run(&a, &input)
        };
        assert_eq!(run(4).unwrap(), 8);
        assert_eq!(run(4).unwrap(), 8);
        assert_eq!(a.runs(), 1, "the second run restores the checkpoint");
        assert_eq!(run(5).unwrap(), 10);
        assert_eq!(a.runs(), 2, "other inputs recompute");
        // A checkpoint of another layout version is recomputed.
        let mut old: serde_json::Value = serde_json::from_slice(&store.load("a").unwrap()).unwrap();
        old["version"] = serde_json::json!(2);
        store.save("a", old.to_string().as_bytes()).unwrap();
        assert_eq!(run(5).unwrap(), 10);
        assert_eq!(a.runs(), 3);
        cancel.cancel();
        assert!(matches!(run(5), Err(ReconError::Cancelled)));
        assert_eq!(a.runs(), 3);
    }
}
