//! One attempt's run, off the async runtime: a std thread owning a rayon pool of exactly the job's
//! threads loads the capture, runs the pipeline and writes the artifacts; events cross back by channel.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};
use tokio::sync::{mpsc, oneshot};

use super::{Jobs, RunError};
use crate::body::BodyModel;
use crate::capture::{self, Limits};
use crate::recon::{self, CancelToken, DirCheckpoints, ProgressEvent, ReconError, ReconOptions};
use crate::store::{ArtifactRecord, JobRecord};

/// What the run thread hands back.
pub(super) type RunResult = Result<Vec<ArtifactRecord>, RunError>;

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
            capture: self
                .files
                .capture_path(&request.capture.sha256, &request.capture.format),
            out: self.files.attempt_dir(&job.id, job.attempt),
            checkpoints: self.files.checkpoint_dir(&job.id),
            options: ReconOptions {
                garments: request.garments.clone(),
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
    fn artifact_media_types() {
        assert_eq!(content_type("result.glb"), "model/gltf-binary");
        assert_eq!(content_type("canonical/skirt.obj"), "model/obj");
        assert_eq!(content_type("meshes.zip"), "application/zip");
        assert_eq!(content_type("report.json"), "application/json");
    }
}
