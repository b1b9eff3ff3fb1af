//! Webhooks at the HTTP edge: a job request's `webhook` and `webhook_events` checked, each tenant's secret
//! provisioned at start, the payload a delivery carries (the event as SSE has it, plus the job), deliveries.

use std::collections::HashMap;
use std::sync::Arc;

use axum::extract::State;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;

use super::AppState;
use super::config::ApiKeys;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiPath, ApiQuery, Tenant, page_limit};
use crate::jobs::webhook::{PayloadFuture, Payloads, Secret, SecretError, TargetPolicy};
use crate::store::{
    Delivery, DeliveryRecord, DeliveryStatus, JobStore, StoreError, WebhookEvent, WebhookRequest,
    WebhookStore, now_ms, rfc3339,
};

fn known_events() -> String {
    WebhookEvent::ALL.map(WebhookEvent::as_str).join(", ")
}

/// The job's webhook from the request's fields: a URL the policy lets through and known events (default
/// `terminal`), in the canonical order; errors name the field.
pub fn requested(
    policy: &TargetPolicy,
    url: Option<&str>,
    events: Option<&[String]>,
    progress_interval_ms: i64,
) -> ApiResult<Option<WebhookRequest>> {
    let Some(url) = url else {
        if events.is_some() {
            return Err(ApiError::Invalid(
                "webhook_events: there is no `webhook` to deliver them to".into(),
            ));
        }
        return Ok(None);
    };
    policy
        .check_url(url)
        .map_err(|e| ApiError::Invalid(format!("webhook: {e}")))?;
    let names = events.unwrap_or(&[]);
    if events.is_some() && names.is_empty() {
        return Err(ApiError::Invalid(format!(
            "webhook_events: name at least one of {}, or leave it out for terminal only",
            known_events()
        )));
    }
    let mut chosen = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let e = WebhookEvent::parse(name).ok_or_else(|| {
            ApiError::Invalid(format!(
                "webhook_events[{i}]: {name:?} is not a webhook event; known: {}",
                known_events()
            ))
        })?;
        chosen.push(e);
    }
    let events = match chosen.is_empty() {
        true => vec![WebhookEvent::Terminal],
        false => WebhookEvent::ALL
            .into_iter()
            .filter(|e| chosen.contains(e))
            .collect(),
    };
    Ok(Some(WebhookRequest {
        url: url.to_string(),
        events,
        progress_interval_ms,
    }))
}

