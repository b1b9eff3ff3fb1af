//! The queue's workers: claim jobs, run the pipeline on each job's own rayon pool off the async runtime,
//! persist and fan out its events, keep the lease alive by heartbeat, and re-queue jobs whose worker died.
//!
//! Threading: N worker tasks on tokio each claim one job at a time, but only a job whose `threads` fit in
//! the free part of the machine's thread budget. The pipeline then runs on a std thread that owns a rayon
//! pool of exactly `threads`; its progress crosses to the async side through an unbounded channel (the
//! pipeline never blocks on it), where it is written to the event table and announced to SSE followers.

pub mod metrics;

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};
use tokio::sync::{Notify, broadcast, mpsc, oneshot};
use tracing::Instrument;

use crate::body::BodyModel;
use crate::capture::{self, CaptureError, Limits};
use crate::garment::GarmentType;
use crate::recon::{self, CancelToken, DirCheckpoints, Preset, ProgressEvent, ReconError, ReconOptions};
use crate::store::{ArtifactRecord, ArtifactStore, Finish, JobRecord, JobStore, StoreError, now_ms};

use metrics::{Histogram, label_value};

/// The baseline pipeline's stages, in order, for the overall progress of a job; an unknown stage still
/// counts as one more.
const STAGES: [&str; 3] = ["templates", "pose", "report"];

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

/// The queue's request to run a job, as stored in `job.request`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JobRequest {
    pub garments: Vec<GarmentType>,
    pub preset: Preset,
}

