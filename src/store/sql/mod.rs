//! The job store over SQL: captures, the queue with its leases and fencing, events, artifacts, on SQLite (WAL)
//! or PostgreSQL through sqlx's `Any`; each queue transition is one statement with its affected rows checked.

mod dialect;
mod webhooks;

use sqlx::any::AnyRow;
use sqlx::{Any, AnyPool, Row, Transaction};

pub use dialect::Dialect;

use super::signals::{self, Signal};
use super::{
    ArtifactRecord, CancelOutcome, CaptureDeletion, CaptureRecord, CreateOutcome, EventRecord, Finish,
    JobFailure, JobRecord, JobRequest, JobStatus, JobStore, NewJob, Reaped, StoreError, StoreFuture,
    StoreResult,
};

#[derive(Clone)]
pub struct SqlStore {
    pool: AnyPool,
    dialect: Dialect,
    /// Where the pool connects; PostgreSQL's listener opens its own connection there.
    url: String,
}

/// `SELECT <every job column> FROM job <tail>` as one literal, because sqlx only takes `&'static str` queries.
macro_rules! job_select {
    ($tail:literal) => {
        concat!(
            "SELECT seq, job_id, tenant, capture_id, status, request, threads, stage, progress, attempt, \
             max_attempts, run_after, lease_owner, heartbeat_at, cancel_requested, stage_seconds, error, \
             published_attempt, created_at, attempt_started_at, finished_at, updated_at FROM job ",
            $tail
        )
    };
}

macro_rules! job_returning {
    ($head:literal) => {
        concat!(
            $head,
            " RETURNING seq, job_id, tenant, capture_id, status, request, threads, stage, progress, attempt, \
             max_attempts, run_after, lease_owner, heartbeat_at, cancel_requested, stage_seconds, error, \
             published_attempt, created_at, attempt_started_at, finished_at, updated_at"
        )
    };
}

impl SqlStore {
    /// Opens the database at `url` (`sqlite://...`, created when missing, or `postgres://...`) and applies
    /// its migrations.
    pub async fn open(url: &str) -> StoreResult<SqlStore> {
        let dialect = Dialect::of_url(url).ok_or_else(|| StoreError::Url(url.to_string()))?;
        let pool = dialect.connect(url).await?;
        Ok(SqlStore {
            pool,
            dialect,
            url: url.to_string(),
        })
    }

    /// Opens (creating it if needed) the SQLite database file at `path`.
    pub async fn open_file(path: &std::path::Path) -> StoreResult<SqlStore> {
        SqlStore::open(&dialect::sqlite_file_url(path)?).await
    }

    pub fn dialect(&self) -> Dialect {
        self.dialect
    }

    /// What other hosts did, as they announce it: on PostgreSQL a listener on the store's notifications;
    /// `None` on SQLite, whose one host announces everything in process.
    pub async fn listen(&self) -> StoreResult<Option<tokio::sync::mpsc::Receiver<Signal>>> {
        match self.dialect {
            Dialect::Sqlite => Ok(None),
            Dialect::Postgres => Ok(Some(signals::listen(&self.url).await?)),
        }
    }
}

fn job_from_row(row: &AnyRow) -> StoreResult<JobRecord> {
    let status: String = row.try_get("status")?;
    let request: String = row.try_get("request")?;
    let stage_seconds: String = row.try_get("stage_seconds")?;
    let error: Option<String> = row.try_get("error")?;
    let corrupt = |what: &str, e: &dyn std::fmt::Display| StoreError::Corrupt(format!("job.{what}: {e}"));
    let stage_seconds: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(&stage_seconds).map_err(|e| corrupt("stage_seconds", &e))?;
    let mut stage_seconds: Vec<(String, f64, f64)> = stage_seconds
        .into_iter()
        .filter_map(|(k, v)| {
            // Each entry is [seconds, finished_at] so the stages list in the order they finished.
            let a = v.as_array()?;
            Some((k, a.first()?.as_f64()?, a.get(1)?.as_f64()?))
        })
        .collect();
    stage_seconds.sort_by(|a, b| a.2.total_cmp(&b.2));
    Ok(JobRecord {
        seq: row.try_get("seq")?,
        id: row.try_get("job_id")?,
        tenant: row.try_get("tenant")?,
        capture_id: row.try_get("capture_id")?,
        status: status.parse().map_err(|e| corrupt("status", &e))?,
        request: JobRequest::decode(&request).map_err(|e| corrupt("request", &e))?,
        threads: row.try_get("threads")?,
        stage: row.try_get("stage")?,
        progress: row.try_get("progress")?,
        attempt: row.try_get("attempt")?,
        max_attempts: row.try_get("max_attempts")?,
        run_after: row.try_get("run_after")?,
        lease_owner: row.try_get("lease_owner")?,
        heartbeat_at: row.try_get("heartbeat_at")?,
        cancel_requested: row.try_get::<i64, _>("cancel_requested")? != 0,
        stage_seconds: stage_seconds.into_iter().map(|(k, s, _)| (k, s)).collect(),
        error: match error {
            Some(e) => {
                let value = serde_json::from_str(&e).map_err(|e| corrupt("error", &e))?;
                Some(JobFailure::from_stored(value).map_err(|e| corrupt("error", &e))?)
            }
            None => None,
        },
        published_attempt: row.try_get("published_attempt")?,
        created_at: row.try_get("created_at")?,
        attempt_started_at: row.try_get("attempt_started_at")?,
        finished_at: row.try_get("finished_at")?,
        updated_at: row.try_get("updated_at")?,
    })
}

fn event_from_row(row: &AnyRow) -> StoreResult<EventRecord> {
    let data: String = row.try_get("data")?;
    Ok(EventRecord {
        id: row.try_get("event_id")?,
        job_id: row.try_get("job_id")?,
        attempt: row.try_get("attempt")?,
        kind: row.try_get("kind")?,
        data: serde_json::from_str(&data).map_err(|e| StoreError::Corrupt(format!("job_event.data: {e}")))?,
        created_at: row.try_get("created_at")?,
    })
}

