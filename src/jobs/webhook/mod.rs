//! Webhook deliveries: a dispatcher claims due rows of the outbox and sends each, signed with its tenant's
//! secret, on a bounded number of tasks; every attempt's end is written back, fenced by its number.
//!
//! The parts: `sign` (Standard Webhooks secrets and signatures), `target` (which URLs and addresses may be
//! called), `send` (one POST), `retry` (what an answer means, and when to try again). The body of a
//! delivery is made by the layer above through [`Payloads`] the first time it is sent, then kept, so every
//! retry (also after a restart) sends the same bytes under the same `webhook-id`.

pub mod retry;
pub mod send;
pub mod sign;
pub mod target;

use std::collections::HashMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{Notify, Semaphore, broadcast};

use super::Notice;
use crate::store::{AttemptEnd, Delivery, NextStep, StoreError, WebhookStore, now_ms};
use retry::{Backoff, Verdict};
use send::{Outcome, Signed};
pub use sign::{Secret, SecretError};
pub use target::{Net, TargetError, TargetPolicy};

#[derive(Debug, Clone)]
pub struct WebhookConfig {
    pub policy: TargetPolicy,
    /// Connect and whole-request timeout of one attempt.
    pub timeout: Duration,
    /// Attempts before a delivery is given up and marked failed.
    pub max_attempts: i64,
    pub backoff: Backoff,
    /// Deliveries in flight at once.
    pub concurrency: usize,
    /// An idle dispatcher looks at the outbox at least this often (rows written by another process).
    pub poll: Duration,
}

pub type PayloadFuture<'a> = Pin<Box<dyn Future<Output = Result<Option<Vec<u8>>, StoreError>> + Send + 'a>>;

/// Makes a delivery's body; the service shapes it, this layer only sends bytes.
pub trait Payloads: Send + Sync {
    /// The body of the delivery's first attempt; `None` when its job is gone.
    fn body<'a>(&'a self, delivery: &'a Delivery) -> PayloadFuture<'a>;
}

