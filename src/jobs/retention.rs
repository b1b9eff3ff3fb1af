//! Deleting jobs: on request, and by the retention sweep for jobs finished longer ago than the
//! configured retention, with their events and objects.

use std::sync::Arc;
use std::time::Duration;

use super::{Jobs, JobsError, Notice};
use crate::store::now_ms;

impl Jobs {
    pub(super) async fn retention_loop(self: Arc<Self>) {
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

    /// Deletes a job, its events and its objects; a running pipeline is stopped first. `false` when the
    /// tenant has no such job.
    pub async fn delete(&self, tenant: &str, id: &str) -> Result<bool, JobsError> {
        let Some(_) = self.store.get_job(tenant, id).await? else {
            return Ok(false);
        };
        self.cancel_local(id);
        if !self.store.delete_job(tenant, id).await? {
            return Ok(false);
        }
        if let Err(e) = self.files.delete_job(id).await {
            tracing::warn!(job = id, error = %e, "removing the job's objects failed");
        }
        self.announce(Notice::Deleted {
            job_id: id.to_string(),
        });
        Ok(true)
    }
}