/// What the run thread hands back.
type RunResult = Result<Vec<ArtifactRecord>, RunError>;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("the capture cannot be loaded: {0}")]
    Capture(#[from] CaptureError),
    #[error("{0}")]
    Recon(#[from] ReconError),
    #[error("writing the artifacts: {0}")]
    Artifacts(#[from] recon::ArtifactError),
    #[error("reading an artifact: {0}")]
    Io(#[from] std::io::Error),
    #[error("starting the job's {threads} threads: {reason}")]
    Pool { threads: i64, reason: String },
    #[error("the job's request is unreadable: {0}")]
    Request(String),
    #[error("the pipeline thread stopped without an answer (it panicked)")]
    Panicked,
}

impl RunError {
    /// Errors that another attempt may not repeat: I/O, resources, crashes.
    pub fn is_retryable(&self) -> bool {
        match self {
            RunError::Capture(CaptureError::Io { .. }) => true,
            RunError::Capture(_) | RunError::Request(_) => false,
            RunError::Recon(_) => false,
            RunError::Artifacts(_) | RunError::Io(_) | RunError::Pool { .. } | RunError::Panicked => true,
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            RunError::Capture(_) => "job-capture-unreadable",
            RunError::Recon(ReconError::NoGarments) => "job-no-garments",
            RunError::Recon(ReconError::Outfit { .. }) => "job-outfit",
            RunError::Recon(ReconError::Body(_)) => "job-body-model",
            RunError::Recon(ReconError::Template(_)) => "job-template",
            RunError::Recon(ReconError::Cancelled) => "job-cancelled",
            RunError::Artifacts(_) | RunError::Io(_) => "job-artifacts",
            RunError::Pool { .. } | RunError::Panicked | RunError::Request(_) => "job-internal",
        }
    }

    /// The job's error as a problem object (RFC 9457 members).
    pub fn problem(&self) -> serde_json::Value {
        let status = if self.is_retryable() { 500 } else { 422 };
        serde_json::json!({
            "type": format!("/problems/{}", self.kind()),
            "title": "The job failed",
            "status": status,
            "detail": self.to_string(),
        })
    }
}

/// Retry delay after `attempt` failed: 1 s, 2 s, 4 s, ... capped at 5 minutes.
pub fn backoff_ms(attempt: i64) -> i64 {
    let exp = attempt.clamp(1, 20) - 1;
    (1000i64 << exp).min(300_000)
}

/// What SSE followers are told: "look again", never the event itself, so the database stays the one
/// ordered source and a follower can never skip an event that was announced out of order.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    Events { job_id: String },
    Deleted { job_id: String },
}

#[derive(Debug, thiserror::Error)]
pub enum JobsError {
    #[error("store: {0}")]
    Store(#[from] StoreError),
}

/// The queue's running side, shared by the HTTP layer (wake, cancel, subscribe) and the workers.
pub struct Jobs {
    store: Arc<dyn JobStore>,
    files: Arc<dyn ArtifactStore>,
    body: Arc<BodyModel>,
    config: JobsConfig,
    notices: broadcast::Sender<Notice>,
    wake: Notify,
    /// Serializes claims so the free-thread count a claim was made under is still true when it is taken.
    claim_lock: tokio::sync::Mutex<()>,
    free_threads: Mutex<usize>,
    running: Mutex<HashMap<String, CancelToken>>,
    stage_seconds: Histogram,
}

struct BudgetPermit<'a> {
    jobs: &'a Jobs,
    threads: usize,
}

impl Drop for BudgetPermit<'_> {
    fn drop(&mut self) {
        if let Ok(mut free) = self.jobs.free_threads.lock() {
            *free += self.threads;
        }
        self.jobs.wake.notify_one();
    }
}

impl Jobs {
    pub fn new(
        store: Arc<dyn JobStore>,
        files: Arc<dyn ArtifactStore>,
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

    /// Stops the job's pipeline if it runs in this process; `true` when it did.
    pub fn cancel_local(&self, job_id: &str) -> bool {
        match self.running.lock().ok().and_then(|m| m.get(job_id).cloned()) {
            Some(token) => {
                token.cancel();
                true
            }
            None => false,
        }
    }

    pub fn running_jobs(&self) -> usize {
        self.running.lock().map(|m| m.len()).unwrap_or(0)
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

    async fn worker_loop(self: Arc<Self>, index: usize) {
        tracing::info!(worker = index, "worker started");
        loop {
            match self.try_claim().await {
                Ok(Some((job, permit))) => {
                    let span =
                        tracing::info_span!("job", id = %job.id, attempt = job.attempt, worker = index);
                    self.run_job(job).instrument(span).await;
                    drop(permit);
                }
                Ok(None) => {
                    tokio::select! {
                        _ = self.wake.notified() => {}
                        _ = tokio::time::sleep(self.config.poll) => {}
                    }
                }
                Err(e) => {
                    tracing::error!(worker = index, error = %e, "claiming a job failed");
                    tokio::time::sleep(self.config.poll).await;
                }
            }
        }
    }

    async fn try_claim(&self) -> Result<Option<(JobRecord, BudgetPermit<'_>)>, JobsError> {
        let _guard = self.claim_lock.lock().await;
        let free = self.free_threads();
        if free == 0 {
            return Ok(None);
        }
        let Some(job) = self
            .store
            .claim(&self.config.owner, free as i64, now_ms())
            .await?
        else {
            return Ok(None);
        };
        let threads = (job.threads.max(1) as usize).min(free);
        if let Ok(mut f) = self.free_threads.lock() {
            *f -= threads;
        }
        Ok(Some((job, BudgetPermit { jobs: self, threads })))
    }

    async fn persist(&self, job_id: &str, attempt: i64, kind: &str, data: serde_json::Value) {
        match self
            .store
            .append_event(job_id, attempt, kind, data, now_ms())
            .await
        {
            Ok(_) => self.announce(Notice::Events {
                job_id: job_id.to_string(),
            }),
            Err(e) => tracing::error!(job = job_id, error = %e, "recording an event failed"),
        }
    }

    async fn run_job(&self, job: JobRecord) {
        let started = Instant::now();
        tracing::info!(job = %job.id, attempt = job.attempt, threads = job.threads, "job started");
        let cancel = CancelToken::new();
        if let Ok(mut m) = self.running.lock() {
            m.insert(job.id.clone(), cancel.clone());
        }
        self.persist(
            &job.id,
            job.attempt,
            "started",
            serde_json::json!({ "attempt": job.attempt, "threads": job.threads }),
        )
        .await;
        let (tx, mut rx) = mpsc::unbounded_channel::<ProgressEvent>();
        let (done_tx, mut done_rx) = oneshot::channel::<RunResult>();
        let spawned = self.spawn_run(&job, cancel.clone(), tx, done_tx);
        let mut tracker = Tracker::default();
        let mut lease_lost = false;
        let result: RunResult = match spawned {
            Err(e) => Err(e),
            Ok(()) => {
                let mut heartbeat = tokio::time::interval(self.config.heartbeat);
                heartbeat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                loop {
                    tokio::select! {
                        Some(ev) = rx.recv() => self.record(&job, ev, &mut tracker).await,
                        _ = heartbeat.tick() => {
                            match self.store.heartbeat(&job.id, job.attempt, now_ms()).await {
                                Ok(Some(true)) => cancel.cancel(),
                                Ok(Some(false)) => {}
                                Ok(None) => {
                                    // Deleted, or the reaper gave it to a newer attempt: stop; our results
                                    // would be fenced out anyway.
                                    if !lease_lost {
                                        tracing::warn!(job = %job.id, attempt = job.attempt, "lease lost; stopping");
                                    }
                                    lease_lost = true;
                                    cancel.cancel();
                                }
                                Err(e) => tracing::warn!(job = %job.id, error = %e, "heartbeat failed"),
                            }
                        }
                        r = &mut done_rx => break r.unwrap_or(Err(RunError::Panicked)),
                    }
                }
            }
        };
        while let Ok(ev) = rx.try_recv() {
            self.record(&job, ev, &mut tracker).await;
        }
        let finish = match &result {
            Ok(artifacts) => Finish::Succeeded {
                artifacts: artifacts.clone(),
            },
            Err(RunError::Recon(ReconError::Cancelled)) => Finish::Cancelled,
            Err(e) if e.is_retryable() => Finish::Retry {
                error: e.problem(),
                run_after: now_ms() + backoff_ms(job.attempt),
            },
            Err(e) => Finish::Failed { error: e.problem() },
        };
        let outcome = self.store.finish(&job.id, job.attempt, finish, now_ms()).await;
        if let Ok(mut m) = self.running.lock() {
            m.remove(&job.id);
        }
        match outcome {
            Ok(Some(_)) => {
                self.announce(Notice::Events {
                    job_id: job.id.clone(),
                });
                if result.is_ok() {
                    let files = self.files.clone();
                    let (id, attempt) = (job.id.clone(), job.attempt);
                    let pruned = tokio::task::spawn_blocking(move || files.prune_job(&id, attempt)).await;
                    if let Ok(Err(e)) = pruned {
                        tracing::warn!(job = %job.id, error = %e, "pruning old attempts failed");
                    }
                }
                match &result {
                    Ok(_) => {
                        tracing::info!(job = %job.id, seconds = started.elapsed().as_secs_f64(), "job succeeded")
                    }
                    Err(e) => tracing::warn!(job = %job.id, error = %e, "job attempt ended"),
                }
            }
            Ok(None) => {
                // Fenced out: a newer attempt owns the job, or it was deleted. Our files are nobody's.
                tracing::warn!(job = %job.id, attempt = job.attempt, "attempt fenced out; discarding its files");
                let files = self.files.clone();
                let store = self.store.clone();
                let (id, tenant, attempt) = (job.id.clone(), job.tenant.clone(), job.attempt);
                let exists = matches!(store.get_job(&tenant, &id).await, Ok(Some(_)));
                let _ = tokio::task::spawn_blocking(move || {
                    let dir = files.attempt_dir(&id, attempt);
                    let _ = std::fs::remove_dir_all(dir);
                    if !exists {
                        let _ = files.remove_job(&id);
                    }
                })
                .await;
            }
            Err(e) => tracing::error!(job = %job.id, error = %e, "recording the end of an attempt failed"),
        }
    }

    fn spawn_run(
        &self,
        job: &JobRecord,
        cancel: CancelToken,
        tx: mpsc::UnboundedSender<ProgressEvent>,
        done: oneshot::Sender<RunResult>,
    ) -> Result<(), RunError> {
        let request: JobRequest =
            serde_json::from_value(job.request.clone()).map_err(|e| RunError::Request(e.to_string()))?;
        let capture_format = job
            .request
            .get("capture_format")
            .and_then(|v| v.as_str())
            .unwrap_or("zip")
            .to_string();
        let capture_sha = job
            .request
            .get("capture_sha256")
            .and_then(|v| v.as_str())
            .ok_or_else(|| RunError::Request("capture_sha256 is missing".into()))?
            .to_string();
        let run = RunSpec {
            capture: self.files.capture_path(&capture_sha, &capture_format),
            out: self.files.attempt_dir(&job.id, job.attempt),
            checkpoints: self.files.checkpoint_dir(&job.id),
            options: ReconOptions {
                garments: request.garments,
                preset: request.preset,
                template_only: false,
            },
            threads: job.threads.max(1),
            limits: self.config.capture_limits,
            stage_delay: self.config.stage_delay,
            body: self.body.clone(),
        };
        let threads = run.threads;
        std::thread::Builder::new()
            .name(format!("job-{}", &job.id[..8.min(job.id.len())]))
            .spawn(move || {
                let sink = ChannelSink {
                    tx,
                    cancel: cancel.clone(),
                    stage_delay: run.stage_delay,
                };
                let _ = done.send(run.execute(&sink, &cancel));
            })
            .map(|_| ())
            .map_err(|e| RunError::Pool {
                threads,
                reason: e.to_string(),
            })
    }

    /// Writes one pipeline event to the job (row and event table) and tells its followers.
    async fn record(&self, job: &JobRecord, ev: ProgressEvent, tracker: &mut Tracker) {
        let (kind, data) = match &ev {
            ProgressEvent::StageStarted { stage } => {
                tracker.current = Some(stage.clone());
                tracker.fraction = 0.0;
                let p = tracker.overall();
                if let Err(e) = self.store.set_progress(&job.id, job.attempt, stage, p).await {
                    tracing::warn!(job = %job.id, error = %e, "progress update failed");
                }
                (
                    "stage_started",
                    serde_json::json!({ "stage": stage, "progress": p }),
                )
            }
            ProgressEvent::StageFinished { stage, seconds } => {
                tracker.finished += 1;
                tracker.fraction = 0.0;
                tracker.current = None;
                self.stage_seconds
                    .observe(&format!("stage=\"{}\"", label_value(stage)), *seconds);
                let p = tracker.overall();
                if let Err(e) = self
                    .store
                    .stage_finished(&job.id, job.attempt, stage, *seconds)
                    .await
                {
                    tracing::warn!(job = %job.id, error = %e, "stage time update failed");
                }
                if let Err(e) = self.store.set_progress(&job.id, job.attempt, stage, p).await {
                    tracing::warn!(job = %job.id, error = %e, "progress update failed");
                }
                (
                    "stage_finished",
                    serde_json::json!({ "stage": stage, "seconds": seconds, "progress": p }),
                )
            }
            ProgressEvent::Progress {
                stage,
                fraction,
                losses,
            } => {
                tracker.fraction = fraction.clamp(0.0, 1.0);
                let p = tracker.overall();
                if let Err(e) = self.store.set_progress(&job.id, job.attempt, stage, p).await {
                    tracing::warn!(job = %job.id, error = %e, "progress update failed");
                }
                let losses: serde_json::Map<String, serde_json::Value> = losses
                    .iter()
                    .map(|(k, v)| (k.clone(), serde_json::json!(v)))
                    .collect();
                (
                    "progress",
                    serde_json::json!({ "stage": stage, "fraction": fraction, "progress": p, "losses": losses }),
                )
            }
            ProgressEvent::Warning { message } => ("warning", serde_json::json!({ "message": message })),
            ProgressEvent::Artifact { name, bytes } => {
                ("artifact", serde_json::json!({ "name": name, "bytes": bytes }))
            }
        };
        self.persist(&job.id, job.attempt, kind, data).await;
    }

    async fn reaper_loop(self: Arc<Self>) {
        let mut tick = tokio::time::interval(self.config.heartbeat);
        loop {
            tick.tick().await;
            let now = now_ms();
            let stale_before = now - self.config.lease_timeout.as_millis() as i64;
            match self.store.reap(stale_before, now, backoff_ms).await {
                Ok(reaped) => {
                    for r in &reaped {
                        tracing::warn!(job = %r.job_id, attempt = r.attempt, status = %r.status,
                            "took back a job whose worker stopped");
                        self.announce(Notice::Events {
                            job_id: r.job_id.clone(),
                        });
                    }
                    if !reaped.is_empty() {
                        self.wake.notify_one();
                    }
                }
                Err(e) => tracing::error!(error = %e, "reaping failed"),
            }
        }
    }

    async fn retention_loop(self: Arc<Self>) {
        let Some(retention) = self.config.retention else {
            return;
        };
        let mut tick =
            tokio::time::interval(Duration::from_secs(60).min(retention.max(Duration::from_secs(1))));
        loop {
            tick.tick().await;
            let before = now_ms() - retention.as_millis() as i64;
            match self.store.finished_before(before, 100).await {
                Ok(expired) => {
                    for (id, tenant) in expired {
                        if let Err(e) = self.delete(&tenant, &id).await {
                            tracing::warn!(job = %id, error = %e, "retention delete failed");
                        } else {
                            tracing::info!(job = %id, "deleted by retention");
                        }
                    }
                }
                Err(e) => tracing::error!(error = %e, "retention sweep failed"),
            }
            crate::store::expire_captures(self.store.as_ref(), &self.files, before).await;
        }
    }

    /// Deletes a job, its events and its files; a running pipeline is stopped first. `false` when the
    /// tenant has no such job.
    pub async fn delete(&self, tenant: &str, id: &str) -> Result<bool, JobsError> {
        let Some(_) = self.store.get_job(tenant, id).await? else {
            return Ok(false);
        };
        self.cancel_local(id);
        if !self.store.delete_job(tenant, id).await? {
            return Ok(false);
        }
        let files = self.files.clone();
        let owned = id.to_string();
        match tokio::task::spawn_blocking(move || files.remove_job(&owned)).await {
            Ok(Err(e)) => tracing::warn!(job = id, error = %e, "removing the job's files failed"),
            Err(e) => tracing::warn!(job = id, error = %e, "removing the job's files failed"),
            Ok(Ok(())) => {}
        }
        self.announce(Notice::Deleted {
            job_id: id.to_string(),
        });
        Ok(true)
    }
}

/// Overall progress from the stages seen so far.
#[derive(Default)]
struct Tracker {
    finished: usize,
    current: Option<String>,
    fraction: f64,
}

impl Tracker {
    fn overall(&self) -> f64 {
        let running = usize::from(self.current.is_some() && self.fraction < 1.0);
        let total = STAGES.len().max(self.finished + running);
        let done = self.finished as f64 + if running == 1 { self.fraction } else { 0.0 };
        // 1 only when the job is published, not when its last stage ends.
        (done / total as f64).min(0.99)
    }
}

/// Everything the run thread needs, owned.
struct RunSpec {
    capture: PathBuf,
    out: PathBuf,
    checkpoints: PathBuf,
    options: ReconOptions,
    threads: i64,
    limits: Limits,
    stage_delay: Duration,
    body: Arc<BodyModel>,
}

impl RunSpec {
    /// Runs on the job's own thread: loads the capture, runs the pipeline on a pool of `threads`, writes
    /// the artifacts into the attempt's folder and hashes them.
    fn execute(self, sink: &ChannelSink, cancel: &CancelToken) -> RunResult {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads as usize)
            .thread_name({
                let name = std::thread::current().name().unwrap_or("job").to_string();
                move |i| format!("{name}-{i}")
            })
            .build()
            .map_err(|e| RunError::Pool {
                threads: self.threads,
                reason: e.to_string(),
            })?;
        pool.install(|| {
            let capture = capture::load(&self.capture, &self.limits)?;
            let checkpoints = DirCheckpoints(self.checkpoints.clone());
            let result = recon::run(&capture, &self.body, &self.options, sink, cancel, &checkpoints)?;
            if cancel.is_cancelled() {
                return Err(RunError::Recon(ReconError::Cancelled));
            }
            let written = recon::write_artifacts(&result, &self.out)?;
            written
                .iter()
                .map(|a| {
                    let bytes = std::fs::read(&a.path)?;
                    Ok(ArtifactRecord {
                        name: a.name.clone(),
                        attempt: 0,
                        bytes: a.bytes as i64,
                        sha256: hex(&Sha256::digest(&bytes)),
                        content_type: content_type(&a.name).to_string(),
                    })
                })
                .collect()
        })
    }
}

/// The pipeline's progress sink: forwards events to the async side without blocking.
struct ChannelSink {
    tx: mpsc::UnboundedSender<ProgressEvent>,
    cancel: CancelToken,
    stage_delay: Duration,
}

impl recon::ProgressSink for ChannelSink {
    fn report(&self, event: ProgressEvent) {
        let finished = matches!(event, ProgressEvent::StageFinished { .. });
        // The receiver is gone only when the job's async side stopped; the run ends soon after.
        let _ = self.tx.send(event);
        if finished && !self.stage_delay.is_zero() {
            // The configured testing delay, in slices so a cancel still lands within 50 ms.
            let end = Instant::now() + self.stage_delay;
            while Instant::now() < end && !self.cancel.is_cancelled() {
                std::thread::sleep(
                    Duration::from_millis(50).min(end.saturating_duration_since(Instant::now())),
                );
            }
        }
    }
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The media type of an artifact by its name.
pub fn content_type(name: &str) -> &'static str {
    let ext = name.rsplit('.').next().unwrap_or("");
    match ext {
        "glb" => "model/gltf-binary",
        "obj" => "model/obj",
        "zip" => "application/zip",
        "json" => "application/json",
        _ => "application/octet-stream",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_caps() {
        assert_eq!(backoff_ms(1), 1000);
        assert_eq!(backoff_ms(2), 2000);
        assert_eq!(backoff_ms(4), 8000);
        assert_eq!(backoff_ms(30), 300_000);
    }

    #[test]
    fn overall_progress_over_stages() {
        let mut t = Tracker::default();
        assert_eq!(t.overall(), 0.0);
        t.current = Some("templates".into());
        t.fraction = 0.5;
        assert!((t.overall() - 0.5 / 3.0).abs() < 1e-12);
        t.finished = 1;
        t.fraction = 0.0;
        t.current = Some("pose".into());
        assert!((t.overall() - 1.0 / 3.0).abs() < 1e-12);
        t.finished = 3;
        t.current = None;
        assert_eq!(t.overall(), 0.99);
        // A stage past the known ones still counts: never over 1, never backwards.
        t.current = Some("extra".into());
        t.fraction = 0.5;
        assert!((t.overall() - 3.5 / 4.0).abs() < 1e-12);
    }

    #[test]
    fn artifact_media_types() {
        assert_eq!(content_type("result.glb"), "model/gltf-binary");
        assert_eq!(content_type("canonical/skirt.obj"), "model/obj");
        assert_eq!(content_type("meshes.zip"), "application/zip");
        assert_eq!(content_type("report.json"), "application/json");
    }

    #[test]
    fn retryable_errors() {
        assert!(!RunError::Recon(ReconError::NoGarments).is_retryable());
        assert!(RunError::Panicked.is_retryable());
        let p = RunError::Recon(ReconError::NoGarments).problem();
        assert_eq!(p["type"], "/problems/job-no-garments");
        assert_eq!(p["status"], 422);
    }
}
