//! Cancellation of running jobs: the cancel tokens of the pipelines this process runs, by job id.
//! A queued job is cancelled in the store alone; a running one also needs its token set.

use super::Jobs;
use crate::recon::CancelToken;

impl Jobs {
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

    /// A fresh token for a job this process starts running.
    pub(super) fn register_running(&self, job_id: &str) -> CancelToken {
        let cancel = CancelToken::new();
        if let Ok(mut m) = self.running.lock() {
            m.insert(job_id.to_string(), cancel.clone());
        }
        cancel
    }

    pub(super) fn unregister_running(&self, job_id: &str) {
        if let Ok(mut m) = self.running.lock() {
            m.remove(job_id);
        }
    }
}