fn capture_from_row(row: &AnyRow) -> StoreResult<CaptureRecord> {
    let summary: String = row.try_get("summary")?;
    Ok(CaptureRecord {
        id: row.try_get("capture_id")?,
        tenant: row.try_get("tenant")?,
        sha256: row.try_get("sha256")?,
        format: row.try_get("format")?,
        bytes: row.try_get("bytes")?,
        summary: serde_json::from_str(&summary)
            .map_err(|e| StoreError::Corrupt(format!("capture.summary: {e}")))?,
        created_at: row.try_get("created_at")?,
    })
}

async fn insert_event(
    d: Dialect,
    tx: &mut Transaction<'_, Any>,
    job_id: &str,
    attempt: i64,
    kind: &str,
    data: &serde_json::Value,
    now: i64,
) -> StoreResult<EventRecord> {
    let row = sqlx::query(d.sql(
        "INSERT INTO job_event (job_id, attempt, kind, data, created_at) VALUES (?, ?, ?, ?, ?) \
         RETURNING event_id, job_id, attempt, kind, data, created_at",
    ))
    .bind(job_id)
    .bind(attempt)
    .bind(kind)
    .bind(data.to_string())
    .bind(now)
    .fetch_one(&mut **tx)
    .await?;
    let event = event_from_row(&row)?;
    webhooks::enqueue(d, tx, &event).await?;
    if d == Dialect::Postgres {
        // Sent at commit, to every host: API hosts' followers of the job look again, and a job that is
        // queued again wakes the workers.
        signals::notify(&mut **tx, signals::EVENTS, job_id).await?;
        if matches!(kind, "queued" | "retry") {
            signals::notify(&mut **tx, signals::QUEUE, job_id).await?;
        }
    }
    Ok(event)
}

/// A succeeded job's terminal event carries progress 1, the end of the never-decreasing series.
fn terminal_data(status: JobStatus, error: Option<&JobFailure>) -> serde_json::Value {
    let mut data = serde_json::json!({ "status": status.as_str() });
    if status == JobStatus::Succeeded {
        data["progress"] = serde_json::json!(1.0);
    }
    if let Some(e) = error {
        data["error"] = e.to_json();
    }
    data
}

impl SqlStore {
    async fn get_job_any(&self, id: &str) -> StoreResult<Option<JobRecord>> {
        let row = sqlx::query(self.dialect.sql(job_select!("WHERE job_id = ?")))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(job_from_row).transpose()
    }

    async fn create_job_inner(
        &self,
        job: NewJob,
        idempotency: Option<(String, String)>,
    ) -> StoreResult<CreateOutcome> {
        let mut tx = self.pool.begin().await?;
        if let Some((key, fingerprint)) = &idempotency {
            let existing = sqlx::query(
                self.dialect
                    .sql("SELECT fingerprint, job_id FROM idempotency_key WHERE tenant = ? AND key = ?"),
            )
            .bind(&job.tenant)
            .bind(key)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(row) = existing {
                let stored: String = row.try_get("fingerprint")?;
                let job_id: String = row.try_get("job_id")?;
                tx.rollback().await?;
                if &stored != fingerprint {
                    return Ok(CreateOutcome::KeyReused);
                }
                return Ok(match self.get_job_any(&job_id).await? {
                    Some(j) => CreateOutcome::Replayed(j),
                    // The job was deleted; its key went with it (ON DELETE CASCADE), so this is a race.
                    None => CreateOutcome::KeyReused,
                });
            }
        }
        let row = sqlx::query(self.dialect.sql(job_returning!(
            "INSERT INTO job (job_id, tenant, capture_id, status, request, threads, max_attempts, run_after, \
             created_at, updated_at) VALUES (?, ?, ?, 'queued', ?, ?, ?, ?, ?, ?)"
        )))
        .bind(&job.id)
        .bind(&job.tenant)
        .bind(&job.capture_id)
        .bind(job.request.encode())
        .bind(job.threads)
        .bind(job.max_attempts)
        .bind(job.now)
        .bind(job.now)
        .bind(job.now)
        .fetch_one(&mut *tx)
        .await?;
        let record = job_from_row(&row)?;
        if let Some((key, fingerprint)) = &idempotency {
            sqlx::query(self.dialect.sql(
                "INSERT INTO idempotency_key (tenant, key, fingerprint, job_id, created_at, updated_at) \
                 VALUES (?, ?, ?, ?, ?, ?)",
            ))
            .bind(&job.tenant)
            .bind(key)
            .bind(fingerprint)
            .bind(&job.id)
            .bind(job.now)
            .bind(job.now)
            .execute(&mut *tx)
            .await?;
        }
        insert_event(
            self.dialect,
            &mut tx,
            &job.id,
            0,
            "queued",
            &serde_json::json!({ "status": "queued" }),
            job.now,
        )
        .await?;
        tx.commit().await?;
        Ok(CreateOutcome::Created(record))
    }

    async fn cancel_inner(&self, tenant: &str, id: &str, now: i64) -> StoreResult<CancelOutcome> {
        let Some(job) = self.get_job_tenant(tenant, id).await? else {
            return Ok(CancelOutcome::NotFound);
        };
        match job.status {
            JobStatus::Queued => {
                let mut tx = self.pool.begin().await?;
                let row = sqlx::query(self.dialect.sql(job_returning!(
                    "UPDATE job SET status = 'cancelled', finished_at = ?, updated_at = ? \
                     WHERE job_id = ? AND status = 'queued'"
                )))
                .bind(now)
                .bind(now)
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
                match row {
                    Some(row) => {
                        let job = job_from_row(&row)?;
                        let event = insert_event(
                            self.dialect,
                            &mut tx,
                            id,
                            job.attempt,
                            "terminal",
                            &terminal_data(JobStatus::Cancelled, None),
                            now,
                        )
                        .await?;
                        tx.commit().await?;
                        Ok(CancelOutcome::Cancelled(job, event))
                    }
                    None => {
                        // Claimed between the read and the update: cancel it as a running job.
                        tx.rollback().await?;
                        Box::pin(self.cancel_inner(tenant, id, now)).await
                    }
                }
            }
            JobStatus::Running => {
                let row = sqlx::query(self.dialect.sql(job_returning!(
                    "UPDATE job SET cancel_requested = 1, updated_at = ? WHERE job_id = ? AND status = 'running'"
                )))
                .bind(now)
                .bind(id)
                .fetch_optional(&self.pool)
                .await?;
                match row {
                    Some(row) => Ok(CancelOutcome::Requested(job_from_row(&row)?)),
                    None => Box::pin(self.cancel_inner(tenant, id, now)).await,
                }
            }
            _ => Ok(CancelOutcome::Finished(job)),
        }
    }

