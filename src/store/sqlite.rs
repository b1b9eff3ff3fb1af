//! The job store on SQLite in WAL mode: captures, the queue with its leases and fencing, events, artifacts.
//! Runtime-checked queries only; each queue transition is one statement with its affected rows checked.

mod webhooks;

use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};

use super::{
    ArtifactRecord, CancelOutcome, CaptureDeletion, CaptureRecord, CreateOutcome, EventRecord, Finish,
    JobFailure, JobRecord, JobRequest, JobStatus, JobStore, NewJob, Reaped, StoreError, StoreFuture,
    StoreResult,
};

#[derive(Clone)]
pub struct SqliteStore {
    pool: SqlitePool,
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

impl SqliteStore {
    /// Opens (creating it if needed) the database at `url`, in WAL mode, and applies the migrations.
    pub async fn open(url: &str) -> StoreResult<SqliteStore> {
        SqliteStore::connect(SqliteConnectOptions::from_str(url)?).await
    }

    /// Opens the database file at `path`, as `open` does; a path needs no URL escaping.
    pub async fn open_file(path: &std::path::Path) -> StoreResult<SqliteStore> {
        SqliteStore::connect(SqliteConnectOptions::new().filename(path)).await
    }

    async fn connect(options: SqliteConnectOptions) -> StoreResult<SqliteStore> {
        let options = options
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // WAL + NORMAL loses nothing on a process crash (kill -9); only an OS crash can lose the
            // last transactions, which the reaper and retries then redo.
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(options)
            .await?;
        super::migrations::migrator().run(&pool).await?;
        Ok(SqliteStore { pool })
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }
}

fn job_from_row(row: &sqlx::sqlite::SqliteRow) -> StoreResult<JobRecord> {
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

fn event_from_row(row: &sqlx::sqlite::SqliteRow) -> StoreResult<EventRecord> {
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

fn capture_from_row(row: &sqlx::sqlite::SqliteRow) -> StoreResult<CaptureRecord> {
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
    tx: &mut Transaction<'_, Sqlite>,
    job_id: &str,
    attempt: i64,
    kind: &str,
    data: &serde_json::Value,
    now: i64,
) -> StoreResult<EventRecord> {
    let row = sqlx::query(
        "INSERT INTO job_event (job_id, attempt, kind, data, created_at) VALUES (?, ?, ?, ?, ?) \
         RETURNING event_id, job_id, attempt, kind, data, created_at",
    )
    .bind(job_id)
    .bind(attempt)
    .bind(kind)
    .bind(data.to_string())
    .bind(now)
    .fetch_one(&mut **tx)
    .await?;
    let event = event_from_row(&row)?;
    webhooks::enqueue(tx, &event).await?;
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

impl SqliteStore {
    async fn get_job_any(&self, id: &str) -> StoreResult<Option<JobRecord>> {
        let row = sqlx::query(job_select!("WHERE job_id = ?"))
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
            let existing =
                sqlx::query("SELECT fingerprint, job_id FROM idempotency_key WHERE tenant = ? AND key = ?")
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
        let row = sqlx::query(job_returning!(
            "INSERT INTO job (job_id, tenant, capture_id, status, request, threads, max_attempts, run_after, \
             created_at, updated_at) VALUES (?, ?, ?, 'queued', ?, ?, ?, ?, ?, ?)"
        ))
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
            sqlx::query(
                "INSERT INTO idempotency_key (tenant, key, fingerprint, job_id, created_at, updated_at) \
                 VALUES (?, ?, ?, ?, ?, ?)",
            )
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
                let row = sqlx::query(job_returning!(
                    "UPDATE job SET status = 'cancelled', finished_at = ?, updated_at = ? \
                     WHERE job_id = ? AND status = 'queued'"
                ))
                .bind(now)
                .bind(now)
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
                match row {
                    Some(row) => {
                        let job = job_from_row(&row)?;
                        let event = insert_event(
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
                let row = sqlx::query(job_returning!(
                    "UPDATE job SET cancel_requested = 1, updated_at = ? WHERE job_id = ? AND status = 'running'"
                ))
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
        let row = sqlx::query(job_select!("WHERE job_id = ? AND tenant = ?"))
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
                let r = sqlx::query(
                    "UPDATE job SET status = 'succeeded', progress = 1, published_attempt = ?, error = NULL, \
                     lease_owner = NULL, finished_at = ?, updated_at = ? \
                     WHERE job_id = ? AND attempt = ? AND status = 'running'",
                )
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
                let r = sqlx::query(
                    "UPDATE job SET status = 'cancelled', lease_owner = NULL, finished_at = ?, updated_at = ? \
                     WHERE job_id = ? AND attempt = ? AND status = 'running'",
                )
                .bind(now)
                .bind(now)
                .bind(job_id)
                .bind(attempt)
                .execute(&mut *tx)
                .await?;
                (r.rows_affected(), JobStatus::Cancelled, None)
            }
            Finish::Failed { error } => {
                let r = sqlx::query(
                    "UPDATE job SET status = 'failed', error = ?, lease_owner = NULL, finished_at = ?, \
                     updated_at = ? WHERE job_id = ? AND attempt = ? AND status = 'running'",
                )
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
                let row = sqlx::query(
                    "UPDATE job SET \
                       status = CASE WHEN attempt < max_attempts THEN 'queued' ELSE 'failed' END, \
                       finished_at = CASE WHEN attempt < max_attempts THEN NULL ELSE ? END, \
                       run_after = ?, error = ?, lease_owner = NULL, heartbeat_at = NULL, \
                       cancel_requested = 0, updated_at = ? \
                     WHERE job_id = ? AND attempt = ? AND status = 'running' RETURNING status",
                )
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
                sqlx::query(
                    "INSERT INTO artifact (job_id, name, attempt, bytes, sha256, content_type, created_at, updated_at) \
                     VALUES (?, ?, ?, ?, ?, ?, ?, ?) \
                     ON CONFLICT (job_id, name) DO UPDATE SET attempt = excluded.attempt, bytes = excluded.bytes, \
                     sha256 = excluded.sha256, content_type = excluded.content_type, updated_at = excluded.updated_at",
                )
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
                events.push(insert_event(&mut tx, job_id, attempt, "artifact", &data, now).await?);
            }
            // Names the newer attempt did not write are not part of the published result.
            sqlx::query("DELETE FROM artifact WHERE job_id = ? AND attempt <> ?")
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
            insert_event(&mut tx, job_id, attempt, "retry", &data, now).await?
        } else {
            insert_event(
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
        let stale = sqlx::query(
            "SELECT job_id, attempt FROM job WHERE status = 'running' AND heartbeat_at < ? ORDER BY seq",
        )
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
            let updated = sqlx::query(
                "UPDATE job SET \
                   status = CASE WHEN cancel_requested = 1 THEN 'cancelled' \
                                 WHEN attempt < max_attempts THEN 'queued' ELSE 'failed' END, \
                   finished_at = CASE WHEN cancel_requested = 0 AND attempt < max_attempts THEN NULL ELSE ? END, \
                   run_after = ?, error = CASE WHEN cancel_requested = 1 THEN error ELSE ? END, \
                   lease_owner = NULL, heartbeat_at = NULL, updated_at = ? \
                 WHERE job_id = ? AND attempt = ? AND status = 'running' AND heartbeat_at < ? RETURNING status",
            )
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
                insert_event(&mut tx, &job_id, attempt, "retry", &data, now).await?
            } else {
                let err = (status == JobStatus::Failed).then_some(&error);
                insert_event(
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

impl SqliteStore {
    async fn delete_capture_inner(
        &self,
        tenant: &str,
        id: &str,
        idle_only: bool,
    ) -> StoreResult<CaptureDeletion> {
        let mut tx = self.pool.begin().await?;
        // A write first: from here the transaction holds SQLite's write lock, so no job can be created for
        // the capture between the check below and the delete.
        let row = sqlx::query(
            "UPDATE capture SET updated_at = ? WHERE capture_id = ? AND tenant = ? \
             RETURNING capture_id, tenant, sha256, format, bytes, summary, created_at",
        )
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
        let users = sqlx::query(
            "SELECT job_id FROM job WHERE capture_id = ? AND (? OR status IN ('queued', 'running')) ORDER BY seq",
        )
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
        let jobs = sqlx::query("DELETE FROM job WHERE capture_id = ? RETURNING job_id")
            .bind(id)
            .fetch_all(&mut *tx)
            .await?
            .iter()
            .map(|r| r.try_get("job_id"))
            .collect::<Result<Vec<String>, _>>()?;
        sqlx::query("DELETE FROM capture WHERE capture_id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        let others: i64 = sqlx::query("SELECT COUNT(*) AS n FROM capture WHERE sha256 = ? AND format = ?")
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

impl JobStore for SqliteStore {
    fn ping(&self) -> StoreFuture<'_, ()> {
        Box::pin(async move {
            sqlx::query("SELECT 1").execute(&self.pool).await?;
            Ok(())
        })
    }

    fn put_capture(&self, c: CaptureRecord) -> StoreFuture<'_, (CaptureRecord, bool)> {
        Box::pin(async move {
            let inserted = sqlx::query(
                "INSERT INTO capture (capture_id, tenant, sha256, format, bytes, summary, created_at, updated_at) \
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT DO NOTHING",
            )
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
            let row = sqlx::query(
                "SELECT capture_id, tenant, sha256, format, bytes, summary, created_at FROM capture \
                 WHERE tenant = ? AND sha256 = ?",
            )
            .bind(&c.tenant)
            .bind(&c.sha256)
            .fetch_one(&self.pool)
            .await?;
            Ok((capture_from_row(&row)?, inserted == 1))
        })
    }

    fn get_capture<'a>(&'a self, tenant: &'a str, id: &'a str) -> StoreFuture<'a, Option<CaptureRecord>> {
        Box::pin(async move {
            let row = sqlx::query(
                "SELECT capture_id, tenant, sha256, format, bytes, summary, created_at FROM capture \
                 WHERE capture_id = ? AND tenant = ?",
            )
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
            let rows = sqlx::query(
                "SELECT capture_id, tenant FROM capture c WHERE created_at < ? \
                 AND NOT EXISTS (SELECT 1 FROM job j WHERE j.capture_id = c.capture_id) \
                 ORDER BY created_at LIMIT ?",
            )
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
            let rows = sqlx::query(job_select!(
                "WHERE tenant = ? AND (? IS NULL OR status = ?) AND seq < ? ORDER BY seq DESC LIMIT ?"
            ))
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
            let n: i64 = sqlx::query("SELECT COUNT(*) AS n FROM job WHERE status = 'queued' AND seq < ?")
                .bind(seq)
                .fetch_one(&self.pool)
                .await?
                .try_get("n")?;
            Ok(n + 1)
        })
    }

    fn delete_job<'a>(&'a self, tenant: &'a str, id: &'a str) -> StoreFuture<'a, bool> {
        Box::pin(async move {
            let r = sqlx::query("DELETE FROM job WHERE job_id = ? AND tenant = ?")
                .bind(id)
                .bind(tenant)
                .execute(&self.pool)
                .await?;
            Ok(r.rows_affected() == 1)
        })
    }

    fn cancel_job<'a>(&'a self, tenant: &'a str, id: &'a str, now: i64) -> StoreFuture<'a, CancelOutcome> {
        Box::pin(self.cancel_inner(tenant, id, now))
    }

    fn claim<'a>(&'a self, owner: &'a str, max_threads: i64, now: i64) -> StoreFuture<'a, Option<JobRecord>> {
        Box::pin(async move {
            // One statement: the sub-select and the update run under SQLite's single writer lock, so two
            // claimers never take the same row.
            let row = sqlx::query(job_returning!(
                "UPDATE job SET status = 'running', attempt = attempt + 1, lease_owner = ?, heartbeat_at = ?, \
                 attempt_started_at = ?, stage = NULL, progress = 0, stage_seconds = '{}', cancel_requested = 0, \
                 updated_at = ? \
                 WHERE job_id = (SELECT job_id FROM job WHERE status = 'queued' AND run_after <= ? AND threads <= ? \
                                 ORDER BY seq LIMIT 1) AND status = 'queued'"
            ))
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
            let row = sqlx::query(
                "UPDATE job SET heartbeat_at = ? WHERE job_id = ? AND attempt = ? AND status = 'running' \
                 RETURNING cancel_requested",
            )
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
            let r = sqlx::query(
                "UPDATE job SET stage = ?, progress = ?, updated_at = ? \
                 WHERE job_id = ? AND attempt = ? AND status = 'running'",
            )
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
            let r = sqlx::query(
                "UPDATE job SET stage_seconds = json_set(stage_seconds, '$.' || json_quote(?), json_array(?, ?)), \
                 updated_at = ? WHERE job_id = ? AND attempt = ? AND status = 'running'",
            )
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
            let e = insert_event(&mut tx, job_id, attempt, kind, &data, now).await?;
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
            let rows = sqlx::query(
                "SELECT event_id, job_id, attempt, kind, data, created_at FROM job_event \
                 WHERE job_id = ? AND event_id > ? ORDER BY event_id LIMIT ?",
            )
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
            let rows = sqlx::query(
                "SELECT name, attempt, bytes, sha256, content_type FROM artifact WHERE job_id = ? ORDER BY name",
            )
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
            let rows = sqlx::query("SELECT status, COUNT(*) AS n FROM job GROUP BY status")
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
            let rows = sqlx::query(
                "SELECT job_id, tenant FROM job WHERE status IN ('succeeded', 'failed', 'cancelled') \
                 AND finished_at < ? ORDER BY finished_at LIMIT ?",
            )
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

    async fn store_with_job(dir: &std::path::Path, max_attempts: i64) -> (SqliteStore, String) {
        let url = format!("sqlite://{}", dir.join("t.db").display());
        let store = SqliteStore::open(&url).await.unwrap();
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
        let dir = tempfile::tempdir().unwrap();
        let (store, id) = store_with_job(dir.path(), 3).await;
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

    #[tokio::test]
    async fn captures_in_use_stay_and_the_last_of_some_bytes_frees_them() {
        let dir = tempfile::tempdir().unwrap();
        let (store, id) = store_with_job(dir.path(), 1).await;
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
        let gone = |s: &SqliteStore, t: &'static str, c: &'static str, idle| {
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

    #[tokio::test]
    async fn retries_end_in_failed_and_keys_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let (store, id) = store_with_job(dir.path(), 2).await;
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
