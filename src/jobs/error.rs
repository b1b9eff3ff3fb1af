//! Why a job's run ended without artifacts, as typed errors; each maps to a stored [`JobFailure`] with a
//! stable code and whether another attempt may succeed. Problems for HTTP are built in `service` only.

use crate::capture::CaptureError;
use crate::recon::{self, ReconError};
use crate::store::{JobFailure, StoreError};

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("the capture cannot be loaded: {0}")]
    Capture(#[from] CaptureError),
    #[error("{0}")]
    Recon(#[from] ReconError),
    #[error("writing the artifacts: {0}")]
    Artifacts(#[from] recon::ArtifactError),
    #[error("fetching the capture or storing the artifacts: {0}")]
    Store(#[from] StoreError),
    #[error("starting the job's {threads} threads: {reason}")]
    Pool { threads: i64, reason: String },
    #[error("the pipeline thread stopped without an answer (it panicked)")]
    Panicked,
}

impl RunError {
    /// Errors that another attempt may not repeat: I/O, resources, crashes.
    pub fn is_retryable(&self) -> bool {
        match self {
            RunError::Capture(CaptureError::Io { .. }) => true,
            RunError::Capture(_) | RunError::Recon(_) => false,
            RunError::Artifacts(_) | RunError::Store(_) | RunError::Pool { .. } | RunError::Panicked => true,
        }
    }

    fn code(&self) -> &'static str {
        match self {
            RunError::Capture(_) => "job-capture-unreadable",
            RunError::Recon(ReconError::NoGarments) => "job-no-garments",
            RunError::Recon(ReconError::Outfit { .. }) => "job-outfit",
            RunError::Recon(ReconError::Body(_)) => "job-body-model",
            RunError::Recon(ReconError::Template(_)) => "job-template",
            RunError::Recon(ReconError::Surface { .. }) => "job-surface",
            RunError::Recon(ReconError::Dynamics(_)) => "job-dynamics",
            RunError::Recon(ReconError::Cancelled) => "job-cancelled",
            RunError::Artifacts(_) | RunError::Store(_) => "job-artifacts",
            RunError::Pool { .. } | RunError::Panicked => "job-internal",
        }
    }

    pub fn failure(&self) -> JobFailure {
        JobFailure::new(self.code(), self.to_string(), self.is_retryable())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retryable_errors() {
        assert!(!RunError::Recon(ReconError::NoGarments).is_retryable());
        assert!(RunError::Panicked.is_retryable());
        let f = RunError::Recon(ReconError::NoGarments).failure();
        assert_eq!((f.code.as_str(), f.retryable), ("job-no-garments", false));
        assert!(f.detail.contains("no garments"));
    }
}