    async fn get_job_tenant(&self, tenant: &str, id: &str) -> StoreResult<Option<JobRecord>> {
        let row = sqlx::query(self.dialect.sql(job_select!("WHERE job_id = ? AND tenant = ?")))
            .bind(id)
            .bind(tenant)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(job_from_row).transpose()
    }

    async fn finish_inner(
        &self,
        job_id: &str,
        attempt: i64,
        finish: Finish,
        now: i64,
    ) -> StoreResult<Option<Vec<EventRecord>>> {
        let mut tx = self.pool.begin().await?;
        let mut events = Vec::new();
        let (affected, status, error) = match &finish {
            Finish::Succeeded { .. } => {
                let r = sqlx::query(self.dialect.sql(
                    "UPDATE job SET status = 'succeeded', progress = 1, published_attempt = ?, error = NULL, \
                     lease_owner = NULL, finished_at = ?, updated_at = ? \
                     WHERE job_id = ? AND attempt = ? AND status = 'running'",
                ))
                .bind(attempt)
                .bind(now)
                .bind(now)
                .bind(job_id)
                .bind(attempt)
                .execute(&mut *tx)
                .await?;
                (r.rows_affected(), JobStatus::Succeeded, None)
            }
            Finish::Cancelled => {
                let r = sqlx::query(self.dialect.sql(
                    "UPDATE job SET status = 'cancelled', lease_owner = NULL, finished_at = ?, updated_at = ? \
                     WHERE job_id = ? AND attempt = ? AND status = 'running'",
                ))
                .bind(now)
                .bind(now)
                .bind(job_id)
                .bind(attempt)
                .execute(&mut *tx)
                .await?;
                (r.rows_affected(), JobStatus::Cancelled, None)
            }
            Finish::Failed { error } => {
                let r = sqlx::query(self.dialect.sql(
                    "UPDATE job SET status = 'failed', error = ?, lease_owner = NULL, finished_at = ?, \
                     updated_at = ? WHERE job_id = ? AND attempt = ? AND status = 'running'",
                ))
                .bind(error.to_json().to_string())
                .bind(now)
                .bind(now)
                .bind(job_id)
                .bind(attempt)
                .execute(&mut *tx)
                .await?;
                (r.rows_affected(), JobStatus::Failed, Some(error))
            }
            Finish::Retry { error, run_after } => {
                // One statement decides: back to the queue while attempts remain, else failed for good.
                let row = sqlx::query(self.dialect.sql(
                    "UPDATE job SET \
                       status = CASE WHEN attempt < max_attempts THEN 'queued' ELSE 'failed' END, \
                       finished_at = CASE WHEN attempt < max_attempts THEN NULL ELSE ? END, \
                       run_after = ?, error = ?, lease_owner = NULL, heartbeat_at = NULL, \
                       cancel_requested = 0, updated_at = ? \
                     WHERE job_id = ? AND attempt = ? AND status = 'running' RETURNING status",
                ))
                .bind(now)
                .bind(run_after)
                .bind(error.to_json().to_string())
                .bind(now)
                .bind(job_id)
                .bind(attempt)
                .fetch_optional(&mut *tx)
                .await?;
                match row {
                    Some(row) => {
                        let s: String = row.try_get("status")?;
                        let s = s
                            .parse::<JobStatus>()
                            .map_err(|e| StoreError::Corrupt(e.to_string()))?;
                        (1, s, Some(error))
                    }
                    None => (0, JobStatus::Failed, None),
                }
            }
        };
        if affected != 1 {
            tx.rollback().await?;
            return Ok(None);
        }
        if let Finish::Succeeded { artifacts } = &finish {
            for a in artifacts {
                sqlx::query(self.dialect.sql(
                    "INSERT INTO artifact (job_id, name, attempt, bytes, sha256, content_type, created_at, updated_at) \
                     VALUES (?, ?, ?, ?, ?, ?, ?, ?) \
                     ON CONFLICT (job_id, name) DO UPDATE SET attempt = excluded.attempt, bytes = excluded.bytes, \
                     sha256 = excluded.sha256, content_type = excluded.content_type, updated_at = excluded.updated_at",
                ))
                .bind(job_id)
                .bind(&a.name)
                .bind(attempt)
                .bind(a.bytes)
                .bind(&a.sha256)
                .bind(&a.content_type)
                .bind(now)
                .bind(now)
                .execute(&mut *tx)
                .await?;
                let data = serde_json::json!({
                    "name": a.name,
                    "bytes": a.bytes,
                    "content_type": a.content_type,
                    "url": format!("/v1/jobs/{job_id}/artifacts/{}", a.name),
                });
                events.push(
                    insert_event(self.dialect, &mut tx, job_id, attempt, "artifact", &data, now).await?,
                );
            }
            // Names the newer attempt did not write are not part of the published result.
            sqlx::query(
                self.dialect
                    .sql("DELETE FROM artifact WHERE job_id = ? AND attempt <> ?"),
            )
            .bind(job_id)
            .bind(attempt)
            .execute(&mut *tx)
            .await?;
        }
        let last = if status == JobStatus::Queued {
            let data = serde_json::json!({
                "message": "attempt failed; retrying",
                "attempt": attempt,
                "error": error.map(JobFailure::to_json),
            });
            insert_event(self.dialect, &mut tx, job_id, attempt, "retry", &data, now).await?
        } else {
            insert_event(
                self.dialect,
                &mut tx,
                job_id,
                attempt,
                "terminal",
                &terminal_data(status, error),
                now,
            )
            .await?
        };
        events.push(last);
        tx.commit().await?;
        Ok(Some(events))
    }

