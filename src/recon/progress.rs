//! What a running pipeline tells the outside world (stage changes, progress with losses, warnings,
//! artifacts), how it is told to stop, and where finished stages keep their outputs for a re-run.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

/// One thing the pipeline reports while it runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ProgressEvent {
    /// `overall` is the run's progress (0..1): it never decreases from one event to the next.
    StageStarted {
        stage: String,
        overall: f64,
    },
    StageFinished {
        stage: String,
        seconds: f64,
        overall: f64,
    },
    /// `fraction` of the stage done (0..1), with named loss values when the stage optimizes something.
    Progress {
        stage: String,
        fraction: f64,
        overall: f64,
        losses: Vec<(String, f64)>,
    },
    Warning {
        message: String,
    },
    Artifact {
        name: String,
        bytes: u64,
    },
}

/// Receives progress events; called from the pipeline's own threads, so it must not block for long.
pub trait ProgressSink: Send + Sync {
    fn report(&self, event: ProgressEvent);
}

/// Discards everything.
pub struct NoProgress;
impl ProgressSink for NoProgress {
    fn report(&self, _: ProgressEvent) {}
}

/// Keeps every event, for tests and for the command line's summary.
#[derive(Default)]
pub struct CollectProgress(pub Mutex<Vec<ProgressEvent>>);
impl ProgressSink for CollectProgress {
    fn report(&self, event: ProgressEvent) {
        if let Ok(mut v) = self.0.lock() {
            v.push(event);
        }
    }
}

impl<F: Fn(ProgressEvent) + Send + Sync> ProgressSink for F {
    fn report(&self, event: ProgressEvent) {
        self(event)
    }
}

/// A shared flag the pipeline checks between steps of every loop; setting it stops the run promptly.
#[derive(Debug, Clone, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// Where finished stages keep their outputs, so a re-run (after a crash or a retry) resumes after the last
/// finished stage. Keys are stage names; values are opaque bytes the stage wrote.
pub trait CheckpointStore: Send + Sync {
    fn load(&self, stage: &str) -> Option<Vec<u8>>;
    fn save(&self, stage: &str, bytes: &[u8]) -> std::io::Result<()>;
}

/// Checkpoints that live as long as the value; for runs that need no resumption.
#[derive(Default)]
pub struct MemoryCheckpoints(Mutex<HashMap<String, Vec<u8>>>);
impl CheckpointStore for MemoryCheckpoints {
    fn load(&self, stage: &str) -> Option<Vec<u8>> {
        self.0.lock().ok()?.get(stage).cloned()
    }
    fn save(&self, stage: &str, bytes: &[u8]) -> std::io::Result<()> {
        if let Ok(mut m) = self.0.lock() {
            m.insert(stage.to_string(), bytes.to_vec());
        }
        Ok(())
    }
}

/// Checkpoints as files `<dir>/<stage>.ckpt`, written atomically (temp file, then rename).
pub struct DirCheckpoints(pub std::path::PathBuf);
impl CheckpointStore for DirCheckpoints {
    fn load(&self, stage: &str) -> Option<Vec<u8>> {
        std::fs::read(self.0.join(format!("{stage}.ckpt"))).ok()
    }
    fn save(&self, stage: &str, bytes: &[u8]) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.0)?;
        let tmp = self.0.join(format!("{stage}.ckpt.tmp"));
        std::fs::write(&tmp, bytes)?;
        std::fs::rename(tmp, self.0.join(format!("{stage}.ckpt")))
    }
}
