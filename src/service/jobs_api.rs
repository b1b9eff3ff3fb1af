//! Job routes: create (202, Idempotency-Key, optional webhook), list (newest first, cursor, status filter),
//! get, cancel, delete. Handlers validate and enqueue; they never run a stage.

use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::AppState;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiJson, ApiPath, ApiQuery, Tenant, page_limit};
use crate::garment::GarmentType;
use crate::jobs::hex;
use crate::recon::Preset;
use crate::store::{
    CancelOutcome, CaptureRef, CreateOutcome, JobOptions, JobRecord, JobRequest, JobStatus, JobStore, NewJob,
    StoreResult, now_ms, rfc3339,
};

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateJob {
    capture_id: String,
    #[serde(default)]
    garments: Vec<GarmentType>,
    #[serde(default)]
    preset: Preset,
    #[serde(default)]
    threads: Option<u32>,
    #[serde(default)]
    options: JobOptions,
    // Skipped when absent, so the fingerprints of Idempotency-Keys stored before webhooks still match.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    webhook: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    webhook_events: Option<Vec<String>>,
}

const MAX_KEY_LEN: usize = 255;

/// The job as the API (and a webhook's payload) shows it.
pub async fn view(store: &dyn JobStore, job: &JobRecord) -> StoreResult<serde_json::Value> {
    let base = format!("/v1/jobs/{}", job.id);
    let queue_position = if job.status == JobStatus::Queued {
        Some(store.queue_position(job.seq).await?)
    } else {
        None
    };
    let eta_seconds = match (job.status, job.attempt_started_at) {
        (JobStatus::Running, Some(t0)) if job.progress > 0.01 => {
            let elapsed = (now_ms() - t0).max(0) as f64 / 1000.0;
            Some(elapsed * (1.0 - job.progress) / job.progress)
        }
        _ => None,
    };
    let artifacts: Vec<serde_json::Value> = if job.status == JobStatus::Succeeded {
        store
            .artifacts(&job.id)
            .await?
            .into_iter()
            .map(|a| {
                serde_json::json!({
                    "name": a.name,
                    "bytes": a.bytes,
                    "content_type": a.content_type,
                    "sha256": a.sha256,
                    "url": format!("{base}/artifacts/{}", a.name),
                })
            })
            .collect()
    } else {
        Vec::new()
    };
    let stages: Vec<serde_json::Value> = job
        .stage_seconds
        .iter()
        .map(|(s, secs)| serde_json::json!({ "stage": s, "seconds": secs }))
        .collect();
    let r = &job.request;
    let error = match job.status {
        JobStatus::Succeeded => None,
        _ => job.error.as_ref().map(super::error::failure_problem),
    };
    Ok(serde_json::json!({
        "id": job.id,
        "capture_id": job.capture_id,
        "status": job.status.as_str(),
        "garments": r.garments,
        "preset": r.preset,
        "threads": job.threads,
        "options": r.options,
        "webhook": r.webhook.as_ref().map(|w| &w.url),
        "webhook_events": r.webhook.as_ref().map_or(&[][..], |w| &w.events[..]),
        "stage": job.stage,
        "progress": if job.status == JobStatus::Succeeded { 1.0 } else { job.progress },
        "queue_position": queue_position,
        "eta_seconds": eta_seconds,
        "stages": stages,
        "attempt": job.attempt,
        "max_attempts": job.max_attempts,
        "error": error,
        "created_at": rfc3339(job.created_at),
        "started_at": job.attempt_started_at.map(rfc3339),
        "finished_at": job.finished_at.map(rfc3339),
        "updated_at": rfc3339(job.updated_at),
        "artifacts": artifacts,
        "links": {
            "self": base,
            "events": format!("{base}/events"),
            "cancel": format!("{base}/cancel"),
            "deliveries": format!("{base}/deliveries"),
            "result": (job.status == JobStatus::Succeeded).then(|| format!("{base}/result.glb")),
        },
    }))
}

fn idempotency_key(headers: &HeaderMap) -> ApiResult<Option<String>> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    let key = v
        .to_str()
        .map_err(|_| ApiError::BadRequest("Idempotency-Key must be visible ASCII".into()))?
        .trim();
    // The draft sends the key as a structured-field string: accept it quoted or bare.
    let key = key
        .strip_prefix('"')
        .and_then(|k| k.strip_suffix('"'))
        .unwrap_or(key);
    if key.is_empty() || key.len() > MAX_KEY_LEN {
        return Err(ApiError::BadRequest(format!(
            "Idempotency-Key must be 1 to {MAX_KEY_LEN} characters"
        )));
    }
    Ok(Some(key.to_string()))
}