    async fn reap_inner(
        &self,
        stale_before: i64,
        now: i64,
        backoff: fn(i64) -> i64,
    ) -> StoreResult<Vec<Reaped>> {
        let stale = sqlx::query(self.dialect.sql(
            "SELECT job_id, attempt FROM job WHERE status = 'running' AND heartbeat_at < ? ORDER BY seq",
        ))
        .bind(stale_before)
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::new();
        for row in stale {
            let job_id: String = row.try_get("job_id")?;
            let attempt: i64 = row.try_get("attempt")?;
            let error = JobFailure::new(
                "worker-lost",
                format!("attempt {attempt} stopped sending heartbeats; its lease expired"),
                true,
            );
            let mut tx = self.pool.begin().await?;
            // Fenced on the attempt and the stale heartbeat: a worker that came back to life in between
            // keeps its job.
            let updated = sqlx::query(self.dialect.sql(
                "UPDATE job SET \
                   status = CASE WHEN cancel_requested = 1 THEN 'cancelled' \
                                 WHEN attempt < max_attempts THEN 'queued' ELSE 'failed' END, \
                   finished_at = CASE WHEN cancel_requested = 0 AND attempt < max_attempts THEN NULL ELSE ? END, \
                   run_after = ?, error = CASE WHEN cancel_requested = 1 THEN error ELSE ? END, \
                   lease_owner = NULL, heartbeat_at = NULL, updated_at = ? \
                 WHERE job_id = ? AND attempt = ? AND status = 'running' AND heartbeat_at < ? RETURNING status",
            ))
            .bind(now)
            .bind(now + backoff(attempt))
            .bind(error.to_json().to_string())
            .bind(now)
            .bind(&job_id)
            .bind(attempt)
            .bind(stale_before)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(updated) = updated else {
                tx.rollback().await?;
                continue;
            };
            let status: String = updated.try_get("status")?;
            let status = status
                .parse::<JobStatus>()
                .map_err(|e| StoreError::Corrupt(e.to_string()))?;
            let event = if status == JobStatus::Queued {
                let data = serde_json::json!({
                    "message": "the worker stopped; re-queued",
                    "attempt": attempt,
                    "error": error.to_json(),
                });
                insert_event(self.dialect, &mut tx, &job_id, attempt, "retry", &data, now).await?
            } else {
                let err = (status == JobStatus::Failed).then_some(&error);
                insert_event(
                    self.dialect,
                    &mut tx,
                    &job_id,
                    attempt,
                    "terminal",
                    &terminal_data(status, err),
                    now,
                )
                .await?
            };
            tx.commit().await?;
            out.push(Reaped {
                job_id,
                attempt,
                status,
                event,
            });
        }
        Ok(out)
    }
}

impl SqlStore {
    async fn delete_capture_inner(
        &self,
        tenant: &str,
        id: &str,
        idle_only: bool,
    ) -> StoreResult<CaptureDeletion> {
        let mut tx = self.pool.begin().await?;
        // A write first: from here the transaction holds SQLite's write lock, or on PostgreSQL the capture
        // row's update lock (which a new job's foreign key check waits on), so no job can be created for
        // the capture between the check below and the delete.
        let row = sqlx::query(self.dialect.sql(
            "UPDATE capture SET updated_at = ? WHERE capture_id = ? AND tenant = ? \
             /*pg AND capture_id IN (SELECT c.capture_id FROM capture c WHERE c.capture_id = capture.capture_id FOR UPDATE)*/ \
             RETURNING capture_id, tenant, sha256, format, bytes, summary, created_at",
        ))
        .bind(super::now_ms())
        .bind(id)
        .bind(tenant)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            tx.rollback().await?;
            return Ok(CaptureDeletion::NotFound);
        };
        let capture = capture_from_row(&row)?;
        let users = sqlx::query(self.dialect.sql(
            "SELECT job_id FROM job WHERE capture_id = ? AND (? OR status IN ('queued', 'running')) ORDER BY seq",
        ))
        .bind(id)
        .bind(idle_only)
        .fetch_all(&mut *tx)
        .await?;
        if !users.is_empty() {
            tx.rollback().await?;
            let ids = users
                .iter()
                .map(|r| r.try_get("job_id"))
                .collect::<Result<_, _>>()?;
            return Ok(CaptureDeletion::InUse(ids));
        }
        // Events, artifact rows and idempotency keys go with each job (ON DELETE CASCADE).
        let jobs = sqlx::query(
            self.dialect
                .sql("DELETE FROM job WHERE capture_id = ? RETURNING job_id"),
        )
        .bind(id)
        .fetch_all(&mut *tx)
        .await?
        .iter()
        .map(|r| r.try_get("job_id"))
        .collect::<Result<Vec<String>, _>>()?;
        sqlx::query(self.dialect.sql("DELETE FROM capture WHERE capture_id = ?"))
            .bind(id)
            .execute(&mut *tx)
            .await?;
        let others: i64 = sqlx::query(
            self.dialect
                .sql("SELECT COUNT(*) AS n FROM capture WHERE sha256 = ? AND format = ?"),
        )
        .bind(&capture.sha256)
        .bind(&capture.format)
        .fetch_one(&mut *tx)
        .await?
        .try_get("n")?;
        tx.commit().await?;
        Ok(CaptureDeletion::Deleted {
            capture,
            jobs,
            file_unreferenced: others == 0,
        })
    }
}

