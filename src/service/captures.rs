//! Capture uploads: the body streams to the store's scratch area (hashed as it goes), is validated by the
//! capture loader and the capture check off the async runtime, then stored under its content hash; any
//! failure leaves nothing. The preview draws a stored capture's contact sheet.
//! Deleting a capture takes its finished jobs along and frees its file once no tenant's capture shares it.

use axum::body::Body;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use sha2::{Digest, Sha256};

use super::AppState;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiPath, Tenant};
use crate::capture::{self, CaptureError, Limits};
use crate::check::{self, CheckOptions, SheetOptions};
use crate::jobs::hex;
use crate::store::{CaptureDeletion, CaptureRecord, now_ms, rfc3339};

/// Media types an archive may be sent as; the format itself is read from the first bytes.
const ACCEPTED: [&str; 6] = [
    "application/zip",
    "application/x-zip-compressed",
    "application/gzip",
    "application/x-gzip",
    "application/x-tar+gzip",
    "application/octet-stream",
];

pub fn view(c: &CaptureRecord) -> serde_json::Value {
    serde_json::json!({
        "id": c.id,
        "sha256": c.sha256,
        "bytes": c.bytes,
        "format": c.format,
        "created_at": rfc3339(c.created_at),
        "summary": c.summary,
    })
}

/// The capture id of some content for a tenant: the same bytes always give the same id, and tenants
/// never share one (an id says nothing about another tenant's uploads).
fn capture_id(tenant: &str, sha256: &str) -> String {
    let d = Sha256::digest(format!("{tenant}\n{sha256}").as_bytes());
    format!("cap_{}", &hex(&d)[..32])
}

/// Reads and discards what is left of a refused upload, up to a bound, so a client still sending gets
/// the 413 answer instead of a broken pipe; past the bound the connection is simply closed.
async fn drain(stream: &mut axum::body::BodyDataStream, limit: u64) {
    let bound = limit.saturating_mul(4).clamp(1 << 20, 256 << 20);
    let mut seen: u64 = 0;
    while let Some(Ok(chunk)) = stream.next().await {
        seen += chunk.len() as u64;
        if seen > bound {
            break;
        }
    }
}

pub async fn create(
    State(app): State<AppState>,
    tenant: Tenant,
    headers: HeaderMap,
    body: Body,
) -> ApiResult<Response> {
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let essence = ct.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    if !ACCEPTED.contains(&essence.as_str()) {
        return Err(ApiError::UnsupportedMediaType(format!(
            "send the capture archive as application/zip or application/gzip (a .tar.gz), not {:?}",
            if ct.is_empty() { "nothing" } else { ct }
        )));
    }
    let limit = app.config.max_upload_bytes;
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    let mut stream = body.into_data_stream();
    if declared.is_some_and(|n| n > limit) {
        drain(&mut stream, limit).await;
        return Err(ApiError::PayloadTooLarge(limit));
    }

    // The scratch file goes when the handle drops, whichever way this ends.
    let mut staging = app.files.stage().await?;
    let mut hasher = Sha256::new();
    let mut total: u64 = 0;
    let mut head: Vec<u8> = Vec::with_capacity(4);
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(|e| ApiError::BadRequest(format!("the upload was interrupted: {e}")))?;
        total += chunk.len() as u64;
        if total > limit {
            drain(&mut stream, limit).await;
            return Err(ApiError::PayloadTooLarge(limit));
        }
        if head.len() < 4 {
            let take = (4 - head.len()).min(chunk.len());
            head.extend_from_slice(&chunk[..take]);
        }
        hasher.update(&chunk);
        staging.write(&chunk).await?;
    }
    let upload = staging.finish().await?;
    let format = match head.as_slice() {
        [b'P', b'K', 3, 4] | [b'P', b'K', 5, 6] => "zip",
        [0x1f, 0x8b, ..] => "tar.gz",
        _ => {
            return Err(ApiError::Capture(CaptureError::UnreadableArchive {
                path: "upload".into(),
                reason: if total == 0 {
                    "the body is empty".into()
                } else {
                    "not a zip or gzip-compressed tar (checked by content)".into()
                },
            }));
        }
    };
    let sha256 = hex(&hasher.finalize());
    let id = capture_id(&tenant.0, &sha256);
    if let Some(existing) = app.store.get_capture(&tenant.0, &id).await? {
        return Ok(respond(StatusCode::OK, &existing));
    }

    let limits = Limits {
        max_total_bytes: app.config.max_capture_bytes,
        ..Limits::default()
    };
    let pool = app.validation_pool.clone();
    let body = app.body.clone();
    let (summary, upload) = tokio::task::spawn_blocking(move || {
        let summary = pool.install(|| -> ApiResult<serde_json::Value> {
            let capture =
                capture::load(upload.path(), &limits).map_err(|e| ApiError::Capture(as_upload(e)))?;
            let summary = capture::summarize(&capture);
            let report = check::check(&capture, &body, &CheckOptions::default())?;
            let mut summary =
                serde_json::to_value(&summary).map_err(|e| ApiError::Internal(e.to_string()))?;
            summary["body_agreement"] = serde_json::to_value(&report.body_agreement)
                .map_err(|e| ApiError::Internal(e.to_string()))?;
            Ok(summary)
        });
        (summary, upload)
    })
    .await
    .map_err(|e| ApiError::Internal(format!("validation task: {e}")))?;
    let summary = summary?;

    // Held until the row is in: a delete of the last other capture of these bytes must not take the object.
    let _held = app.files.capture_lock().lock().await;
    let adopted = app.files.put_capture(&upload, &sha256, format).await?;
    drop(upload);
    let record = CaptureRecord {
        id,
        tenant: tenant.0.clone(),
        sha256: sha256.clone(),
        format: format.to_string(),
        bytes: total as i64,
        summary,
        created_at: now_ms(),
    };
    match app.store.put_capture(record).await {
        Ok((stored, true)) => Ok(respond(StatusCode::CREATED, &stored)),
        Ok((stored, false)) => Ok(respond(StatusCode::OK, &stored)),
        Err(e) => {
            if adopted && let Err(gone) = app.files.delete_capture(&sha256, format).await {
                tracing::warn!(sha256 = %sha256, error = %gone, "removing an unrecorded capture failed");
            }
            Err(e.into())
        }
    }
}

