//! Why an attempt failed, as the queue keeps it: a code, a sentence for the user and whether another
//! attempt may succeed. The HTTP layer alone turns it into an RFC 9457 problem.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobFailure {
    /// Stable and machine-readable, e.g. `job-outfit` or `worker-lost`.
    pub code: String,
    pub detail: String,
    pub retryable: bool,
}

impl JobFailure {
    pub fn new(code: &str, detail: impl Into<String>, retryable: bool) -> Self {
        JobFailure {
            code: code.to_string(),
            detail: detail.into(),
            retryable,
        }
    }

    /// Reads a stored failure, or the problem object earlier versions stored in its place.
    pub fn from_stored(value: serde_json::Value) -> Result<JobFailure, String> {
        if value.get("code").is_some() {
            return serde_json::from_value(value).map_err(|e| e.to_string());
        }
        let code = value
            .get("type")
            .and_then(|t| t.as_str())
            .and_then(|t| t.strip_prefix("/problems/"))
            .ok_or("neither a failure nor a problem with a /problems/ type")?;
        Ok(JobFailure {
            code: code.to_string(),
            detail: value
                .get("detail")
                .and_then(|d| d.as_str())
                .unwrap_or_default()
                .to_string(),
            retryable: value
                .get("status")
                .and_then(|s| s.as_u64())
                .is_some_and(|s| s >= 500),
        })
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({ "code": self.code, "detail": self.detail, "retryable": self.retryable })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_reads_old_problems() {
        let f = JobFailure::new("job-outfit", "a dress is worn alone", false);
        assert_eq!(JobFailure::from_stored(f.to_json()), Ok(f));
        let old = serde_json::json!({
            "type": "/problems/worker-lost", "title": "t", "status": 500, "detail": "lease expired"
        });
        assert_eq!(
            JobFailure::from_stored(old),
            Ok(JobFailure::new("worker-lost", "lease expired", true))
        );
        assert!(JobFailure::from_stored(serde_json::json!({ "status": 500 })).is_err());
    }
}
