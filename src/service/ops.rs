//! Operations routes: liveness, readiness, Prometheus metrics and the OpenAPI document.
//! Unauthenticated, so probes and scrapers need no key; none of them shows a tenant's data.

use std::fmt::Write;

use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};

use super::AppState;
use super::error::{ApiError, ApiResult};
use crate::store::JobStatus;

const SPEC: &str = include_str!("../../openapi/openapi.yaml");

pub async fn healthz() -> Response {
    axum::Json(serde_json::json!({ "status": "ok" })).into_response()
}

pub async fn readyz(State(app): State<AppState>) -> ApiResult<Response> {
    app.store
        .ping()
        .await
        .map_err(|e| ApiError::NotReady(format!("the database does not answer: {e}")))?;
    Ok(axum::Json(serde_json::json!({ "status": "ready" })).into_response())
}

pub async fn metrics(State(app): State<AppState>) -> ApiResult<Response> {
    let counts = app.store.count_by_status().await?;
    let mut out = String::new();
    let queued = counts
        .iter()
        .find(|(s, _)| *s == JobStatus::Queued)
        .map(|c| c.1)
        .unwrap_or(0);
    let _ = writeln!(
        out,
        "# HELP recmv_queue_depth Jobs waiting to run.\n# TYPE recmv_queue_depth gauge\nrecmv_queue_depth {queued}"
    );
    let _ = writeln!(out, "# HELP recmv_jobs Jobs by state.\n# TYPE recmv_jobs gauge");
    for (s, n) in &counts {
        let _ = writeln!(out, "recmv_jobs{{status=\"{s}\"}} {n}");
    }
    let _ = writeln!(
        out,
        "# HELP recmv_running_jobs Jobs running in this process.\n# TYPE recmv_running_jobs gauge\nrecmv_running_jobs {}",
        app.jobs.running_jobs()
    );
    let _ = writeln!(
        out,
        "# HELP recmv_free_threads Unused part of the job thread budget.\n# TYPE recmv_free_threads gauge\nrecmv_free_threads {}",
        app.jobs.free_threads()
    );
    let _ = writeln!(
        out,
        "# HELP recmv_thread_budget Threads all running jobs share.\n# TYPE recmv_thread_budget gauge\nrecmv_thread_budget {}",
        app.thread_budget
    );
    app.jobs.render_metrics(&mut out);
    app.http_latency.render(
        "recmv_http_request_duration_seconds",
        "HTTP request latency by route and status.",
        &mut out,
    );
    let mut resp = out.into_response();
    resp.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
    );
    Ok(resp)
}

pub async fn openapi() -> Response {
    let mut resp = SPEC.into_response();
    resp.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static("application/yaml"));
    resp
}
