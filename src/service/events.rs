//! A job's events as Server-Sent Events: replayed from the event table after Last-Event-ID, then followed
//! live; every event carries its table id, and the terminal event ends the stream.

use std::collections::VecDeque;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::State;
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::stream::{self, Stream};
use serde::Deserialize;
use tokio::sync::broadcast::{self, error::RecvError};

use super::AppState;
use super::error::{ApiError, ApiResult};
use super::extract::{ApiPath, ApiQuery, Tenant};
use crate::jobs::Notice;
use crate::store::{EventRecord, JobStore, rfc3339};

/// Events read from the table per query.
const PAGE: i64 = 500;
/// A follower also looks at the table this often, for events written by another process whose
/// announcement (in process, or LISTEN/NOTIFY on PostgreSQL) it missed.
const POLL: Duration = Duration::from_secs(5);

#[derive(Debug, Deserialize)]
pub struct FollowQuery {
    /// For clients that cannot set Last-Event-ID (it wins when both are given).
    last_event_id: Option<String>,
}

pub async fn follow(
    State(app): State<AppState>,
    tenant: Tenant,
    headers: HeaderMap,
    ApiPath(id): ApiPath<String>,
    ApiQuery(q): ApiQuery<FollowQuery>,
) -> ApiResult<Response> {
    let last = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
        .or(q.last_event_id);
    let last = match last.as_deref().map(str::trim) {
        None | Some("") => 0,
        Some(s) => s.parse::<i64>().ok().filter(|n| *n >= 0).ok_or_else(|| {
            ApiError::BadRequest(format!("Last-Event-ID {s:?} is not an event id of this server"))
        })?,
    };
    if app.store.get_job(&tenant.0, &id).await?.is_none() {
        return Err(ApiError::NotFound(format!("no job {id}")));
    }
    // Subscribe before the first read so nothing written in between is missed.
    let rx = app.jobs.subscribe();
    let state = Follower {
        store: app.store.clone(),
        rx,
        job_id: id,
        last,
        pending: VecDeque::new(),
        read: true,
        done: false,
    };
    let keepalive = KeepAlive::new()
        .interval(Duration::from_secs(app.config.sse_keepalive_secs.max(1)))
        .text("keep-alive");
    Ok(Sse::new(events(state)).keep_alive(keepalive).into_response())
}

struct Follower {
    store: Arc<dyn JobStore>,
    rx: broadcast::Receiver<Notice>,
    job_id: String,
    last: i64,
    pending: VecDeque<EventRecord>,
    /// The table may have events after `last`.
    read: bool,
    done: bool,
}

/// An event as clients see it: SSE's `data:`, and the core of a webhook's payload.
pub fn event_json(e: &EventRecord) -> serde_json::Value {
    serde_json::json!({
        "id": e.id,
        "job_id": e.job_id,
        "attempt": e.attempt,
        "kind": e.kind,
        "data": super::error::event_data(&e.data),
        "created_at": rfc3339(e.created_at),
    })
}

fn sse_event(e: &EventRecord) -> Event {
    Event::default()
        .id(e.id.to_string())
        .event(e.kind.clone())
        .data(event_json(e).to_string())
}

fn events(state: Follower) -> impl Stream<Item = Result<Event, Infallible>> {
    stream::unfold(state, |mut s| async move {
        loop {
            if let Some(e) = s.pending.pop_front() {
                s.last = e.id;
                if e.kind == "terminal" {
                    s.done = true;
                    s.pending.clear();
                }
                return Some((Ok(sse_event(&e)), s));
            }
            if s.done {
                return None;
            }
            if s.read {
                match s.store.events_after(&s.job_id, s.last, PAGE).await {
                    Ok(page) => {
                        s.read = page.len() as i64 == PAGE;
                        s.pending.extend(page);
                    }
                    Err(e) => {
                        tracing::error!(job = %s.job_id, error = %e, "reading events failed; closing the stream");
                        return None;
                    }
                }
                continue;
            }
            match tokio::time::timeout(POLL, s.rx.recv()).await {
                Ok(Ok(Notice::Events { job_id })) if job_id == s.job_id => s.read = true,
                Ok(Ok(Notice::Deleted { job_id })) if job_id == s.job_id => return None,
                Ok(Ok(Notice::Resync)) => s.read = true,
                Ok(Ok(_)) => {}
                // Too far behind to know what was announced: the table knows.
                Ok(Err(RecvError::Lagged(_))) => s.read = true,
                Ok(Err(RecvError::Closed)) => return None,
                Err(_) => s.read = true,
            }
        }
    })
}