impl JobStore for SqlStore {
    fn ping(&self) -> StoreFuture<'_, ()> {
        Box::pin(async move {
            sqlx::query(self.dialect.sql("SELECT 1"))
                .execute(&self.pool)
                .await?;
            Ok(())
        })
    }

    fn put_capture(&self, c: CaptureRecord) -> StoreFuture<'_, (CaptureRecord, bool)> {
        Box::pin(async move {
            let inserted = sqlx::query(self.dialect.sql(
                "INSERT INTO capture (capture_id, tenant, sha256, format, bytes, summary, created_at, updated_at) \
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT DO NOTHING",
            ))
            .bind(&c.id)
            .bind(&c.tenant)
            .bind(&c.sha256)
            .bind(&c.format)
            .bind(c.bytes)
            .bind(c.summary.to_string())
            .bind(c.created_at)
            .bind(c.created_at)
            .execute(&self.pool)
            .await?
            .rows_affected();
            let row = sqlx::query(self.dialect.sql(
                "SELECT capture_id, tenant, sha256, format, bytes, summary, created_at FROM capture \
                 WHERE tenant = ? AND sha256 = ?",
            ))
            .bind(&c.tenant)
            .bind(&c.sha256)
            .fetch_one(&self.pool)
            .await?;
            Ok((capture_from_row(&row)?, inserted == 1))
        })
    }

    fn get_capture<'a>(&'a self, tenant: &'a str, id: &'a str) -> StoreFuture<'a, Option<CaptureRecord>> {
        Box::pin(async move {
            let row = sqlx::query(self.dialect.sql(
                "SELECT capture_id, tenant, sha256, format, bytes, summary, created_at FROM capture \
                 WHERE capture_id = ? AND tenant = ?",
            ))
            .bind(id)
            .bind(tenant)
            .fetch_optional(&self.pool)
            .await?;
            row.as_ref().map(capture_from_row).transpose()
        })
    }

    fn delete_capture<'a>(
        &'a self,
        tenant: &'a str,
        id: &'a str,
        idle_only: bool,
    ) -> StoreFuture<'a, CaptureDeletion> {
        Box::pin(self.delete_capture_inner(tenant, id, idle_only))
    }

    fn idle_captures_before(&self, before: i64, limit: i64) -> StoreFuture<'_, Vec<(String, String)>> {
        Box::pin(async move {
            let rows = sqlx::query(self.dialect.sql(
                "SELECT capture_id, tenant FROM capture c WHERE created_at < ? \
                 AND NOT EXISTS (SELECT 1 FROM job j WHERE j.capture_id = c.capture_id) \
                 ORDER BY created_at LIMIT ?",
            ))
            .bind(before)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
            rows.iter()
                .map(|r| Ok((r.try_get("capture_id")?, r.try_get("tenant")?)))
                .collect()
        })
    }

    fn create_job(
        &self,
        job: NewJob,
        idempotency: Option<(String, String)>,
    ) -> StoreFuture<'_, CreateOutcome> {
        Box::pin(async move {
            let retry = (job.clone(), idempotency.clone());
            match self.create_job_inner(job, idempotency).await {
                // Two requests with one new key raced; the loser answers as a replay of the winner.
                Err(StoreError::Db(sqlx::Error::Database(e))) if e.is_unique_violation() => {
                    self.create_job_inner(retry.0, retry.1).await
                }
                Err(StoreError::Db(sqlx::Error::Database(e))) if e.is_foreign_key_violation() => {
                    Ok(CreateOutcome::NoCapture)
                }
                other => other,
            }
        })
    }

    fn get_job<'a>(&'a self, tenant: &'a str, id: &'a str) -> StoreFuture<'a, Option<JobRecord>> {
        Box::pin(self.get_job_tenant(tenant, id))
    }

    fn list_jobs<'a>(
        &'a self,
        tenant: &'a str,
        status: Option<JobStatus>,
        before: Option<i64>,
        limit: i64,
    ) -> StoreFuture<'a, Vec<JobRecord>> {
        Box::pin(async move {
            let rows = sqlx::query(self.dialect.sql(job_select!(
                "WHERE tenant = ? AND (? IS NULL OR status = ?) AND seq < ? ORDER BY seq DESC LIMIT ?"
            )))
            .bind(tenant)
            .bind(status.map(|s| s.as_str()))
            .bind(status.map(|s| s.as_str()))
            .bind(before.unwrap_or(i64::MAX))
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
            rows.iter().map(job_from_row).collect()
        })
    }

    fn queue_position(&self, seq: i64) -> StoreFuture<'_, i64> {
        Box::pin(async move {
            let n: i64 = sqlx::query(
                self.dialect
                    .sql("SELECT COUNT(*) AS n FROM job WHERE status = 'queued' AND seq < ?"),
            )
            .bind(seq)
            .fetch_one(&self.pool)
            .await?
            .try_get("n")?;
            Ok(n + 1)
        })
    }

    fn delete_job<'a>(&'a self, tenant: &'a str, id: &'a str) -> StoreFuture<'a, bool> {
        Box::pin(async move {
            let r = sqlx::query(
                self.dialect
                    .sql("DELETE FROM job WHERE job_id = ? AND tenant = ?"),
            )
            .bind(id)
            .bind(tenant)
            .execute(&self.pool)
            .await?;
            let deleted = r.rows_affected() == 1;
            if deleted && self.dialect == Dialect::Postgres {
                // Followers of the job on other API hosts end their streams.
                signals::notify(&self.pool, signals::DELETED, id).await?;
            }
            Ok(deleted)
        })
    }

    fn cancel_job<'a>(&'a self, tenant: &'a str, id: &'a str, now: i64) -> StoreFuture<'a, CancelOutcome> {
        Box::pin(self.cancel_inner(tenant, id, now))
    }

    fn claim<'a>(&'a self, owner: &'a str, max_threads: i64, now: i64) -> StoreFuture<'a, Option<JobRecord>> {
        Box::pin(async move {
            // One statement: on SQLite the sub-select and the update run under its single writer lock; on
            // PostgreSQL the sub-select locks the row it picks and skips rows other claimers hold, so two
            // claimers never take the same job and never wait on each other.
            let row = sqlx::query(self.dialect.sql(job_returning!(
                "UPDATE job SET status = 'running', attempt = attempt + 1, lease_owner = ?, heartbeat_at = ?, \
                 attempt_started_at = ?, stage = NULL, progress = 0, stage_seconds = '{}', cancel_requested = 0, \
                 updated_at = ? \
                 WHERE job_id = (SELECT job_id FROM job WHERE status = 'queued' AND run_after <= ? AND threads <= ? \
                                 ORDER BY seq LIMIT 1 /*pg FOR UPDATE SKIP LOCKED*/) AND status = 'queued'"
            )))
            .bind(owner)
            .bind(now)
            .bind(now)
            .bind(now)
            .bind(now)
            .bind(max_threads)
            .fetch_optional(&self.pool)
            .await?;
            row.as_ref().map(job_from_row).transpose()
        })
    }

    fn heartbeat<'a>(&'a self, job_id: &'a str, attempt: i64, now: i64) -> StoreFuture<'a, Option<bool>> {
        Box::pin(async move {
            let row = sqlx::query(self.dialect.sql(
                "UPDATE job SET heartbeat_at = ? WHERE job_id = ? AND attempt = ? AND status = 'running' \
                 RETURNING cancel_requested",
            ))
            .bind(now)
            .bind(job_id)
            .bind(attempt)
            .fetch_optional(&self.pool)
            .await?;
            row.map(|r| r.try_get::<i64, _>("cancel_requested").map(|c| c != 0))
                .transpose()
                .map_err(Into::into)
        })
    }

    fn set_progress<'a>(
        &'a self,
        job_id: &'a str,
        attempt: i64,
        stage: &'a str,
        progress: f64,
    ) -> StoreFuture<'a, bool> {
        Box::pin(async move {
            let r = sqlx::query(self.dialect.sql(
                "UPDATE job SET stage = ?, progress = ?, updated_at = ? \
                 WHERE job_id = ? AND attempt = ? AND status = 'running'",
            ))
            .bind(stage)
            .bind(progress)
            .bind(super::now_ms())
            .bind(job_id)
            .bind(attempt)
            .execute(&self.pool)
            .await?;
            Ok(r.rows_affected() == 1)
        })
    }

    fn stage_finished<'a>(
        &'a self,
        job_id: &'a str,
        attempt: i64,
        stage: &'a str,
        seconds: f64,
    ) -> StoreFuture<'a, bool> {
        Box::pin(async move {
            let now = super::now_ms();
            // Each entry is [seconds, finished_at]; the two databases spell the JSON update their own way.
            let sql = match self.dialect {
                Dialect::Sqlite => {
                    "UPDATE job SET stage_seconds = json_set(stage_seconds, '$.' || json_quote(?), json_array(?, ?)), \
                     updated_at = ? WHERE job_id = ? AND attempt = ? AND status = 'running'"
                }
                Dialect::Postgres => {
                    "UPDATE job SET stage_seconds = (stage_seconds::jsonb || \
                     jsonb_build_object(?::text, jsonb_build_array(?::float8, ?::int8)))::text, \
                     updated_at = ? WHERE job_id = ? AND attempt = ? AND status = 'running'"
                }
            };
            let r = sqlx::query(self.dialect.sql(sql))
                .bind(stage)
                .bind(seconds)
                .bind(now)
                .bind(now)
                .bind(job_id)
                .bind(attempt)
                .execute(&self.pool)
                .await?;
            Ok(r.rows_affected() == 1)
        })
    }

    fn append_event<'a>(
        &'a self,
        job_id: &'a str,
        attempt: i64,
        kind: &'a str,
        data: serde_json::Value,
        now: i64,
    ) -> StoreFuture<'a, EventRecord> {
        Box::pin(async move {
            let mut tx = self.pool.begin().await?;
            let e = insert_event(self.dialect, &mut tx, job_id, attempt, kind, &data, now).await?;
            tx.commit().await?;
            Ok(e)
        })
    }

    fn finish<'a>(
        &'a self,
        job_id: &'a str,
        attempt: i64,
        finish: Finish,
        now: i64,
    ) -> StoreFuture<'a, Option<Vec<EventRecord>>> {
        Box::pin(self.finish_inner(job_id, attempt, finish, now))
    }

    fn reap(&self, stale_before: i64, now: i64, backoff: fn(i64) -> i64) -> StoreFuture<'_, Vec<Reaped>> {
        Box::pin(self.reap_inner(stale_before, now, backoff))
    }

    fn events_after<'a>(
        &'a self,
        job_id: &'a str,
        after: i64,
        limit: i64,
    ) -> StoreFuture<'a, Vec<EventRecord>> {
        Box::pin(async move {
            let rows = sqlx::query(self.dialect.sql(
                "SELECT event_id, job_id, attempt, kind, data, created_at FROM job_event \
                 WHERE job_id = ? AND event_id > ? ORDER BY event_id LIMIT ?",
            ))
            .bind(job_id)
            .bind(after)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
            rows.iter().map(event_from_row).collect()
        })
    }

    fn artifacts<'a>(&'a self, job_id: &'a str) -> StoreFuture<'a, Vec<ArtifactRecord>> {
        Box::pin(async move {
            let rows = sqlx::query(self.dialect.sql(
                "SELECT name, attempt, bytes, sha256, content_type FROM artifact WHERE job_id = ? ORDER BY name",
            ))
            .bind(job_id)
            .fetch_all(&self.pool)
            .await?;
            rows.iter()
                .map(|r| {
                    Ok(ArtifactRecord {
                        name: r.try_get("name")?,
                        attempt: r.try_get("attempt")?,
                        bytes: r.try_get("bytes")?,
                        sha256: r.try_get("sha256")?,
                        content_type: r.try_get("content_type")?,
                    })
                })
                .collect()
        })
    }

    fn count_by_status(&self) -> StoreFuture<'_, Vec<(JobStatus, i64)>> {
        Box::pin(async move {
            let rows = sqlx::query(
                self.dialect
                    .sql("SELECT status, COUNT(*) AS n FROM job GROUP BY status"),
            )
            .fetch_all(&self.pool)
            .await?;
            let mut out: Vec<(JobStatus, i64)> = JobStatus::ALL.iter().map(|&s| (s, 0)).collect();
            for r in rows {
                let s: String = r.try_get("status")?;
                let n: i64 = r.try_get("n")?;
                if let Ok(s) = s.parse::<JobStatus>()
                    && let Some(slot) = out.iter_mut().find(|(k, _)| *k == s)
                {
                    slot.1 = n;
                }
            }
            Ok(out)
        })
    }

    fn finished_before(&self, before: i64, limit: i64) -> StoreFuture<'_, Vec<(String, String)>> {
        Box::pin(async move {
            let rows = sqlx::query(self.dialect.sql(
                "SELECT job_id, tenant FROM job WHERE status IN ('succeeded', 'failed', 'cancelled') \
                 AND finished_at < ? ORDER BY finished_at LIMIT ?",
            ))
            .bind(before)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
            rows.iter()
                .map(|r| Ok((r.try_get("job_id")?, r.try_get("tenant")?)))
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::testing::TestDatabase;

    async fn store_with_job(db: &TestDatabase, max_attempts: i64) -> (SqlStore, String) {
        let store = db.open().await;
        let cap = CaptureRecord {
            id: "cap_1".into(),
            tenant: "t".into(),
            sha256: "00".into(),
            format: "zip".into(),
            bytes: 1,
            summary: serde_json::json!({}),
            created_at: 0,
        };
        store.put_capture(cap).await.unwrap();
        let job = NewJob {
            id: "job_1".into(),
            tenant: "t".into(),
            capture_id: "cap_1".into(),
            request: test_request(),
            threads: 1,
            max_attempts,
            now: 0,
        };
        let created = store
            .create_job(job, Some(("k".into(), "f1".into())))
            .await
            .unwrap();
        assert!(matches!(created, CreateOutcome::Created(_)));
        (store, "job_1".into())
    }

    fn test_request() -> JobRequest {
        let capture = crate::store::CaptureRef {
            sha256: "00".into(),
            format: "zip".into(),
        };
        JobRequest::new(capture, vec![], crate::recon::Preset::Preview, Default::default())
    }

    #[tokio::test]
    async fn fencing_keeps_a_stale_attempt_out() {
        for db in TestDatabase::both().await {
            let (store, id) = store_with_job(&db, 3).await;
            // Too many threads for the free budget: not claimed.
            assert!(store.claim("w", 0, 10).await.unwrap().is_none());
            let a1 = store.claim("w1", 1, 10).await.unwrap().unwrap();
            assert_eq!((a1.attempt, a1.status), (1, JobStatus::Running));
            assert!(store.claim("w2", 1, 10).await.unwrap().is_none(), "claimed twice");
            assert_eq!(store.heartbeat(&id, 1, 20).await.unwrap(), Some(false));
            // A heartbeat that is not stale keeps the job.
            assert!(store.reap(15, 30, |_| 0).await.unwrap().is_empty());
            let reaped = store.reap(25, 30, |_| 5).await.unwrap();
            assert_eq!(reaped.len(), 1);
            assert_eq!(
                (reaped[0].status, reaped[0].event.kind.as_str()),
                (JobStatus::Queued, "retry")
            );
            // Backoff: not due before 35.
            assert!(store.claim("w2", 1, 34).await.unwrap().is_none());
            let a2 = store.claim("w2", 1, 35).await.unwrap().unwrap();
            assert_eq!(a2.attempt, 2);
            // The first worker comes back: its heartbeat and its results are refused.
            assert_eq!(store.heartbeat(&id, 1, 40).await.unwrap(), None);
            let stale = Finish::Succeeded { artifacts: vec![] };
            assert_eq!(store.finish(&id, 1, stale, 41).await.unwrap(), None);
            let art = ArtifactRecord {
                name: "result.glb".into(),
                attempt: 2,
                bytes: 3,
                sha256: "ab".into(),
                content_type: "model/gltf-binary".into(),
            };
            let events = store
                .finish(&id, 2, Finish::Succeeded { artifacts: vec![art] }, 42)
                .await
                .unwrap()
                .unwrap();
            let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
            assert_eq!(kinds, ["artifact", "terminal"]);
            let job = store.get_job("t", &id).await.unwrap().unwrap();
            assert_eq!(
                (job.status, job.published_attempt),
                (JobStatus::Succeeded, Some(2))
            );
            // Finishing again, even with the right attempt, changes nothing: the job ended once.
            assert_eq!(store.finish(&id, 2, Finish::Cancelled, 43).await.unwrap(), None);
            assert_eq!(store.get_job("other", &id).await.unwrap(), None);
        }
    }

    #[tokio::test]
    async fn captures_in_use_stay_and_the_last_of_some_bytes_frees_them() {
        for db in TestDatabase::both().await {
            let (store, id) = store_with_job(&db, 1).await;
            let twin = CaptureRecord {
                id: "cap_2".into(),
                tenant: "u".into(),
                sha256: "00".into(),
                format: "zip".into(),
                bytes: 1,
                summary: serde_json::json!({}),
                created_at: 5,
            };
            store.put_capture(twin).await.unwrap();
            // cap_1 has a job; cap_2 none, and only what was uploaded before the cutoff is idle.
            assert_eq!(
                store.idle_captures_before(6, 10).await.unwrap(),
                [("cap_2".to_string(), "u".to_string())]
            );
            assert!(store.idle_captures_before(5, 10).await.unwrap().is_empty());
            let gone = |s: &SqlStore, t: &'static str, c: &'static str, idle| {
                let s = s.clone();
                async move { s.delete_capture(t, c, idle).await.unwrap() }
            };
            assert_eq!(gone(&store, "u", "cap_1", false).await, CaptureDeletion::NotFound);
            assert_eq!(
                gone(&store, "t", "cap_1", false).await,
                CaptureDeletion::InUse(vec![id.clone()])
            );
            store.claim("w", 1, 10).await.unwrap().unwrap();
            let done = Finish::Succeeded { artifacts: vec![] };
            store.finish(&id, 1, done, 11).await.unwrap().unwrap();
            // A finished job does not block a delete, but it keeps an expiry off.
            assert_eq!(
                gone(&store, "t", "cap_1", true).await,
                CaptureDeletion::InUse(vec![id.clone()])
            );
            match gone(&store, "t", "cap_1", false).await {
                CaptureDeletion::Deleted {
                    capture,
                    jobs,
                    file_unreferenced,
                } => {
                    assert_eq!((capture.id.as_str(), jobs), ("cap_1", vec![id.clone()]));
                    assert!(!file_unreferenced, "cap_2 still has the bytes");
                }
                other => panic!("{other:?}"),
            }
            assert_eq!(store.get_job("t", &id).await.unwrap(), None);
            assert!(store.events_after(&id, 0, 10).await.unwrap().is_empty());
            assert!(matches!(
                gone(&store, "u", "cap_2", true).await,
                CaptureDeletion::Deleted { jobs, file_unreferenced: true, .. } if jobs.is_empty()
            ));
            assert_eq!(store.get_capture("u", "cap_2").await.unwrap(), None);
        }
    }

    #[tokio::test]
    async fn retries_end_in_failed_and_keys_are_checked() {
        for db in TestDatabase::both().await {
            let (store, id) = store_with_job(&db, 2).await;
            let err = JobFailure::new("job-internal", "the pipeline thread panicked", true);
            for attempt in 1..=2 {
                let a = store.claim("w", 1, 100 * attempt).await.unwrap().unwrap();
                assert_eq!(a.attempt, attempt);
                let retry = Finish::Retry {
                    error: err.clone(),
                    run_after: 0,
                };
                let events = store
                    .finish(&id, attempt, retry, 100 * attempt + 1)
                    .await
                    .unwrap()
                    .unwrap();
                let expected = if attempt == 1 { "retry" } else { "terminal" };
                assert_eq!(events.last().unwrap().kind, expected);
            }
            let job = store.get_job("t", &id).await.unwrap().unwrap();
            assert_eq!(job.status, JobStatus::Failed);
            assert_eq!(job.error, Some(err));
            assert!(store.claim("w", 1, 1000).await.unwrap().is_none());

            let again = NewJob {
                id: "job_2".into(),
                tenant: "t".into(),
                capture_id: "cap_1".into(),
                request: test_request(),
                threads: 1,
                max_attempts: 1,
                now: 5,
            };
            let same = store
                .create_job(again.clone(), Some(("k".into(), "f1".into())))
                .await
                .unwrap();
            assert!(matches!(same, CreateOutcome::Replayed(j) if j.id == "job_1"));
            let other = store
                .create_job(again, Some(("k".into(), "f2".into())))
                .await
                .unwrap();
            assert_eq!(other, CreateOutcome::KeyReused);
        }
    }

    /// Many claimers at once, each with its own pool as separate hosts have: every job is taken exactly
    /// once, and the stage times of a job come back in the order its stages finished.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn concurrent_claimers_take_each_job_once() {
        for db in TestDatabase::both().await {
            let (store, first) = store_with_job(&db, 1).await;
            for i in 2..=24 {
                let job = NewJob {
                    id: format!("job_{i}"),
                    tenant: "t".into(),
                    capture_id: "cap_1".into(),
                    request: test_request(),
                    threads: 1,
                    max_attempts: 1,
                    now: i,
                };
                assert!(matches!(
                    store.create_job(job, None).await.unwrap(),
                    CreateOutcome::Created(_)
                ));
            }
            let mut hosts = Vec::new();
            for h in 0..6 {
                let host = db.open().await;
                hosts.push(tokio::spawn(async move {
                    let mut mine = Vec::new();
                    while let Some(job) = host.claim(&format!("host-{h}"), 1, 100).await.unwrap() {
                        assert_eq!(job.lease_owner.as_deref(), Some(format!("host-{h}").as_str()));
                        mine.push(job.id);
                    }
                    mine
                }));
            }
            let mut claimed = Vec::new();
            for h in hosts {
                claimed.extend(h.await.unwrap());
            }
            claimed.sort();
            let mut expected: Vec<String> = (1..=24).map(|i| format!("job_{i}")).collect();
            expected.sort();
            assert_eq!(claimed, expected, "{}", db.name);

            for (stage, seconds) in [("templates", 1.5), ("curves2d", 0.25), ("curves", 2.0)] {
                assert!(store.stage_finished(&first, 1, stage, seconds).await.unwrap());
                // Stages are ordered by when they finished, to the millisecond.
                tokio::time::sleep(std::time::Duration::from_millis(3)).await;
            }
            assert!(
                !store.stage_finished(&first, 2, "pose", 1.0).await.unwrap(),
                "fenced"
            );
            let job = store.get_job("t", &first).await.unwrap().unwrap();
            assert_eq!(
                job.stage_seconds,
                [
                    ("templates".to_string(), 1.5),
                    ("curves2d".into(), 0.25),
                    ("curves".into(), 2.0)
                ],
                "{}",
                db.name
            );
        }
    }

    /// On PostgreSQL another host hears of queued jobs, new events and deletions, at commit; SQLite has
    /// no listener (its one host announces in process).
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn other_hosts_hear_of_queued_jobs_events_and_deletions() {
        use std::time::Duration;
        let sqlite = TestDatabase::sqlite();
        assert!(sqlite.open().await.listen().await.unwrap().is_none());
        let db = TestDatabase::postgres().await.unwrap();
        let api = db.open().await;
        let mut heard = api.listen().await.unwrap().unwrap();
        let (worker, first) = store_with_job(&db, 2).await;
        // Other tests' schemas share the database's channels, and their jobs' ids: this one is unique.
        let id = format!("job_{}", uuid::Uuid::new_v4().simple());
        let job = NewJob {
            id: id.clone(),
            tenant: "t".into(),
            capture_id: "cap_1".into(),
            request: test_request(),
            threads: 1,
            max_attempts: 1,
            now: 5,
        };
        worker.create_job(job, None).await.unwrap();
        assert!(worker.delete_job("t", &first).await.unwrap());
        // Skip what is not about our job.
        let mut next = async || loop {
            let s = tokio::time::timeout(Duration::from_secs(10), heard.recv())
                .await
                .expect("a notification in time")
                .expect("the listener runs");
            match &s {
                Signal::Queued { job_id } | Signal::Events { job_id } | Signal::Deleted { job_id }
                    if job_id != &id =>
                {
                    continue;
                }
                _ => return s,
            }
        };
        // The job's creation: its queued event, and the queue.
        assert_eq!(next().await, Signal::Events { job_id: id.clone() });
        assert_eq!(next().await, Signal::Queued { job_id: id.clone() });
        let claimed = worker.claim("w", 1, 10).await.unwrap().unwrap();
        worker
            .append_event(&id, claimed.attempt, "progress", serde_json::json!({}), 11)
            .await
            .unwrap();
        assert_eq!(next().await, Signal::Events { job_id: id.clone() });
        assert!(api.delete_job("t", &id).await.unwrap());
        assert_eq!(next().await, Signal::Deleted { job_id: id.clone() });
    }
}