#[derive(Debug, thiserror::Error)]
pub enum SecretsError {
    #[error("{0}")]
    Secret(#[from] SecretError),
    #[error("storing a webhook secret: {0}")]
    Store(#[from] StoreError),
}

/// Every tenant's secret: the key file's, else the one stored before, else a new one, stored and printed
/// on standard output this once (the operator hands it to the tenant, or writes it into the key file).
pub async fn secrets(
    store: &dyn WebhookStore,
    keys: Option<&ApiKeys>,
) -> Result<HashMap<String, Secret>, SecretsError> {
    let tenants = keys.map_or_else(|| vec!["default".to_string()], ApiKeys::tenants);
    let mut out = HashMap::new();
    for tenant in tenants {
        if let Some(s) = keys.and_then(|k| k.secret(&tenant)) {
            out.insert(tenant, s.clone());
            continue;
        }
        let fresh = Secret::generate()?.encode();
        let (kept, new) = store.put_webhook_secret(&tenant, &fresh, now_ms()).await?;
        if new {
            println!("recmv webhook secret for tenant {tenant}: {kept} (shown once)");
        }
        out.insert(tenant, Secret::parse(&kept)?);
    }
    Ok(out)
}

/// A delivery's body: the event as SSE carries it, with the job as `GET /v1/jobs/{id}` shows it.
pub struct JobPayloads(pub Arc<dyn JobStore>);

impl Payloads for JobPayloads {
    fn body<'a>(&'a self, d: &'a Delivery) -> PayloadFuture<'a> {
        Box::pin(async move {
            let Some(job) = self.0.get_job(&d.tenant, &d.job_id).await? else {
                return Ok(None);
            };
            let mut payload = super::events::event_json(&d.event);
            payload["job"] = super::jobs_api::view(self.0.as_ref(), &job).await?;
            Ok(Some(payload.to_string().into_bytes()))
        })
    }
}

#[derive(Debug, Deserialize)]
pub struct ListQuery {
    after: Option<String>,
    limit: Option<String>,
}

fn delivery_json(d: &DeliveryRecord) -> serde_json::Value {
    let attempts: Vec<serde_json::Value> = d
        .attempts
        .iter()
        .map(|a| {
            serde_json::json!({
                "attempt": a.attempt,
                "started_at": rfc3339(a.started_at),
                "finished_at": a.finished_at.map(rfc3339),
                "status_code": a.status_code,
                "error": a.error,
            })
        })
        .collect();
    serde_json::json!({
        "id": d.id,
        "event_id": d.event_id,
        "kind": d.kind,
        "url": d.url,
        "status": d.status.as_str(),
        "next_attempt_at": (d.status == DeliveryStatus::Pending).then(|| rfc3339(d.next_attempt_at)),
        "attempts": attempts,
        "created_at": rfc3339(d.created_at),
        "updated_at": rfc3339(d.updated_at),
    })
}

fn list_params(q: &ListQuery) -> ApiResult<(i64, i64)> {
    let limit = page_limit(q.limit.as_deref(), 100)?;
    let after =
        match q.after.as_deref() {
            None => 0,
            Some(s) => s.parse::<i64>().ok().filter(|n| *n >= 0).ok_or_else(|| {
                ApiError::BadRequest(format!("after {s:?} is not an event id of this server"))
            })?,
        };
    Ok((after, limit))
}

/// `GET /v1/jobs/{id}/deliveries`: the job's deliveries in event order, each with its attempts.
pub async fn list(
    State(app): State<AppState>,
    tenant: Tenant,
    ApiPath(id): ApiPath<String>,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> ApiResult<Response> {
    let (after, limit) = list_params(&q)?;
    if app.store.get_job(&tenant.0, &id).await?.is_none() {
        return Err(ApiError::NotFound(format!("no job {id}")));
    }
    let page = app.hooks.deliveries(&id, after, limit).await?;
    let next = (page.len() as i64 == limit)
        .then(|| page.last().map(|d| d.event_id.to_string()))
        .flatten();
    let items: Vec<serde_json::Value> = page.iter().map(delivery_json).collect();
    Ok(axum::Json(serde_json::json!({ "deliveries": items, "next_cursor": next })).into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detail(r: ApiResult<Option<WebhookRequest>>) -> String {
        match r {
            Err(ApiError::Invalid(d)) => d,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn webhook_fields_are_checked_by_name() {
        let p = TargetPolicy::default();
        let url = Some("https://hooks.example.com/r");
        assert_eq!(requested(&p, None, None, 5000).unwrap(), None);
        let w = requested(&p, url, None, 5000).unwrap().unwrap();
        assert_eq!(
            (w.events, w.progress_interval_ms),
            (vec![WebhookEvent::Terminal], 5000)
        );
        let names = ["terminal", "started", "progress", "started"].map(String::from);
        let w = requested(&p, url, Some(&names[..]), 1).unwrap().unwrap();
        assert_eq!(
            w.events,
            [
                WebhookEvent::Started,
                WebhookEvent::Progress,
                WebhookEvent::Terminal
            ]
        );
        let d = detail(requested(&p, None, Some(&names[..]), 1));
        assert!(d.starts_with("webhook_events:"), "{d}");
        let d = detail(requested(&p, url, Some(&[][..]), 1));
        assert!(d.starts_with("webhook_events: name at least one"), "{d}");
        let bad = ["terminal", "queued"].map(String::from);
        let d = detail(requested(&p, url, Some(&bad[..]), 1));
        assert!(d.starts_with("webhook_events[1]: \"queued\""), "{d}");
        let d = detail(requested(&p, Some("http://10.0.0.1/x"), None, 1));
        assert!(d.starts_with("webhook: the scheme must be https"), "{d}");
        let d = detail(requested(&p, Some("https://10.0.0.1/x"), None, 1));
        assert!(d.contains("10.0.0.1, a private address"), "{d}");
    }
}
