//! One attempt's run, off the async runtime: a std thread owning a rayon pool of exactly the job's
//! threads loads the capture, runs the pipeline and writes the artifacts; events cross back by channel.

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, oneshot};

use super::{Jobs, RunError};
use crate::body::BodyModel;
use crate::capture::{self, Limits};
use crate::recon::{self, CancelToken, ProgressEvent, ReconError, ReconOptions};
use crate::store::{ArtifactRecord, Blobs, CaptureRef, JobRecord, ScratchDir};

/// What the run thread hands back: the artifacts in a scratch folder, for the worker to store.
pub(super) type RunResult = Result<Outputs, RunError>;

/// Artifacts written by a run, not yet stored; the folder goes when this drops.
pub(super) struct Outputs {
    pub dir: ScratchDir,
    pub names: Vec<String>,
}

/// Everything the run thread needs, owned.
struct RunSpec {
    job_id: String,
    capture: CaptureRef,
    files: Arc<Blobs>,
    /// The async side's runtime: the run thread fetches the capture and saves checkpoints through it.
    runtime: tokio::runtime::Handle,
    options: ReconOptions,
    artifacts: recon::ArtifactOptions,
    threads: i64,
    limits: Limits,
    stage_delay: Duration,
    body: Arc<BodyModel>,
}

impl Jobs {
    pub(super) fn spawn_run(
        &self,
        job: &JobRecord,
        cancel: CancelToken,
        tx: mpsc::UnboundedSender<ProgressEvent>,
        done: oneshot::Sender<RunResult>,
    ) -> Result<(), RunError> {
        let request = &job.request;
        let run = RunSpec {
            job_id: job.id.clone(),
            capture: request.capture.clone(),
            files: self.files.clone(),
            runtime: tokio::runtime::Handle::current(),
            options: ReconOptions {
                garments: request.garments.clone(),
                preset: request.preset,
                template_only: false,
                sizes: None,
                dynamics_sizes: None,
            },
            artifacts: recon::ArtifactOptions {
                include_body: request.options.include_body,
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

    /// Stores a run's artifacts under the attempt's own prefix, hashed as they stream.
    pub(super) async fn store_outputs(
        &self,
        job: &JobRecord,
        outputs: &Outputs,
    ) -> Result<Vec<ArtifactRecord>, RunError> {
        let stored = self
            .files
            .put_attempt(&job.id, job.attempt, &outputs.dir, &outputs.names)
            .await?;
        Ok(outputs
            .names
            .iter()
            .zip(stored)
            .map(|(name, s)| ArtifactRecord {
                name: name.clone(),
                attempt: job.attempt,
                bytes: s.bytes as i64,
                sha256: s.sha256,
                content_type: content_type(name).to_string(),
            })
            .collect())
    }
}

impl RunSpec {
    /// Runs on the job's own thread: loads a scratch copy of the capture, runs the pipeline on a pool of
    /// `threads` and writes the artifacts into a scratch folder.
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
        let copy = self.runtime.block_on(
            self.files
                .capture_copy(&self.capture.sha256, &self.capture.format),
        )?;
        pool.install(|| {
            let capture = capture::load(copy.path(), &self.limits)?;
            drop(copy);
            let checkpoints = self.files.checkpoints(&self.job_id, self.runtime.clone());
            let result = recon::run(&capture, &self.body, &self.options, sink, cancel, &checkpoints)?;
            if cancel.is_cancelled() {
                return Err(RunError::Recon(ReconError::Cancelled));
            }
            let dir = self.files.scratch_dir()?;
            let written = recon::write_artifacts_with(&result, dir.path(), self.artifacts)?;
            let names = written.into_iter().map(|a| a.name).collect();
            Ok(Outputs { dir, names })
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
    fn artifact_media_types() {
        assert_eq!(content_type("result.glb"), "model/gltf-binary");
        assert_eq!(content_type("canonical/skirt.obj"), "model/obj");
        assert_eq!(content_type("meshes.zip"), "application/zip");
        assert_eq!(content_type("report.json"), "application/json");
    }
}
