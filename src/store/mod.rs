//! Durable state of the service: captures, jobs (the queue), their events, artifacts and webhook outbox. Rows
//! behind `JobStore` and `WebhookStore` (SQLite or PostgreSQL); bytes in an object store (`Blobs`).

pub mod blobs;
pub mod failure;
pub mod migrations;
mod removal;
pub mod request;
pub mod scratch;
pub mod signals;
pub mod sql;
#[doc(hidden)]
pub mod testing;
pub mod webhooks;

use std::fmt;
use std::future::Future;
use std::pin::Pin;
use std::str::FromStr;

use serde::Serialize;

pub use blobs::{Blobs, ObjectCheckpoints, ObjectStream, Stored, scratch_for};
pub use failure::JobFailure;
pub use removal::{delete_capture, expire_captures};
pub use request::{CaptureRef, JobOptions, JobRequest, WebhookEvent, WebhookRequest};
pub use scratch::{ScratchDir, ScratchFile, Staging};
pub use signals::Signal;
pub use sql::{Dialect, SqlStore};
pub use webhooks::{
    AttemptEnd, AttemptRecord, Delivery, DeliveryRecord, DeliveryStatus, NextStep, WebhookStore,
};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("database migrations: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("stored row is corrupt: {0}")]
    Corrupt(String),
    #[error("object store: {0}")]
    Object(#[from] object_store::Error),
    #[error("object store location {0:?} is not a usable URL")]
    Url(String),
}

impl StoreError {
    pub fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
        move |source| StoreError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

pub type StoreResult<T> = Result<T, StoreError>;
/// Boxed so the traits stay object safe: the service holds `Arc<dyn JobStore>`.
pub type StoreFuture<'a, T> = Pin<Box<dyn Future<Output = StoreResult<T>> + Send + 'a>>;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 5] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

impl fmt::Display for JobStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("unknown job status {0:?}; known: queued, running, succeeded, failed, cancelled")]
pub struct UnknownStatus(pub String);

impl FromStr for JobStatus {
    type Err = UnknownStatus;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        JobStatus::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| UnknownStatus(s.to_string()))
    }
}

/// An accepted capture.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureRecord {
    pub id: String,
    pub tenant: String,
    pub sha256: String,
    /// "zip" or "tar.gz".
    pub format: String,
    pub bytes: i64,
    pub summary: serde_json::Value,
    pub created_at: i64,
}

/// The answer to deleting a capture.
#[derive(Debug, Clone, PartialEq)]
pub enum CaptureDeletion {
    NotFound,
    /// Jobs (ids, oldest first) that keep it: queued or running ones, or any at all for an expiry.
    InUse(Vec<String>),
    Deleted {
        capture: CaptureRecord,
        /// The capture's finished jobs, deleted with it; their files are to go too.
        jobs: Vec<String>,
        /// No capture row of any tenant refers to the same bytes any more: the file is to go.
        file_unreferenced: bool,
    },
}

/// What a job creation writes.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub id: String,
    pub tenant: String,
    pub capture_id: String,
    pub request: JobRequest,
    pub threads: i64,
    pub max_attempts: i64,
    pub now: i64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    pub seq: i64,
    pub id: String,
    pub tenant: String,
    pub capture_id: String,
    pub status: JobStatus,
    pub request: JobRequest,
    pub threads: i64,
    pub stage: Option<String>,
    pub progress: f64,
    pub attempt: i64,
    pub max_attempts: i64,
    pub run_after: i64,
    pub lease_owner: Option<String>,
    pub heartbeat_at: Option<i64>,
    pub cancel_requested: bool,
    /// Stage name to seconds, in the order the stages finished.
    pub stage_seconds: Vec<(String, f64)>,
    pub error: Option<JobFailure>,
    pub published_attempt: Option<i64>,
    pub created_at: i64,
    pub attempt_started_at: Option<i64>,
    pub finished_at: Option<i64>,
    pub updated_at: i64,
}

/// One persisted job event; `id` is what SSE sends and Last-Event-ID names.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventRecord {
    pub id: i64,
    pub job_id: String,
    pub attempt: i64,
    pub kind: String,
    pub data: serde_json::Value,
    pub created_at: i64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ArtifactRecord {
    pub name: String,
    pub attempt: i64,
    pub bytes: i64,
    pub sha256: String,
    pub content_type: String,
}

/// The answer to a job creation that carries an Idempotency-Key.
#[derive(Debug, Clone, PartialEq)]
pub enum CreateOutcome {
    Created(JobRecord),
    /// The key was used before with the same body: the original job.
    Replayed(JobRecord),
    /// The key was used before with another body.
    KeyReused,
    /// The capture was deleted while the job was being created.
    NoCapture,
}

#[derive(Debug, Clone, PartialEq)]
pub enum CancelOutcome {
    /// A queued job, now cancelled, with its terminal event.
    Cancelled(JobRecord, EventRecord),
    /// A running job; its worker stops it.
    Requested(JobRecord),
    /// Already finished: nothing to cancel.
    Finished(JobRecord),
    NotFound,
}

/// How an attempt ends. Each is one fenced transition: it applies only while `attempt` holds the lease.
#[derive(Debug, Clone, PartialEq)]
pub enum Finish {
    Succeeded {
        artifacts: Vec<ArtifactRecord>,
    },
    Cancelled,
    /// Back to the queue until `run_after`, or failed for good when attempts are used up.
    Retry {
        error: JobFailure,
        run_after: i64,
    },
    Failed {
        error: JobFailure,
    },
}

/// A job the reaper took back from a worker whose heartbeat stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct Reaped {
    pub job_id: String,
    pub attempt: i64,
    pub status: JobStatus,
    pub event: EventRecord,
}

