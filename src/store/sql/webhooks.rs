//! The webhook outbox over SQL: a delivery row is inserted in the transaction of the event it carries,
//! claimed with a lease fenced by its attempt count, and its attempts are kept for the API.

use sqlx::any::AnyRow;
use sqlx::{Any, Row, Transaction};

use super::{Dialect, SqlStore, event_from_row};
use crate::store::webhooks::{
    AttemptEnd, AttemptRecord, Delivery, DeliveryRecord, DeliveryStatus, INTERRUPTED, NextStep, WebhookStore,
};
use crate::store::{EventRecord, StoreError, StoreFuture, StoreResult};

/// The PostgreSQL advisory lock that serializes delivery claims ("recmv wh" in ASCII).
const CLAIM_LOCK: i64 = 0x7265_636d_7620_7768;

/// Adds the event's delivery when the job's webhook asked for its kind; a progress event only when the
/// job's last progress delivery is older than the webhook's interval. One statement, in the event's
/// transaction, so an event and its delivery are committed (or lost) together.
pub(super) async fn enqueue(
    d: Dialect,
    tx: &mut Transaction<'_, Any>,
    event: &EventRecord,
) -> StoreResult<()> {
    // The same statement in each database's JSON functions and random ids.
    let sql = match d {
        Dialect::Sqlite => {
            "INSERT INTO webhook_delivery (delivery_id, job_id, event_id, tenant, url, kind, status, \
             next_attempt_at, created_at, updated_at) \
             SELECT 'msg_' || lower(hex(randomblob(16))), j.job_id, ?, j.tenant, \
                    json_extract(j.request, '$.webhook.url'), ?, 'pending', ?, ?, ? \
             FROM job j WHERE j.job_id = ? AND json_extract(j.request, '$.webhook.url') IS NOT NULL \
               AND EXISTS (SELECT 1 FROM json_each(j.request, '$.webhook.events') e WHERE e.value = ?) \
               AND (? <> 'progress' OR NOT EXISTS (SELECT 1 FROM webhook_delivery d \
                    WHERE d.job_id = j.job_id AND d.kind = 'progress' \
                      AND d.created_at > ? - json_extract(j.request, '$.webhook.progress_interval_ms')))"
        }
        Dialect::Postgres => {
            "INSERT INTO webhook_delivery (delivery_id, job_id, event_id, tenant, url, kind, status, \
             next_attempt_at, created_at, updated_at) \
             SELECT 'msg_' || replace(gen_random_uuid()::text, '-', ''), j.job_id, ?, j.tenant, \
                    j.request::jsonb -> 'webhook' ->> 'url', ?, 'pending', ?, ?, ? \
             FROM job j WHERE j.job_id = ? AND j.request::jsonb -> 'webhook' ->> 'url' IS NOT NULL \
               AND EXISTS (SELECT 1 FROM jsonb_array_elements_text(j.request::jsonb -> 'webhook' -> 'events') \
                           AS e(value) WHERE e.value = ?) \
               AND (? <> 'progress' OR NOT EXISTS (SELECT 1 FROM webhook_delivery d \
                    WHERE d.job_id = j.job_id AND d.kind = 'progress' \
                      AND d.created_at > ? - (j.request::jsonb -> 'webhook' ->> 'progress_interval_ms')::bigint))"
        }
    };
    sqlx::query(d.sql(sql))
        .bind(event.id)
        .bind(&event.kind)
        .bind(event.created_at)
        .bind(event.created_at)
        .bind(event.created_at)
        .bind(&event.job_id)
        .bind(&event.kind)
        .bind(&event.kind)
        .bind(event.created_at)
        .execute(&mut **tx)
        .await?;
    Ok(())
}

/// The condition that pending delivery `d` is its job's first pending one: a job's deliveries go one at
/// a time, in event order, so a receiver never sees a job's terminal event before its earlier ones.
macro_rules! first_of_its_job {
    () => {
        "NOT EXISTS (SELECT 1 FROM webhook_delivery o WHERE o.job_id = d.job_id AND o.status = 'pending' \
         AND o.event_id < d.event_id)"
    };
}

