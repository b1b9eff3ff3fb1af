//! Claiming and the worker loop: each worker task takes one due job whose threads fit in the free part of
//! the machine's thread budget, runs it, keeps its lease alive and ends the attempt with one fenced write.

use std::sync::Arc;
use std::time::Instant;

use tokio::sync::{mpsc, oneshot};
use tracing::Instrument;

use super::execute::RunResult;
use super::lease::backoff_ms;
use super::progress::Tracker;
use super::{Jobs, JobsError, Notice, RunError};
use crate::recon::{CancelToken, ProgressEvent, ReconError};
use crate::store::{ArtifactRecord, Finish, JobRecord, now_ms};

/// Threads a running job holds; given back when it ends.
pub(super) struct BudgetPermit<'a> {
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
    pub(super) async fn worker_loop(self: Arc<Self>, index: usize) {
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
        // Serialized so the free-thread count a claim was made under is still true when it is taken.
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

    async fn run_job(&self, job: JobRecord) {
        let started = Instant::now();
        tracing::info!(job = %job.id, attempt = job.attempt, threads = job.threads, "job started");
        let cancel = self.register_running(&job.id);
        self.persist(
            &job.id,
            job.attempt,
            "started",
            // Which host (its lease owner name) ran the attempt, for whoever reads the log later.
            serde_json::json!({ "attempt": job.attempt, "threads": job.threads, "worker": self.config.owner }),
        )
        .await;
        let (tx, mut rx) = mpsc::unbounded_channel::<ProgressEvent>();
        let (done_tx, mut done_rx) = oneshot::channel::<RunResult>();
        let mut tracker = Tracker::default();
        let mut heartbeat = tokio::time::interval(self.config.heartbeat);
        heartbeat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut lease_lost = false;
        let result: RunResult = match self.spawn_run(&job, cancel.clone(), tx, done_tx) {
            Err(e) => Err(e),
            Ok(()) => loop {
                tokio::select! {
                    Some(ev) = rx.recv() => self.record(&job, ev, &mut tracker).await,
                    _ = heartbeat.tick() => lease_lost = self.beat(&job, &cancel, lease_lost).await,
                    r = &mut done_rx => break r.unwrap_or(Err(RunError::Panicked)),
                }
            },
        };
        while let Ok(ev) = rx.try_recv() {
            self.record(&job, ev, &mut tracker).await;
        }
        let stored = self
            .store_renewing(&job, &cancel, &mut heartbeat, lease_lost, result)
            .await;
        self.conclude(&job, stored, started).await;
    }

    /// Stores a run's artifacts under the attempt's prefix, renewing the lease meanwhile: an upload to a
    /// remote store can outlast one.
    async fn store_renewing(
        &self,
        job: &JobRecord,
        cancel: &CancelToken,
        heartbeat: &mut tokio::time::Interval,
        mut lease_lost: bool,
        result: RunResult,
    ) -> Result<Vec<ArtifactRecord>, RunError> {
        let outputs = result?;
        let upload = self.store_outputs(job, &outputs);
        tokio::pin!(upload);
        loop {
            tokio::select! {
                r = &mut upload => return r,
                _ = heartbeat.tick() => lease_lost = self.beat(job, cancel, lease_lost).await,
            }
        }
    }

    /// Ends the attempt in the store (fenced by its number; success flips the published attempt to the
    /// artifacts just stored under its prefix) and tidies its objects either way.
    async fn conclude(
        &self,
        job: &JobRecord,
        result: Result<Vec<ArtifactRecord>, RunError>,
        started: Instant,
    ) {
        let finish = match &result {
            Ok(artifacts) => Finish::Succeeded {
                artifacts: artifacts.clone(),
            },
            Err(RunError::Recon(ReconError::Cancelled)) => Finish::Cancelled,
            Err(e) if e.is_retryable() => Finish::Retry {
                error: e.failure(),
                run_after: now_ms() + backoff_ms(job.attempt),
            },
            Err(e) => Finish::Failed { error: e.failure() },
        };
        let outcome = self.store.finish(&job.id, job.attempt, finish, now_ms()).await;
        self.unregister_running(&job.id);
        match outcome {
            Ok(Some(_)) => {
                self.announce(Notice::Events {
                    job_id: job.id.clone(),
                });
                if result.is_ok()
                    && let Err(e) = self.files.prune_job(&job.id, job.attempt).await
                {
                    tracing::warn!(job = %job.id, error = %e, "pruning old attempts failed");
                }
                match &result {
                    Ok(_) => {
                        tracing::info!(job = %job.id, seconds = started.elapsed().as_secs_f64(), "job succeeded")
                    }
                    Err(e) => tracing::warn!(job = %job.id, error = %e, "job attempt ended"),
                }
            }
            Ok(None) => self.discard_fenced(job).await,
            Err(e) => tracing::error!(job = %job.id, error = %e, "recording the end of an attempt failed"),
        }
    }

    /// A newer attempt owns the job, or it was deleted: this attempt's objects are nobody's.
    async fn discard_fenced(&self, job: &JobRecord) {
        tracing::warn!(job = %job.id, attempt = job.attempt, "attempt fenced out; discarding its objects");
        let exists = matches!(self.store.get_job(&job.tenant, &job.id).await, Ok(Some(_)));
        let removed = if exists {
            self.files.delete_attempt(&job.id, job.attempt).await
        } else {
            self.files.delete_job(&job.id).await
        };
        if let Err(e) = removed {
            tracing::warn!(job = %job.id, error = %e, "discarding a fenced attempt's objects failed");
        }
    }
}