#[derive(Debug, thiserror::Error)]
#[error("setting up the webhook client: {0}")]
pub struct ClientError(#[from] reqwest::Error);

pub struct Deliveries {
    store: Arc<dyn WebhookStore>,
    payloads: Arc<dyn Payloads>,
    /// Tenants' secrets known at start; others are looked up in the store.
    secrets: HashMap<String, Secret>,
    client: reqwest::Client,
    config: WebhookConfig,
    /// A delivery ended: the dispatcher's idea of the next due time may be stale.
    wake: Notify,
}

fn give_up(error: impl ToString) -> AttemptEnd {
    AttemptEnd {
        status_code: None,
        error: Some(error.to_string()),
        next: NextStep::Failed,
    }
}

impl Deliveries {
    pub fn new(
        store: Arc<dyn WebhookStore>,
        payloads: Arc<dyn Payloads>,
        secrets: HashMap<String, Secret>,
        config: WebhookConfig,
    ) -> Result<Arc<Deliveries>, ClientError> {
        let client = send::client(Arc::new(config.policy.clone()), config.timeout)?;
        Ok(Arc::new(Deliveries {
            store,
            payloads,
            secrets,
            client,
            config,
            wake: Notify::new(),
        }))
    }

    /// Starts the dispatcher; `notices` (the job events' announcements) wake it when events are written.
    pub fn start(self: &Arc<Self>, notices: broadcast::Receiver<Notice>) {
        let me = self.clone();
        tokio::spawn(async move { me.dispatch(notices).await });
    }

    /// An attempt in flight holds its delivery this long; a stopped process's attempt is retried after.
    fn lease_ms(&self) -> i64 {
        (self.config.timeout.as_millis() as i64).saturating_mul(2) + 1000
    }

    async fn dispatch(self: Arc<Self>, mut notices: broadcast::Receiver<Notice>) {
        let slots = Arc::new(Semaphore::new(self.config.concurrency.max(1)));
        loop {
            let Ok(slot) = slots.clone().acquire_owned().await else {
                return;
            };
            let claimed = self
                .store
                .claim_delivery(now_ms(), self.lease_ms(), self.config.max_attempts)
                .await;
            match claimed {
                Ok(Some(d)) => {
                    let me = self.clone();
                    tokio::spawn(async move {
                        me.deliver(d).await;
                        drop(slot);
                    });
                }
                Ok(None) => {
                    drop(slot);
                    self.idle(&mut notices).await;
                }
                Err(e) => {
                    drop(slot);
                    tracing::error!(error = %e, "claiming a webhook delivery failed");
                    tokio::time::sleep(self.config.poll).await;
                }
            }
        }
    }

    /// Waits until the next delivery is due, an event is written or a delivery ends.
    async fn idle(&self, notices: &mut broadcast::Receiver<Notice>) {
        let poll = self.config.poll.as_millis() as i64;
        let wait = match self.store.next_delivery_at().await {
            Ok(Some(at)) => (at - now_ms()).clamp(10, poll),
            _ => poll,
        };
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(wait as u64)) => {}
            _ = self.wake.notified() => {}
            r = notices.recv() => {
                if matches!(r, Err(broadcast::error::RecvError::Closed)) {
                    tokio::time::sleep(self.config.poll).await;
                }
            }
        }
    }

    async fn deliver(&self, d: Delivery) {
        let end = self.attempt(&d).await;
        if let Some(e) = &end.error {
            tracing::warn!(delivery = %d.id, job = %d.job_id, attempt = d.attempt, error = %e, "webhook attempt failed");
        }
        match self
            .store
            .end_delivery_attempt(&d.id, d.attempt, end, now_ms())
            .await
        {
            Ok(true) => {}
            Ok(false) => {
                tracing::warn!(delivery = %d.id, attempt = d.attempt, "a newer attempt holds the delivery")
            }
            Err(e) => tracing::error!(delivery = %d.id, error = %e, "recording a webhook attempt failed"),
        }
        self.wake.notify_one();
    }

    async fn attempt(&self, d: &Delivery) -> AttemptEnd {
        // The policy may be stricter than when the job was created: check again before every attempt.
        if let Err(e) = self.config.policy.check_url(&d.url) {
            return give_up(e);
        }
        let Some(secret) = self.secret(&d.tenant).await else {
            return give_up(format!("tenant {:?} has no webhook secret", d.tenant));
        };
        let body = match self.body(d).await {
            Ok(Some(b)) => b,
            Ok(None) => return give_up("the job was deleted"),
            Err(e) => return self.judge(d.attempt, Outcome::Failed(format!("making the body: {e}"))),
        };
        let timestamp = now_ms() / 1000;
        let signed = Signed {
            id: &d.id,
            timestamp,
            signature: secret.sign(&d.id, timestamp, &body),
        };
        let outcome = send::post(&self.client, &d.url, &signed, body).await;
        self.judge(d.attempt, outcome)
    }

    async fn secret(&self, tenant: &str) -> Option<Secret> {
        if let Some(s) = self.secrets.get(tenant) {
            return Some(s.clone());
        }
        match self.store.webhook_secret(tenant).await {
            Ok(Some(text)) => Secret::parse(&text).ok(),
            Ok(None) => None,
            Err(e) => {
                tracing::error!(tenant, error = %e, "reading a webhook secret failed");
                None
            }
        }
    }

    /// The kept body, or the first attempt's, made now and kept before it is sent.
    async fn body(&self, d: &Delivery) -> Result<Option<Vec<u8>>, StoreError> {
        if let Some(b) = &d.body {
            return Ok(Some(b.clone()));
        }
        let Some(body) = self.payloads.body(d).await? else {
            return Ok(None);
        };
        self.store.set_delivery_body(&d.id, d.attempt, &body).await?;
        Ok(Some(body))
    }

    /// The attempt's record and the delivery's next step.
    fn judge(&self, attempt: i64, outcome: Outcome) -> AttemptEnd {
        let (status_code, error, verdict, retry_after) = match outcome {
            Outcome::Answered { status, retry_after } => {
                let v = retry::verdict(status);
                let error = (v != Verdict::Delivered).then(|| format!("the receiver answered {status}"));
                (Some(status), error, v, retry_after)
            }
            Outcome::Failed(e) => (None, Some(e), Verdict::Retry, None),
            Outcome::Refused(e) => (None, Some(e), Verdict::GiveUp, None),
        };
        let next = match verdict {
            Verdict::Delivered => NextStep::Delivered,
            Verdict::Retry if attempt < self.config.max_attempts => {
                let delay = self
                    .config
                    .backoff
                    .next(attempt, retry::unit_random(), retry_after);
                NextStep::RetryAt(now_ms() + delay.as_millis() as i64)
            }
            Verdict::Retry | Verdict::GiveUp => NextStep::Failed,
        };
        AttemptEnd {
            status_code,
            error,
            next,
        }
    }
}
