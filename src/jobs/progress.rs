//! A running job's events: each pipeline event written to the job's row and event table, with the overall
//! progress the pipeline computed, held never decreasing and short of 1 until the job is published.

use super::{Jobs, Notice};
use crate::recon::ProgressEvent;
use crate::store::{JobRecord, now_ms};

/// The most a job shows before its artifacts are published: 1 belongs to the terminal event.
const UNPUBLISHED_MAX: f64 = 0.99;

/// The overall progress a job has shown so far.
#[derive(Debug, Default)]
pub(super) struct Tracker {
    shown: f64,
}

impl Tracker {
    /// The value to show for the pipeline's `overall`: never below what was shown, never 1.
    pub(super) fn advance(&mut self, overall: f64) -> f64 {
        if overall.is_finite() {
            self.shown = self.shown.max(overall.clamp(0.0, UNPUBLISHED_MAX));
        }
        self.shown
    }
}

impl Jobs {
    pub(super) async fn persist(&self, job_id: &str, attempt: i64, kind: &str, data: serde_json::Value) {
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

    async fn show_progress(&self, job: &JobRecord, stage: &str, p: f64) {
        if let Err(e) = self.store.set_progress(&job.id, job.attempt, stage, p).await {
            tracing::warn!(job = %job.id, error = %e, "progress update failed");
        }
    }

    /// Writes one pipeline event to the job (row and event table) and tells its followers.
    pub(super) async fn record(&self, job: &JobRecord, ev: ProgressEvent, tracker: &mut Tracker) {
        let (kind, data) = match &ev {
            ProgressEvent::StageStarted { stage, overall } => {
                let p = tracker.advance(*overall);
                self.show_progress(job, stage, p).await;
                (
                    "stage_started",
                    serde_json::json!({ "stage": stage, "progress": p }),
                )
            }
            ProgressEvent::StageFinished {
                stage,
                seconds,
                overall,
            } => {
                let p = tracker.advance(*overall);
                self.stage_seconds.observe(
                    &format!("stage=\"{}\"", super::metrics::label_value(stage)),
                    *seconds,
                );
                if let Err(e) = self
                    .store
                    .stage_finished(&job.id, job.attempt, stage, *seconds)
                    .await
                {
                    tracing::warn!(job = %job.id, error = %e, "stage time update failed");
                }
                self.show_progress(job, stage, p).await;
                (
                    "stage_finished",
                    serde_json::json!({ "stage": stage, "seconds": seconds, "progress": p }),
                )
            }
            ProgressEvent::Progress {
                stage,
                fraction,
                overall,
                losses,
            } => {
                let p = tracker.advance(*overall);
                self.show_progress(job, stage, p).await;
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shown_progress_never_decreases_and_stops_short_of_one() {
        let mut t = Tracker::default();
        assert_eq!(t.advance(0.25), 0.25);
        assert_eq!(t.advance(0.1), 0.25, "a lower value is held at the last shown");
        assert_eq!(t.advance(f64::NAN), 0.25);
        assert_eq!(t.advance(1.0), UNPUBLISHED_MAX);
        assert_eq!(t.advance(0.5), UNPUBLISHED_MAX);
    }
}
