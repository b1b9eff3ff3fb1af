//! The queue's running side: workers claim jobs and run the pipeline on each job's own rayon pool off the
//! async runtime, persist and fan out its events, keep leases alive, and re-queue jobs whose worker died.
//!
//! Threading: N worker tasks on tokio each claim one job at a time, but only a job whose `threads` fit in
//! the free part of the machine's thread budget. The pipeline then runs on a std thread that owns a rayon
//! pool of exactly `threads`; its progress crosses to the async side through an unbounded channel (the
//! pipeline never blocks on it), where it is written to the event table and announced to SSE followers.
//!
//! The parts: `worker` (claims, the worker loop, ending an attempt), `execute` (the run thread), `lease`
//! (heartbeats and the reaper), `progress` (events and the shown progress), `cancel`, `retention`, `error`,
//! and `webhook` (the deliveries of the outbox that event writes fill).

mod cancel;
mod error;
mod execute;
mod lease;
pub mod metrics;
mod progress;
mod retention;
pub mod webhook;
mod worker;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{Notify, broadcast};

use crate::body::BodyModel;
use crate::capture::Limits;
use crate::recon::CancelToken;
use crate::store::{Blobs, JobStore, StoreError};

pub use crate::store::hex;
pub use error::RunError;
pub use execute::content_type;
pub use lease::backoff_ms;
use metrics::Histogram;

#[derive(Debug, Clone)]
pub struct JobsConfig {
    /// Worker tasks: the most jobs that run at once.
    pub workers: usize,
    /// Threads all running jobs may use together.
    pub total_threads: usize,
    pub heartbeat: Duration,
    /// A running job whose heartbeat is older than this is taken back by the reaper.
    pub lease_timeout: Duration,
    /// How often idle workers look for due jobs when nothing woke them.
    pub poll: Duration,
    /// Finished jobs and their artifacts are deleted this long after they finish; `None` keeps them.
    pub retention: Option<Duration>,
    /// Testing aid: the pipeline sleeps this long after every finished stage (0 in production).
    pub stage_delay: Duration,
    pub capture_limits: Limits,
    /// This process's lease owner name.
    pub owner: String,
}

/// What SSE followers are told: "look again", never the event itself, so the database stays the one
/// ordered source and a follower can never skip an event that was announced out of order.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    Events {
        job_id: String,
    },
    Deleted {
        job_id: String,
    },
    /// Any job may have new events: announcements from other hosts were lost while reconnecting.
    Resync,
}

#[derive(Debug, thiserror::Error)]
pub enum JobsError {
    #[error("store: {0}")]
    Store(#[from] StoreError),
}

/// The queue's running side, shared by the HTTP layer (wake, cancel, subscribe) and the workers.
pub struct Jobs {
    store: Arc<dyn JobStore>,
    files: Arc<Blobs>,
    body: Arc<BodyModel>,
    config: JobsConfig,
    notices: broadcast::Sender<Notice>,
    wake: Notify,
    claim_lock: tokio::sync::Mutex<()>,
    free_threads: Mutex<usize>,
    running: Mutex<HashMap<String, CancelToken>>,
    stage_seconds: Histogram,
}

impl Jobs {
    pub fn new(
        store: Arc<dyn JobStore>,
        files: Arc<Blobs>,
        body: Arc<BodyModel>,
        config: JobsConfig,
    ) -> Arc<Jobs> {
        let (notices, _) = broadcast::channel(4096);
        Arc::new(Jobs {
            store,
            files,
            body,
            free_threads: Mutex::new(config.total_threads),
            config,
            notices,
            wake: Notify::new(),
            claim_lock: tokio::sync::Mutex::new(()),
            running: Mutex::new(HashMap::new()),
            stage_seconds: Histogram::new(&[
                0.1, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0, 1800.0, 7200.0,
            ]),
        })
    }

    pub fn config(&self) -> &JobsConfig {
        &self.config
    }

    /// Starts the workers, the reaper and the retention sweep on the current tokio runtime.
    pub fn start(self: &Arc<Self>) {
        for i in 0..self.config.workers.max(1) {
            let me = self.clone();
            tokio::spawn(async move { me.worker_loop(i).await });
        }
        let me = self.clone();
        tokio::spawn(async move { me.reaper_loop().await });
        if self.config.retention.is_some() {
            let me = self.clone();
            tokio::spawn(async move { me.retention_loop().await });
        }
    }

    /// A job was enqueued: let an idle worker look now rather than at its next poll.
    pub fn wake(&self) {
        self.wake.notify_one();
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Notice> {
        self.notices.subscribe()
    }

    pub fn announce(&self, notice: Notice) {
        // No receivers is not an error: nobody follows this job.
        let _ = self.notices.send(notice);
    }

    pub fn free_threads(&self) -> usize {
        self.free_threads.lock().map(|f| *f).unwrap_or(0)
    }

    pub fn render_metrics(&self, out: &mut String) {
        self.stage_seconds.render(
            "recmv_stage_duration_seconds",
            "Wall time of finished pipeline stages.",
            out,
        );
    }
}