/// Captures, jobs, events and artifacts metadata. Every queue transition is one statement whose affected
/// rows are checked; the ones that end an attempt are fenced by the attempt number.
pub trait JobStore: Send + Sync {
    fn ping(&self) -> StoreFuture<'_, ()>;

    /// Inserts the capture, or answers the tenant's existing one with the same content; `true` when new.
    fn put_capture(&self, capture: CaptureRecord) -> StoreFuture<'_, (CaptureRecord, bool)>;
    fn get_capture<'a>(&'a self, tenant: &'a str, id: &'a str) -> StoreFuture<'a, Option<CaptureRecord>>;
    /// Deletes a tenant's capture with its finished jobs (their events and artifact rows) in one
    /// transaction, unless a queued or running job uses it; with `idle_only` any job at all keeps it.
    fn delete_capture<'a>(
        &'a self,
        tenant: &'a str,
        id: &'a str,
        idle_only: bool,
    ) -> StoreFuture<'a, CaptureDeletion>;
    /// (id, tenant) of captures created before `before` that no job refers to, oldest first.
    fn idle_captures_before(&self, before: i64, limit: i64) -> StoreFuture<'_, Vec<(String, String)>>;

    /// Creates a job with its first event; with an idempotency key `(key, fingerprint)` the same key and
    /// body answer the first job.
    fn create_job(
        &self,
        job: NewJob,
        idempotency: Option<(String, String)>,
    ) -> StoreFuture<'_, CreateOutcome>;
    fn get_job<'a>(&'a self, tenant: &'a str, id: &'a str) -> StoreFuture<'a, Option<JobRecord>>;
    /// Newest first; `before` is the `seq` cursor of the previous page's last job.
    fn list_jobs<'a>(
        &'a self,
        tenant: &'a str,
        status: Option<JobStatus>,
        before: Option<i64>,
        limit: i64,
    ) -> StoreFuture<'a, Vec<JobRecord>>;
    /// 1 for the next job to be claimed.
    fn queue_position(&self, seq: i64) -> StoreFuture<'_, i64>;
    fn delete_job<'a>(&'a self, tenant: &'a str, id: &'a str) -> StoreFuture<'a, bool>;
    fn cancel_job<'a>(&'a self, tenant: &'a str, id: &'a str, now: i64) -> StoreFuture<'a, CancelOutcome>;

    /// Atomically takes the oldest due queued job that needs at most `max_threads`.
    fn claim<'a>(&'a self, owner: &'a str, max_threads: i64, now: i64) -> StoreFuture<'a, Option<JobRecord>>;
    /// Renews the lease; `None` when the lease is lost, else whether a cancel was requested.
    fn heartbeat<'a>(&'a self, job_id: &'a str, attempt: i64, now: i64) -> StoreFuture<'a, Option<bool>>;
    fn set_progress<'a>(
        &'a self,
        job_id: &'a str,
        attempt: i64,
        stage: &'a str,
        progress: f64,
    ) -> StoreFuture<'a, bool>;
    fn stage_finished<'a>(
        &'a self,
        job_id: &'a str,
        attempt: i64,
        stage: &'a str,
        seconds: f64,
    ) -> StoreFuture<'a, bool>;
    fn append_event<'a>(
        &'a self,
        job_id: &'a str,
        attempt: i64,
        kind: &'a str,
        data: serde_json::Value,
        now: i64,
    ) -> StoreFuture<'a, EventRecord>;
    /// Ends an attempt; `None` when the attempt no longer holds the job (a newer one does, or it was
    /// deleted), else the events it wrote (artifacts, then the terminal or retry event), in one transaction.
    fn finish<'a>(
        &'a self,
        job_id: &'a str,
        attempt: i64,
        finish: Finish,
        now: i64,
    ) -> StoreFuture<'a, Option<Vec<EventRecord>>>;
    /// Re-queues (with `backoff(attempt)` ms of delay) or fails the running jobs whose heartbeat is
    /// older than `stale_before`.
    fn reap(&self, stale_before: i64, now: i64, backoff: fn(i64) -> i64) -> StoreFuture<'_, Vec<Reaped>>;
    fn events_after<'a>(
        &'a self,
        job_id: &'a str,
        after: i64,
        limit: i64,
    ) -> StoreFuture<'a, Vec<EventRecord>>;
    fn artifacts<'a>(&'a self, job_id: &'a str) -> StoreFuture<'a, Vec<ArtifactRecord>>;
    fn count_by_status(&self) -> StoreFuture<'_, Vec<(JobStatus, i64)>>;
    /// Finished jobs older than `before`, for artifact retention.
    fn finished_before(&self, before: i64, limit: i64) -> StoreFuture<'_, Vec<(String, String)>>;
}

/// Lower-case hex of some bytes, as content hashes are written.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// RFC 3339 UTC with milliseconds, for a time in ms since the epoch.
pub fn rfc3339(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let milli = ms.rem_euclid(1000);
    let days = secs.div_euclid(86_400);
    let rem = secs.rem_euclid(86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{milli:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_known_dates() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 12:34:56.789 UTC, a leap day.
        assert_eq!(rfc3339(951_827_696_789), "2000-02-29T12:34:56.789Z");
        assert_eq!(rfc3339(1_767_225_599_000), "2025-12-31T23:59:59.000Z");
    }

    #[test]
    fn status_names_round_trip() {
        for s in JobStatus::ALL {
            assert_eq!(s.as_str().parse::<JobStatus>(), Ok(s));
        }
        assert!("done".parse::<JobStatus>().is_err());
        assert!(JobStatus::Cancelled.is_terminal() && !JobStatus::Running.is_terminal());
    }
}
