//! The HTTP layer's one error type, mapped to RFC 9457 problem+json in one place, one stable `type` per kind.
//! Internal errors are logged here and answered as a bare 500 without their details.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use crate::capture::CaptureError;
use crate::check::{CheckError, CheckReport};
use crate::jobs::JobsError;
use crate::store::{JobFailure, StoreError};

pub const PROBLEM_JSON: &str = "application/problem+json";

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("{0}")]
    Unauthorized(String),
    #[error("{0}")]
    NotFound(String),
    #[error("no route for {0}")]
    RouteNotFound(String),
    #[error("method {0} is not allowed here")]
    MethodNotAllowed(String),
    #[error("{0}")]
    UnsupportedMediaType(String),
    #[error("the body is over the limit of {0} bytes")]
    PayloadTooLarge(u64),
    #[error("{0}")]
    MalformedJson(String),
    #[error("{0}")]
    BadRequest(String),
    #[error("{0}")]
    Invalid(String),
    #[error("{0}")]
    UnknownCapture(String),
    #[error("this Idempotency-Key was used with another request body")]
    IdempotencyKeyReused,
    #[error("{0}")]
    Capture(CaptureError),
    /// Read and valid in form, but implausible or at odds with its own video (the capture check).
    #[error("{}", .0.describe())]
    CaptureRefused(Box<CheckReport>),
    #[error("{0}")]
    JobFinished(String),
    #[error("{0}")]
    ArtifactNotReady(String),
    #[error("the range is outside the {0} bytes of the artifact")]
    RangeNotSatisfiable(u64),
    #[error("this API key's tenant is over its request rate; retry after {0} s")]
    RateLimited(u64),
    #[error("{0}")]
    CaptureInUse(String),
    #[error("the server is at its limit of concurrent requests; retry shortly")]
    Overloaded,
    #[error("the request took longer than the server's timeout")]
    Timeout,
    #[error("{0}")]
    NotReady(String),
    #[error("store: {0}")]
    Store(#[from] StoreError),
    #[error("{0}")]
    Internal(String),
}

impl From<CheckError> for ApiError {
    fn from(e: CheckError) -> Self {
        match e {
            CheckError::Refused(report) => ApiError::CaptureRefused(report),
            other => ApiError::Internal(format!("capture check: {other}")),
        }
    }
}

impl From<JobsError> for ApiError {
    fn from(e: JobsError) -> Self {
        match e {
            JobsError::Store(s) => ApiError::Store(s),
        }
    }
}

pub type ApiResult<T, E = ApiError> = Result<T, E>;

impl ApiError {
    /// Status, stable type slug and title of each kind.
    fn parts(&self) -> (StatusCode, &'static str, &'static str) {
        use ApiError::*;
        match self {
            Unauthorized(_) => (
                StatusCode::UNAUTHORIZED,
                "unauthorized",
                "Missing or unknown API key",
            ),
            NotFound(_) => (StatusCode::NOT_FOUND, "not-found", "No such resource"),
            RouteNotFound(_) => (StatusCode::NOT_FOUND, "route-not-found", "No such route"),
            MethodNotAllowed(_) => (
                StatusCode::METHOD_NOT_ALLOWED,
                "method-not-allowed",
                "Method not allowed",
            ),
            UnsupportedMediaType(_) => (
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                "Unsupported content type",
            ),
            PayloadTooLarge(_) => (
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large",
                "Body too large",
            ),
            MalformedJson(_) => (
                StatusCode::BAD_REQUEST,
                "malformed-json",
                "The body is not valid JSON",
            ),
            BadRequest(_) => (StatusCode::BAD_REQUEST, "bad-request", "Bad request"),
            Invalid(_) => (
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid-request",
                "Invalid request",
            ),
            UnknownCapture(_) => (
                StatusCode::UNPROCESSABLE_ENTITY,
                "unknown-capture",
                "Unknown capture",
            ),
            IdempotencyKeyReused => (
                StatusCode::UNPROCESSABLE_ENTITY,
                "idempotency-key-reused",
                "Idempotency-Key reused with another body",
            ),
            Capture(e) => match e {
                CaptureError::Invalid(_) => (
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "capture-invalid",
                    "The capture does not validate",
                ),
                CaptureError::UnreadableArchive { .. } => (
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "capture-unreadable-archive",
                    "The upload is not a readable zip or tar.gz",
                ),
                CaptureError::UnsafeEntry { .. } => (
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "capture-unsafe-entry",
                    "The archive has an entry that is refused",
                ),
                CaptureError::TooLarge { .. } => (
                    StatusCode::PAYLOAD_TOO_LARGE,
                    "capture-too-large",
                    "The capture is too large once unpacked",
                ),
                CaptureError::TooManyEntries { .. } => (
                    StatusCode::PAYLOAD_TOO_LARGE,
                    "capture-too-many-entries",
                    "The archive has too many entries",
                ),
                CaptureError::Io { .. } => (
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "capture-io",
                    "The upload could not be read back",
                ),
                CaptureError::Write { .. } => (
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "capture-write",
                    "The capture could not be written",
                ),
            },
            CaptureRefused(_) => (
                StatusCode::UNPROCESSABLE_ENTITY,
                "capture-implausible",
                "The capture cannot be right",
            ),
            JobFinished(_) => (
                StatusCode::CONFLICT,
                "job-finished",
                "The job has already finished",
            ),
            ArtifactNotReady(_) => (
                StatusCode::CONFLICT,
                "artifact-not-ready",
                "The job has no results yet",
            ),
            RangeNotSatisfiable(_) => (
                StatusCode::RANGE_NOT_SATISFIABLE,
                "range-not-satisfiable",
                "Range not satisfiable",
            ),
            CaptureInUse(_) => (
                StatusCode::CONFLICT,
                "capture-in-use",
                "A queued or running job uses the capture",
            ),
            RateLimited(_) => (StatusCode::TOO_MANY_REQUESTS, "rate-limited", "Too many requests"),
            Overloaded => (StatusCode::SERVICE_UNAVAILABLE, "overloaded", "Server overloaded"),
            Timeout => (StatusCode::SERVICE_UNAVAILABLE, "timeout", "Request timed out"),
            NotReady(_) => (StatusCode::SERVICE_UNAVAILABLE, "not-ready", "Not ready"),
            Store(_) | Internal(_) => (
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                "Internal server error",
            ),
        }
    }

