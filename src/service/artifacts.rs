//! Artifact downloads of succeeded jobs, streamed from the published attempt's objects, with a strong
//! ETag (the content's sha256), If-None-Match, single byte ranges and the artifact's media type.

use axum::body::Body;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::AppState;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiPath, Tenant};
use crate::store::JobStatus;

pub async fn result_glb(
    State(app): State<AppState>,
    tenant: Tenant,
    headers: HeaderMap,
    ApiPath(id): ApiPath<String>,
) -> ApiResult<Response> {
    serve(&app, &tenant, &headers, &id, "result.glb").await
}

pub async fn one(
    State(app): State<AppState>,
    tenant: Tenant,
    headers: HeaderMap,
    ApiPath((id, name)): ApiPath<(String, String)>,
) -> ApiResult<Response> {
    serve(&app, &tenant, &headers, &id, &name).await
}

/// A parsed `Range: bytes=...` of one range, resolved against the length.
fn parse_range(value: &str, len: u64) -> Option<Result<(u64, u64), ()>> {
    let spec = value.trim().strip_prefix("bytes=")?;
    // Several ranges would need multipart/byteranges; answering the whole file is allowed instead.
    if spec.contains(',') {
        return None;
    }
    let (a, b) = spec.split_once('-')?;
    let (a, b) = (a.trim(), b.trim());
    let range = match (a.is_empty(), b.is_empty()) {
        (true, true) => return None,
        (true, false) => {
            let n: u64 = b.parse().ok()?;
            if n == 0 || len == 0 {
                return Some(Err(()));
            }
            (len.saturating_sub(n), len - 1)
        }
        (false, _) => {
            let start: u64 = a.parse().ok()?;
            let end: Option<u64> = if b.is_empty() { None } else { Some(b.parse().ok()?) };
            if end.is_some_and(|e| e < start) {
                return None;
            }
            if start >= len {
                return Some(Err(()));
            }
            let end = end.unwrap_or(len - 1);
            (start, end.min(len - 1))
        }
    };
    Some(Ok(range))
}

async fn serve(
    app: &AppState,
    tenant: &Tenant,
    headers: &HeaderMap,
    id: &str,
    name: &str,
) -> ApiResult<Response> {
    let job = app
        .store
        .get_job(&tenant.0, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no job {id}")))?;
    let attempt = match (job.status, job.published_attempt) {
        (JobStatus::Succeeded, Some(a)) => a,
        (status, _) => {
            return Err(ApiError::ArtifactNotReady(format!(
                "job {id} is {status}; artifacts exist once it has succeeded"
            )));
        }
    };
    // Only names the job published are served, so no key from the URL reaches the store.
    let artifact = app
        .store
        .artifacts(id)
        .await?
        .into_iter()
        .find(|a| a.name == name)
        .ok_or_else(|| ApiError::NotFound(format!("job {id} has no artifact {name:?}")))?;
    let etag = format!("\"{}\"", artifact.sha256);
    let mut resp_headers = HeaderMap::new();
    let ct = HeaderValue::from_str(&artifact.content_type)
        .unwrap_or_else(|_| HeaderValue::from_static("application/octet-stream"));
    resp_headers.insert(header::CONTENT_TYPE, ct);
    resp_headers.insert(header::ACCEPT_RANGES, HeaderValue::from_static("bytes"));
    if let Ok(v) = HeaderValue::from_str(&etag) {
        resp_headers.insert(header::ETAG, v);
    }
    resp_headers.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("private, max-age=0, must-revalidate"),
    );
    let file_name = artifact.name.rsplit('/').next().unwrap_or("artifact");
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{file_name}\"")) {
        resp_headers.insert(header::CONTENT_DISPOSITION, v);
    }
    let matches_etag = |v: &str| v.split(',').any(|t| t.trim() == etag || t.trim() == "*");
    if let Some(inm) = headers.get(header::IF_NONE_MATCH).and_then(|v| v.to_str().ok())
        && matches_etag(inm)
    {
        return Ok((StatusCode::NOT_MODIFIED, resp_headers).into_response());
    }
    let len = app.files.artifact_len(id, attempt, &artifact.name).await?;
    // If-Range with another validator means "the whole file": the client's partial copy is stale.
    let if_range_ok = headers
        .get(header::IF_RANGE)
        .and_then(|v| v.to_str().ok())
        .is_none_or(|v| v.trim() == etag);
    let range = headers
        .get(header::RANGE)
        .and_then(|v| v.to_str().ok())
        .filter(|_| if_range_ok)
        .and_then(|v| parse_range(v, len));
    match range {
        Some(Err(())) => Err(ApiError::RangeNotSatisfiable(len)),
        Some(Ok((start, end))) => {
            let stream = app
                .files
                .open_artifact(id, attempt, &artifact.name, Some(start..end + 1))
                .await?;
            if let Ok(v) = HeaderValue::from_str(&format!("bytes {start}-{end}/{len}")) {
                resp_headers.insert(header::CONTENT_RANGE, v);
            }
            resp_headers.insert(header::CONTENT_LENGTH, HeaderValue::from(end - start + 1));
            Ok((
                StatusCode::PARTIAL_CONTENT,
                resp_headers,
                Body::from_stream(stream),
            )
                .into_response())
        }
        None => {
            // A zero-length object has no range to ask for; its body is empty.
            let stream = app.files.open_artifact(id, attempt, &artifact.name, None).await?;
            resp_headers.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
            Ok((StatusCode::OK, resp_headers, Body::from_stream(stream)).into_response())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::parse_range;

    #[test]
    fn ranges() {
        assert_eq!(parse_range("bytes=0-9", 100), Some(Ok((0, 9))));
        assert_eq!(parse_range("bytes=90-", 100), Some(Ok((90, 99))));
        assert_eq!(parse_range("bytes=-10", 100), Some(Ok((90, 99))));
        assert_eq!(parse_range("bytes=50-500", 100), Some(Ok((50, 99))));
        assert_eq!(parse_range("bytes=100-", 100), Some(Err(())));
        assert_eq!(parse_range("bytes=0-1,5-6", 100), None);
        assert_eq!(parse_range("items=0-1", 100), None);
        assert_eq!(parse_range("bytes=9-3", 100), None);
        assert_eq!(parse_range("bytes=110-", 100), Some(Err(())));
    }
}