/// Due deliveries whose last attempt a stopped process left open get it recorded as interrupted; those
/// whose attempts are used up fail.
async fn retire_stale(d: Dialect, tx: &mut Transaction<'_, Any>, now: i64, max: i64) -> StoreResult<()> {
    sqlx::query(d.sql(
        "UPDATE webhook_attempt SET error = ?, updated_at = ? WHERE finished_at IS NULL AND error IS NULL \
         AND delivery_id IN (SELECT delivery_id FROM webhook_delivery \
                             WHERE status = 'pending' AND next_attempt_at <= ?)",
    ))
    .bind(INTERRUPTED)
    .bind(now)
    .bind(now)
    .execute(&mut **tx)
    .await?;
    sqlx::query(d.sql(
        "UPDATE webhook_delivery SET status = 'failed', updated_at = ? \
         WHERE status = 'pending' AND next_attempt_at <= ? AND attempts >= ?",
    ))
    .bind(now)
    .bind(now)
    .bind(max)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// The oldest due delivery that is first of its job, leased to a new attempt.
async fn take_due(
    d: Dialect,
    tx: &mut Transaction<'_, Any>,
    now: i64,
    lease_ms: i64,
) -> StoreResult<Option<AnyRow>> {
    let row = sqlx::query(d.sql(concat!(
        "UPDATE webhook_delivery SET attempts = attempts + 1, next_attempt_at = ?, updated_at = ? \
         WHERE delivery_id = (SELECT delivery_id FROM webhook_delivery d \
                              WHERE status = 'pending' AND next_attempt_at <= ? AND ",
        first_of_its_job!(),
        " ORDER BY next_attempt_at, event_id LIMIT 1) AND status = 'pending' \
         RETURNING delivery_id, job_id, event_id, tenant, url, attempts, body"
    )))
    .bind(now + lease_ms)
    .bind(now)
    .bind(now)
    .fetch_optional(&mut **tx)
    .await?;
    Ok(row)
}

/// Records the start of the attempt `take_due` leased, and reads the event it carries.
async fn start_attempt(
    d: Dialect,
    tx: &mut Transaction<'_, Any>,
    row: &AnyRow,
    now: i64,
) -> StoreResult<Delivery> {
    let id: String = row.try_get("delivery_id")?;
    let attempt: i64 = row.try_get("attempts")?;
    sqlx::query(d.sql(
        "INSERT INTO webhook_attempt (delivery_id, attempt, started_at, created_at, updated_at) \
         VALUES (?, ?, ?, ?, ?)",
    ))
    .bind(&id)
    .bind(attempt)
    .bind(now)
    .bind(now)
    .bind(now)
    .execute(&mut **tx)
    .await?;
    let event = sqlx::query(
        d.sql("SELECT event_id, job_id, attempt, kind, data, created_at FROM job_event WHERE event_id = ?"),
    )
    .bind(row.try_get::<i64, _>("event_id")?)
    .fetch_one(&mut **tx)
    .await?;
    Ok(Delivery {
        id,
        job_id: row.try_get("job_id")?,
        tenant: row.try_get("tenant")?,
        url: row.try_get("url")?,
        attempt,
        body: row.try_get("body")?,
        event: event_from_row(&event)?,
    })
}

fn status_of(s: &str) -> StoreResult<DeliveryStatus> {
    DeliveryStatus::parse(s).ok_or_else(|| StoreError::Corrupt(format!("webhook_delivery.status {s:?}")))
}

impl SqlStore {
    async fn claim_delivery_inner(&self, now: i64, lease_ms: i64, max: i64) -> StoreResult<Option<Delivery>> {
        let d = self.dialect;
        let mut tx = self.pool.begin().await?;
        if d == Dialect::Postgres {
            // Dispatchers on several hosts claim one at a time (a transaction-scoped lock, released at
            // commit), as SQLite's single writer makes them: a claim is a few short statements, and two
            // dispatchers retiring the same stale rows at once could deadlock or lease one delivery twice.
            sqlx::query(d.sql("SELECT pg_advisory_xact_lock(?)::text"))
                .bind(CLAIM_LOCK)
                .execute(&mut *tx)
                .await?;
        }
        retire_stale(d, &mut tx, now, max).await?;
        let delivery = match take_due(d, &mut tx, now, lease_ms).await? {
            Some(row) => Some(start_attempt(d, &mut tx, &row, now).await?),
            None => None,
        };
        tx.commit().await?;
        Ok(delivery)
    }

    async fn end_attempt_inner(
        &self,
        id: &str,
        attempt: i64,
        end: AttemptEnd,
        now: i64,
    ) -> StoreResult<bool> {
        let mut tx = self.pool.begin().await?;
        sqlx::query(self.dialect.sql(
            "UPDATE webhook_attempt SET finished_at = ?, status_code = ?, error = ?, updated_at = ? \
             WHERE delivery_id = ? AND attempt = ? AND finished_at IS NULL",
        ))
        .bind(now)
        .bind(end.status_code.map(i64::from))
        .bind(&end.error)
        .bind(now)
        .bind(id)
        .bind(attempt)
        .execute(&mut *tx)
        .await?;
        let (status, due) = match end.next {
            NextStep::Delivered => (DeliveryStatus::Delivered, now),
            NextStep::RetryAt(at) => (DeliveryStatus::Pending, at),
            NextStep::Failed => (DeliveryStatus::Failed, now),
        };
        let r = sqlx::query(self.dialect.sql(
            "UPDATE webhook_delivery SET status = ?, next_attempt_at = ?, updated_at = ? \
             WHERE delivery_id = ? AND attempts = ? AND status = 'pending'",
        ))
        .bind(status.as_str())
        .bind(due)
        .bind(now)
        .bind(id)
        .bind(attempt)
        .execute(&mut *tx)
        .await?;
        // The attempt's own record stays true even when a newer attempt holds the delivery.
        tx.commit().await?;
        Ok(r.rows_affected() == 1)
    }

    async fn deliveries_inner(
        &self,
        job_id: &str,
        after: i64,
        limit: i64,
    ) -> StoreResult<Vec<DeliveryRecord>> {
        let rows = sqlx::query(self.dialect.sql(
            "SELECT delivery_id, event_id, kind, url, status, next_attempt_at, created_at, updated_at \
             FROM webhook_delivery WHERE job_id = ? AND event_id > ? ORDER BY event_id LIMIT ?",
        ))
        .bind(job_id)
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        for r in &rows {
            let status: String = r.try_get("status")?;
            out.push(DeliveryRecord {
                id: r.try_get("delivery_id")?,
                event_id: r.try_get("event_id")?,
                kind: r.try_get("kind")?,
                url: r.try_get("url")?,
                status: status_of(&status)?,
                next_attempt_at: r.try_get("next_attempt_at")?,
                attempts: Vec::new(),
                created_at: r.try_get("created_at")?,
                updated_at: r.try_get("updated_at")?,
            });
        }
        let (Some(first), Some(last)) = (out.first(), out.last()) else {
            return Ok(out);
        };
        let attempts = sqlx::query(self.dialect.sql(
            "SELECT a.delivery_id, a.attempt, a.started_at, a.finished_at, a.status_code, a.error \
             FROM webhook_attempt a JOIN webhook_delivery d ON d.delivery_id = a.delivery_id \
             WHERE d.job_id = ? AND d.event_id BETWEEN ? AND ? ORDER BY d.event_id, a.attempt",
        ))
        .bind(job_id)
        .bind(first.event_id)
        .bind(last.event_id)
        .fetch_all(&self.pool)
        .await?;
        for a in &attempts {
            let id: String = a.try_get("delivery_id")?;
            if let Some(d) = out.iter_mut().find(|d| d.id == id) {
                d.attempts.push(AttemptRecord {
                    attempt: a.try_get("attempt")?,
                    started_at: a.try_get("started_at")?,
                    finished_at: a.try_get("finished_at")?,
                    status_code: a.try_get("status_code")?,
                    error: a.try_get("error")?,
                });
            }
        }
        Ok(out)
    }
}

impl WebhookStore for SqlStore {
    fn webhook_secret<'a>(&'a self, tenant: &'a str) -> StoreFuture<'a, Option<String>> {
        Box::pin(async move {
            let row = sqlx::query(
                self.dialect
                    .sql("SELECT secret FROM webhook_secret WHERE tenant = ?"),
            )
            .bind(tenant)
            .fetch_optional(&self.pool)
            .await?;
            Ok(row.map(|r| r.try_get("secret")).transpose()?)
        })
    }

    fn put_webhook_secret<'a>(
        &'a self,
        tenant: &'a str,
        secret: &'a str,
        now: i64,
    ) -> StoreFuture<'a, (String, bool)> {
        Box::pin(async move {
            let inserted = sqlx::query(self.dialect.sql(
                "INSERT INTO webhook_secret (tenant, secret, created_at, updated_at) VALUES (?, ?, ?, ?) \
                 ON CONFLICT (tenant) DO NOTHING",
            ))
            .bind(tenant)
            .bind(secret)
            .bind(now)
            .bind(now)
            .execute(&self.pool)
            .await?
            .rows_affected();
            let kept = self
                .webhook_secret(tenant)
                .await?
                .ok_or_else(|| StoreError::Corrupt(format!("webhook_secret of {tenant:?} vanished")))?;
            Ok((kept, inserted == 1))
        })
    }

    fn claim_delivery(
        &self,
        now: i64,
        lease_ms: i64,
        max_attempts: i64,
    ) -> StoreFuture<'_, Option<Delivery>> {
        Box::pin(self.claim_delivery_inner(now, lease_ms, max_attempts))
    }

    fn next_delivery_at(&self) -> StoreFuture<'_, Option<i64>> {
        Box::pin(async move {
            let row = sqlx::query(self.dialect.sql(concat!(
                "SELECT MIN(next_attempt_at) AS t FROM webhook_delivery d WHERE status = 'pending' AND ",
                first_of_its_job!()
            )))
            .fetch_one(&self.pool)
            .await?;
            Ok(row.try_get("t")?)
        })
    }

    fn set_delivery_body<'a>(&'a self, id: &'a str, attempt: i64, body: &'a [u8]) -> StoreFuture<'a, bool> {
        Box::pin(async move {
            let r = sqlx::query(self.dialect.sql(
                "UPDATE webhook_delivery SET body = ?, updated_at = ? \
                 WHERE delivery_id = ? AND attempts = ? AND status = 'pending' AND body IS NULL",
            ))
            .bind(body)
            .bind(crate::store::now_ms())
            .bind(id)
            .bind(attempt)
            .execute(&self.pool)
            .await?;
            Ok(r.rows_affected() == 1)
        })
    }

    fn end_delivery_attempt<'a>(
        &'a self,
        id: &'a str,
        attempt: i64,
        end: AttemptEnd,
        now: i64,
    ) -> StoreFuture<'a, bool> {
        Box::pin(self.end_attempt_inner(id, attempt, end, now))
    }

    fn deliveries<'a>(
        &'a self,
        job_id: &'a str,
        after: i64,
        limit: i64,
    ) -> StoreFuture<'a, Vec<DeliveryRecord>> {
        Box::pin(self.deliveries_inner(job_id, after, limit))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::testing::TestDatabase;
    use crate::store::{
        CaptureRecord, CaptureRef, JobRequest, JobStore, NewJob, WebhookEvent, WebhookRequest,
    };

    /// A store with one job whose webhook asks for `events`, progress at most every 5 s.
    async fn store_with_hook(db: &TestDatabase, events: Vec<WebhookEvent>) -> SqlStore {
        let store = db.open().await;
        let cap = CaptureRecord {
            id: "cap".into(),
            tenant: "t".into(),
            sha256: "00".into(),
            format: "zip".into(),
            bytes: 1,
            summary: serde_json::json!({}),
            created_at: 0,
        };
        store.put_capture(cap).await.unwrap();
        let capture = CaptureRef {
            sha256: "00".into(),
            format: "zip".into(),
        };
        let request = JobRequest::new(capture, vec![], crate::recon::Preset::Preview, Default::default())
            .with_webhook(Some(WebhookRequest {
                url: "https://hooks.example.com/r".into(),
                events,
                progress_interval_ms: 5000,
            }));
        let job = NewJob {
            id: "job".into(),
            tenant: "t".into(),
            capture_id: "cap".into(),
            request,
            threads: 1,
            max_attempts: 1,
            now: 0,
        };
        store.create_job(job, None).await.unwrap();
        store
    }

    async fn kinds(store: &SqlStore) -> Vec<(String, i64)> {
        let rows = store.deliveries("job", 0, 100).await.unwrap();
        rows.into_iter().map(|d| (d.kind, d.created_at)).collect()
    }

    #[tokio::test]
    async fn events_the_webhook_asked_for_get_a_delivery_and_progress_is_thinned() {
        for db in TestDatabase::both().await {
            let store = store_with_hook(&db, vec![WebhookEvent::Progress, WebhookEvent::Terminal]).await;
            let ev = |kind: &'static str, at: i64| {
                let s = store.clone();
                async move {
                    s.append_event("job", 1, kind, serde_json::json!({}), at)
                        .await
                        .unwrap()
                }
            };
            ev("started", 10).await;
            for at in [1000, 2000, 5999, 6001, 7000, 11_002] {
                ev("progress", at).await;
            }
            ev("stage_finished", 12_000).await;
            ev("terminal", 13_000).await;
            let expected: Vec<(String, i64)> = [
                ("progress", 1000),
                ("progress", 6001),
                ("progress", 11_002),
                ("terminal", 13_000),
            ]
            .map(|(k, t)| (k.to_string(), t))
            .into();
            assert_eq!(kinds(&store).await, expected);
            let ids: std::collections::HashSet<String> = store
                .deliveries("job", 0, 100)
                .await
                .unwrap()
                .into_iter()
                .map(|d| d.id)
                .collect();
            assert_eq!(ids.len(), 4);
            assert!(ids.iter().all(|i| i.starts_with("msg_") && i.len() == 36));
        }
    }

    #[tokio::test]
    async fn a_claim_is_fenced_by_its_attempt_and_an_interrupted_one_is_recorded() {
        for db in TestDatabase::both().await {
            let store = store_with_hook(&db, vec![WebhookEvent::Terminal]).await;
            let event = store
                .append_event(
                    "job",
                    1,
                    "terminal",
                    serde_json::json!({ "status": "failed" }),
                    100,
                )
                .await
                .unwrap();
            assert_eq!(store.next_delivery_at().await.unwrap(), Some(100));
            assert_eq!(
                store.claim_delivery(99, 1000, 3).await.unwrap(),
                None,
                "not due yet"
            );
            let first = store.claim_delivery(100, 1000, 3).await.unwrap().unwrap();
            assert_eq!(
                (first.attempt, first.body.as_deref(), &first.event),
                (1, None, &event)
            );
            assert_eq!(store.claim_delivery(500, 1000, 3).await.unwrap(), None, "leased");
            assert!(store.set_delivery_body(&first.id, 1, b"{\"a\":1}").await.unwrap());
            // The process stops mid-attempt; after the lease the delivery is taken again, with the kept body.
            let second = store.claim_delivery(1100, 1000, 3).await.unwrap().unwrap();
            assert_eq!((second.id.as_str(), second.attempt), (first.id.as_str(), 2));
            assert_eq!(second.body.as_deref(), Some(&b"{\"a\":1}"[..]));
            let late = AttemptEnd {
                status_code: Some(200),
                error: None,
                next: NextStep::Delivered,
            };
            assert!(
                !store
                    .end_delivery_attempt(&first.id, 1, late, 1200)
                    .await
                    .unwrap(),
                "fenced"
            );
            let retry = AttemptEnd {
                status_code: Some(503),
                error: Some("busy".into()),
                next: NextStep::RetryAt(5000),
            };
            assert!(
                store
                    .end_delivery_attempt(&first.id, 2, retry, 1300)
                    .await
                    .unwrap()
            );
            assert_eq!(store.next_delivery_at().await.unwrap(), Some(5000));
            let listed = store.deliveries("job", 0, 10).await.unwrap();
            assert_eq!(listed.len(), 1);
            let d = &listed[0];
            assert_eq!((d.status, d.event_id), (DeliveryStatus::Pending, event.id));
            let a: Vec<(i64, Option<i64>, Option<&str>)> = d
                .attempts
                .iter()
                .map(|a| (a.attempt, a.status_code, a.error.as_deref()))
                .collect();
            assert_eq!(a, [(1, Some(200), None), (2, Some(503), Some("busy"))]);
            // Used up: the third attempt is the last one allowed.
            let third = store.claim_delivery(5000, 1000, 3).await.unwrap().unwrap();
            assert_eq!(third.attempt, 3);
            assert_eq!(
                store.claim_delivery(7000, 1000, 3).await.unwrap(),
                None,
                "three attempts, no fourth"
            );
            let d = &store.deliveries("job", 0, 10).await.unwrap()[0];
            assert_eq!(d.status, DeliveryStatus::Failed);
            assert_eq!(d.attempts[2].error.as_deref(), Some(INTERRUPTED));
            assert_eq!(store.next_delivery_at().await.unwrap(), None);
        }
    }

    #[tokio::test]
    async fn a_jobs_deliveries_go_one_at_a_time_in_event_order() {
        for db in TestDatabase::both().await {
            let store = store_with_hook(&db, vec![WebhookEvent::Started, WebhookEvent::Terminal]).await;
            let started = store
                .append_event("job", 1, "started", serde_json::json!({}), 10)
                .await
                .unwrap();
            let terminal = store
                .append_event("job", 1, "terminal", serde_json::json!({}), 20)
                .await
                .unwrap();
            let first = store.claim_delivery(30, 1000, 5).await.unwrap().unwrap();
            assert_eq!(first.event.id, started.id);
            assert_eq!(
                store.claim_delivery(30, 1000, 5).await.unwrap(),
                None,
                "the terminal one waits"
            );
            assert_eq!(
                store.next_delivery_at().await.unwrap(),
                Some(1030),
                "the lease of the first"
            );
            let retry = AttemptEnd {
                status_code: None,
                error: Some("refused".into()),
                next: NextStep::RetryAt(500),
            };
            store.end_delivery_attempt(&first.id, 1, retry, 40).await.unwrap();
            assert_eq!(
                store.claim_delivery(100, 1000, 5).await.unwrap(),
                None,
                "still behind the retry"
            );
            let again = store.claim_delivery(500, 1000, 5).await.unwrap().unwrap();
            assert_eq!(again.event.id, started.id);
            let given_up = AttemptEnd {
                status_code: Some(404),
                error: None,
                next: NextStep::Failed,
            };
            store
                .end_delivery_attempt(&again.id, 2, given_up, 510)
                .await
                .unwrap();
            let next = store.claim_delivery(520, 1000, 5).await.unwrap().unwrap();
            assert_eq!(next.event.id, terminal.id);
        }
    }

    #[tokio::test]
    async fn a_tenant_keeps_its_first_secret() {
        for db in TestDatabase::both().await {
            let store = store_with_hook(&db, vec![]).await;
            assert_eq!(store.webhook_secret("t").await.unwrap(), None);
            assert_eq!(
                store.put_webhook_secret("t", "whsec_a", 1).await.unwrap(),
                ("whsec_a".to_string(), true)
            );
            assert_eq!(
                store.put_webhook_secret("t", "whsec_b", 2).await.unwrap(),
                ("whsec_a".to_string(), false)
            );
            assert_eq!(
                store.webhook_secret("t").await.unwrap().as_deref(),
                Some("whsec_a")
            );
        }
    }
}