    pub fn type_uri(&self) -> String {
        format!("/problems/{}", self.parts().1)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, slug, title) = self.parts();
        let detail = match &self {
            ApiError::Store(e) => {
                tracing::error!(error = %e, "store error");
                "an internal error occurred; it has been logged".to_string()
            }
            ApiError::Internal(e) => {
                tracing::error!(error = %e, "internal error");
                "an internal error occurred; it has been logged".to_string()
            }
            ApiError::Capture(e @ (CaptureError::Io { .. } | CaptureError::Write { .. })) => {
                tracing::error!(error = %e, "capture file error");
                "the uploaded capture could not be processed; it has been logged".to_string()
            }
            other => other.to_string(),
        };
        let mut body = json!({
            "type": format!("/problems/{slug}"),
            "title": title,
            "status": status.as_u16(),
            "detail": detail,
        });
        match &self {
            ApiError::Capture(CaptureError::Invalid(problems)) => body["problems"] = json!(problems),
            ApiError::CaptureRefused(report) => {
                body["problems"] = json!(report.problems);
                if let Some(a) = &report.body_agreement {
                    if let Some(d) = &a.diagnosis {
                        body["diagnosis"] = json!({ "kind": d.kind(), "message": d.to_string() });
                    }
                    body["body_agreement"] = json!(a);
                }
            }
            ApiError::Capture(CaptureError::UnsafeEntry { entry, .. }) => body["entry"] = json!(entry),
            ApiError::Capture(CaptureError::TooLarge { limit, .. }) | ApiError::PayloadTooLarge(limit) => {
                body["limit"] = json!(limit)
            }
            _ => {}
        }
        let mut resp = (status, body.to_string()).into_response();
        let headers = resp.headers_mut();
        headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        match &self {
            ApiError::Unauthorized(_) => {
                headers.insert(
                    header::WWW_AUTHENTICATE,
                    HeaderValue::from_static("Bearer realm=\"recmv\""),
                );
            }
            ApiError::RangeNotSatisfiable(len) => {
                if let Ok(v) = HeaderValue::from_str(&format!("bytes */{len}")) {
                    headers.insert(header::CONTENT_RANGE, v);
                }
            }
            ApiError::RateLimited(secs) => {
                headers.insert(header::RETRY_AFTER, HeaderValue::from(*secs));
            }
            ApiError::Overloaded | ApiError::Timeout | ApiError::NotReady(_) => {
                headers.insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
            }
            _ => {}
        }
        resp
    }
}

/// A job's stored failure as the problem object its JSON and its events show.
pub fn failure_problem(f: &JobFailure) -> serde_json::Value {
    let (status, title) = if f.code == "worker-lost" {
        (500, "The worker running the job stopped")
    } else if f.retryable {
        (500, "The job failed")
    } else {
        (422, "The job failed")
    };
    json!({
        "type": format!("/problems/{}", f.code),
        "title": title,
        "status": status,
        "detail": f.detail,
    })
}

/// An event's data as clients see it: a stored failure under `error` becomes its problem object.
pub fn event_data(data: &serde_json::Value) -> serde_json::Value {
    let mut data = data.clone();
    if let Some(err) = data.get_mut("error")
        && let Ok(f) = JobFailure::from_stored(err.clone())
    {
        *err = failure_problem(&f);
    }
    data
}

#[cfg(test)]
mod failure_tests {
    use super::*;

    #[test]
    fn failures_become_problems_in_jobs_and_events() {
        let f = JobFailure::new("job-outfit", "a dress is worn alone", false);
        let p = failure_problem(&f);
        assert_eq!(
            (p["type"].as_str(), p["status"].as_u64()),
            (Some("/problems/job-outfit"), Some(422))
        );
        assert_eq!(p["detail"], "a dress is worn alone");
        let retry = JobFailure::new("job-internal", "panicked", true);
        assert_eq!(failure_problem(&retry)["status"], 500);
        let data = json!({ "status": "failed", "error": f.to_json() });
        assert_eq!(event_data(&data)["error"], p);
        assert_eq!(
            event_data(&json!({ "status": "queued" })),
            json!({ "status": "queued" })
        );
    }
}
