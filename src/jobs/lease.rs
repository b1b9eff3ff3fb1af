//! Leases: the running attempt's heartbeat, and the reaper that takes back jobs whose worker stopped
//! sending one (re-queued with backoff, or failed when attempts are used up).

use std::sync::Arc;

use super::{Jobs, Notice};
use crate::recon::CancelToken;
use crate::store::{JobRecord, now_ms};

/// Retry delay after `attempt` failed: 1 s, 2 s, 4 s, ... capped at 5 minutes.
pub fn backoff_ms(attempt: i64) -> i64 {
    let exp = attempt.clamp(1, 20) - 1;
    (1000i64 << exp).min(300_000)
}

impl Jobs {
    /// Renews the attempt's lease; a requested cancel or a lost lease stops the pipeline. Returns whether
    /// the lease is lost (our results would be fenced out anyway).
    pub(super) async fn beat(&self, job: &JobRecord, cancel: &CancelToken, was_lost: bool) -> bool {
        match self.store.heartbeat(&job.id, job.attempt, now_ms()).await {
            Ok(Some(true)) => {
                cancel.cancel();
                was_lost
            }
            Ok(Some(false)) => was_lost,
            Ok(None) => {
                // Deleted, or the reaper gave it to a newer attempt.
                if !was_lost {
                    tracing::warn!(job = %job.id, attempt = job.attempt, "lease lost; stopping");
                }
                cancel.cancel();
                true
            }
            Err(e) => {
                tracing::warn!(job = %job.id, error = %e, "heartbeat failed");
                was_lost
            }
        }
    }

    pub(super) async fn reaper_loop(self: Arc<Self>) {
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
}