/// Paths inside problems are the scratch file's; the client knows its upload as "upload".
fn as_upload(e: CaptureError) -> CaptureError {
    match e {
        CaptureError::UnreadableArchive { reason, .. } => CaptureError::UnreadableArchive {
            path: "upload".into(),
            reason,
        },
        other => other,
    }
}

fn respond(status: StatusCode, c: &CaptureRecord) -> Response {
    let mut resp = (status, axum::Json(view(c))).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/captures/{}", c.id)) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    resp
}

pub async fn get_one(
    State(app): State<AppState>,
    tenant: Tenant,
    ApiPath(id): ApiPath<String>,
) -> ApiResult<Response> {
    match app.store.get_capture(&tenant.0, &id).await? {
        Some(c) => Ok(axum::Json(view(&c)).into_response()),
        None => Err(ApiError::NotFound(format!("no capture {id}"))),
    }
}

/// The contact sheet of a stored capture: a few frames, labels coloured, the posed body outlined. Drawn
/// on the validation pool from a scratch copy, so it never takes a running job's cores.
pub async fn preview(
    State(app): State<AppState>,
    tenant: Tenant,
    ApiPath(id): ApiPath<String>,
) -> ApiResult<Response> {
    let Some(record) = app.store.get_capture(&tenant.0, &id).await? else {
        return Err(ApiError::NotFound(format!("no capture {id}")));
    };
    let copy = app.files.capture_copy(&record.sha256, &record.format).await?;
    let limits = Limits {
        max_total_bytes: app.config.max_capture_bytes,
        ..Limits::default()
    };
    let pool = app.validation_pool.clone();
    let body = app.body.clone();
    let png = tokio::task::spawn_blocking(move || {
        pool.install(|| -> ApiResult<Vec<u8>> {
            // Validated at upload; failing now is the server's trouble (changed limits), not the client's.
            let capture = capture::load(copy.path(), &limits)
                .map_err(|e| ApiError::Internal(format!("reloading capture {}: {e}", record.id)))?;
            let sheet = check::contact_sheet(&capture, &body, &SheetOptions::default())?;
            Ok(check::png_bytes(&sheet)?)
        })
    })
    .await
    .map_err(|e| ApiError::Internal(format!("preview task: {e}")))??;
    let mut resp = png.into_response();
    resp.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static("image/png"));
    Ok(resp)
}

pub async fn remove(
    State(app): State<AppState>,
    tenant: Tenant,
    ApiPath(id): ApiPath<String>,
) -> ApiResult<Response> {
    match crate::store::delete_capture(app.store.as_ref(), &app.files, &tenant.0, &id, false).await? {
        CaptureDeletion::Deleted { capture, jobs, .. } => {
            tracing::info!(capture = %capture.id, jobs = jobs.len(), "capture deleted");
            Ok(StatusCode::NO_CONTENT.into_response())
        }
        CaptureDeletion::NotFound => Err(ApiError::NotFound(format!("no capture {id}"))),
        CaptureDeletion::InUse(jobs) => Err(ApiError::CaptureInUse(format!(
            "capture {id} is used by {} queued or running job(s) ({}); cancel or wait for them, then delete",
            jobs.len(),
            jobs.join(", ")
        ))),
    }
}
