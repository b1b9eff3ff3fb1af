//! Deleting jobs: on request, and by the retention sweep for jobs finished longer ago than the
//! configured retention, with their events and files.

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