pub async fn create(
    State(app): State<AppState>,
    tenant: Tenant,
    headers: HeaderMap,
    ApiJson(body): ApiJson<CreateJob>,
) -> ApiResult<Response> {
    let key = idempotency_key(&headers)?;
    let budget = app.thread_budget;
    let threads = body
        .threads
        .map(|t| t as usize)
        .unwrap_or(app.config.job_threads.min(budget));
    if threads == 0 || threads > budget {
        return Err(ApiError::Invalid(format!(
            "threads must be between 1 and {budget} (the server's thread budget), not {threads}"
        )));
    }
    let max_attempts = match body.options.max_attempts {
        Some(n) if !(1..=10).contains(&n) => {
            return Err(ApiError::Invalid(format!(
                "options.max_attempts must be between 1 and 10, not {n}"
            )));
        }
        Some(n) => i64::from(n),
        None => app.config.max_attempts,
    };
    let webhook = super::webhooks::requested(
        &app.webhook_policy,
        body.webhook.as_deref(),
        body.webhook_events.as_deref(),
        (app.config.webhook_progress_secs as i64).saturating_mul(1000),
    )?;
    let Some(capture) = app.store.get_capture(&tenant.0, &body.capture_id).await? else {
        return Err(ApiError::UnknownCapture(format!(
            "no capture {:?}; upload one with POST /v1/captures and use the id it answers",
            body.capture_id
        )));
    };
    let listed = capture
        .summary
        .get("garments")
        .and_then(|g| g.as_array())
        .is_some_and(|g| !g.is_empty());
    if body.garments.is_empty() && !listed {
        return Err(ApiError::Invalid(
            "garments: the capture lists none, so the job must name them".into(),
        ));
    }
    let fingerprint = hex(&Sha256::digest(
        serde_json::to_vec(&body).map_err(|e| ApiError::Internal(e.to_string()))?,
    ));
    let stored = JobRequest::new(
        CaptureRef {
            sha256: capture.sha256.clone(),
            format: capture.format.clone(),
        },
        body.garments.clone(),
        body.preset,
        body.options.clone(),
    )
    .with_webhook(webhook);
    let new = NewJob {
        id: uuid::Uuid::new_v4().simple().to_string(),
        tenant: tenant.0.clone(),
        capture_id: capture.id.clone(),
        request: stored,
        threads: threads as i64,
        max_attempts,
        now: now_ms(),
    };
    let (job, replayed) = match app.store.create_job(new, key.map(|k| (k, fingerprint))).await? {
        CreateOutcome::Created(j) => (j, false),
        CreateOutcome::Replayed(j) => (j, true),
        CreateOutcome::KeyReused => return Err(ApiError::IdempotencyKeyReused),
        CreateOutcome::NoCapture => {
            return Err(ApiError::UnknownCapture(format!(
                "capture {:?} was deleted while the job was being created",
                capture.id
            )));
        }
    };
    if !replayed {
        tracing::info!(job = %job.id, capture = %job.capture_id, threads, "job queued");
        app.jobs.announce(crate::jobs::Notice::Events {
            job_id: job.id.clone(),
        });
        app.jobs.wake();
    }
    let body = view(app.store.as_ref(), &job).await?;
    let mut resp = (StatusCode::ACCEPTED, axum::Json(body)).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/jobs/{}", job.id)) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    if replayed {
        resp.headers_mut()
            .insert("idempotent-replayed", HeaderValue::from_static("true"));
    }
    Ok(resp)
}

#[derive(Debug, Deserialize)]
pub struct ListQuery {
    status: Option<String>,
    limit: Option<String>,
    cursor: Option<String>,
}

pub async fn list(
    State(app): State<AppState>,
    tenant: Tenant,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> ApiResult<Response> {
    let status = q
        .status
        .as_deref()
        .map(|s| s.parse::<JobStatus>())
        .transpose()
        .map_err(|e| ApiError::BadRequest(format!("status: {e}")))?;
    let limit = page_limit(q.limit.as_deref(), 20)?;
    let before =
        match q.cursor.as_deref() {
            None => None,
            Some(c) => Some(c.parse::<i64>().ok().filter(|n| *n > 0).ok_or_else(|| {
                ApiError::BadRequest(format!("cursor {c:?} is not one this server gave out"))
            })?),
        };
    let jobs = app.store.list_jobs(&tenant.0, status, before, limit).await?;
    let next = (jobs.len() as i64 == limit)
        .then(|| jobs.last().map(|j| j.seq.to_string()))
        .flatten();
    let mut items = Vec::with_capacity(jobs.len());
    for j in &jobs {
        items.push(view(app.store.as_ref(), j).await?);
    }
    Ok(axum::Json(serde_json::json!({ "jobs": items, "next_cursor": next })).into_response())
}

async fn load(app: &AppState, tenant: &Tenant, id: &str) -> ApiResult<JobRecord> {
    app.store
        .get_job(&tenant.0, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no job {id}")))
}

pub async fn get_one(
    State(app): State<AppState>,
    tenant: Tenant,
    ApiPath(id): ApiPath<String>,
) -> ApiResult<Response> {
    let job = load(&app, &tenant, &id).await?;
    Ok(axum::Json(view(app.store.as_ref(), &job).await?).into_response())
}

pub async fn cancel(
    State(app): State<AppState>,
    tenant: Tenant,
    ApiPath(id): ApiPath<String>,
) -> ApiResult<Response> {
    let job = match app.store.cancel_job(&tenant.0, &id, now_ms()).await? {
        CancelOutcome::NotFound => return Err(ApiError::NotFound(format!("no job {id}"))),
        CancelOutcome::Finished(j) => {
            return Err(ApiError::JobFinished(format!(
                "job {id} is already {}; there is nothing to cancel",
                j.status
            )));
        }
        CancelOutcome::Cancelled(j, _) => {
            app.jobs
                .announce(crate::jobs::Notice::Events { job_id: id.clone() });
            j
        }
        CancelOutcome::Requested(j) => {
            // In this process the pipeline stops now; a worker elsewhere sees the flag at its heartbeat.
            app.jobs.cancel_local(&id);
            j
        }
    };
    Ok((
        StatusCode::ACCEPTED,
        axum::Json(view(app.store.as_ref(), &job).await?),
    )
        .into_response())
}

pub async fn remove(
    State(app): State<AppState>,
    tenant: Tenant,
    ApiPath(id): ApiPath<String>,
) -> ApiResult<Response> {
    if app.jobs.delete(&tenant.0, &id).await? {
        Ok(StatusCode::NO_CONTENT.into_response())
    } else {
        Err(ApiError::NotFound(format!("no job {id}")))
    }
}
