//! The webhook outbox as the store keeps it: per-tenant signing secrets, deliveries (one per event a job's
//! webhook asked for, written with the event) and their attempts, behind the `WebhookStore` trait.

use super::{EventRecord, StoreFuture};

/// A delivery taken by one attempt: the attempt number fences what it writes back.
#[derive(Debug, Clone, PartialEq)]
pub struct Delivery {
    /// The `webhook-id`, stable across attempts.
    pub id: String,
    pub job_id: String,
    pub tenant: String,
    pub url: String,
    pub attempt: i64,
    /// The body fixed by an earlier attempt; `None` before the first.
    pub body: Option<Vec<u8>>,
    pub event: EventRecord,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeliveryStatus {
    Pending,
    Delivered,
    Failed,
}

impl DeliveryStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            DeliveryStatus::Pending => "pending",
            DeliveryStatus::Delivered => "delivered",
            DeliveryStatus::Failed => "failed",
        }
    }

    pub fn parse(s: &str) -> Option<DeliveryStatus> {
        [
            DeliveryStatus::Pending,
            DeliveryStatus::Delivered,
            DeliveryStatus::Failed,
        ]
        .into_iter()
        .find(|v| v.as_str() == s)
    }
}

/// What happens to a delivery after an attempt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NextStep {
    Delivered,
    /// Pending again, due at this time (ms).
    RetryAt(i64),
    /// Given up.
    Failed,
}

/// How one attempt ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttemptEnd {
    /// The receiver's HTTP status, when it answered.
    pub status_code: Option<u16>,
    pub error: Option<String>,
    pub next: NextStep,
}

/// One attempt as the API lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttemptRecord {
    pub attempt: i64,
    pub started_at: i64,
    /// `None` while in flight, or when the process stopped during it (then `error` says so).
    pub finished_at: Option<i64>,
    pub status_code: Option<i64>,
    pub error: Option<String>,
}

/// One delivery with its attempts, as the API lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeliveryRecord {
    pub id: String,
    pub event_id: i64,
    pub kind: String,
    pub url: String,
    pub status: DeliveryStatus,
    pub next_attempt_at: i64,
    pub attempts: Vec<AttemptRecord>,
    pub created_at: i64,
    pub updated_at: i64,
}

/// What an attempt that a stopped process left open is recorded as.
pub const INTERRUPTED: &str = "interrupted: the server stopped during the attempt";

/// Secrets and the outbox. Deliveries are created by the job store's event writes, never here.
pub trait WebhookStore: Send + Sync {
    fn webhook_secret<'a>(&'a self, tenant: &'a str) -> StoreFuture<'a, Option<String>>;
    /// Keeps the tenant's secret if it has one, else stores `secret`; answers the kept one and whether
    /// it is the new one.
    fn put_webhook_secret<'a>(
        &'a self,
        tenant: &'a str,
        secret: &'a str,
        now: i64,
    ) -> StoreFuture<'a, (String, bool)>;
    /// Takes the oldest due pending delivery for one attempt, leased until `now + lease_ms`; deliveries
    /// whose `max_attempts` were used up (the last one interrupted) are marked failed instead.
    fn claim_delivery(&self, now: i64, lease_ms: i64, max_attempts: i64)
    -> StoreFuture<'_, Option<Delivery>>;
    /// When the next pending delivery is due, if any is.
    fn next_delivery_at(&self) -> StoreFuture<'_, Option<i64>>;
    /// Fixes the body every later attempt sends; `false` when the attempt no longer holds the delivery.
    fn set_delivery_body<'a>(&'a self, id: &'a str, attempt: i64, body: &'a [u8]) -> StoreFuture<'a, bool>;
    /// Records the attempt's end and the delivery's next step; `false` when a newer attempt holds it.
    fn end_delivery_attempt<'a>(
        &'a self,
        id: &'a str,
        attempt: i64,
        end: AttemptEnd,
        now: i64,
    ) -> StoreFuture<'a, bool>;
    /// A job's deliveries in event order, after the event id `after`, with their attempts.
    fn deliveries<'a>(
        &'a self,
        job_id: &'a str,
        after: i64,
        limit: i64,
    ) -> StoreFuture<'a, Vec<DeliveryRecord>>;
}
