-- The service's bootstrap schema: captures, jobs (the durable queue), their events, artifacts and
-- idempotency keys. Times are milliseconds since the Unix epoch (UTC). Never edit once applied.

CREATE TABLE capture (
    capture_id  TEXT PRIMARY KEY NOT NULL,
    tenant      TEXT NOT NULL,
    -- sha256 of the uploaded bytes; the file lives under this name, shared by tenants.
    sha256      TEXT NOT NULL,
    format      TEXT NOT NULL CHECK (format IN ('zip', 'tar.gz')),
    bytes       INTEGER NOT NULL,
    summary     TEXT NOT NULL,
    created_at  INTEGER NOT NULL,
    updated_at  INTEGER NOT NULL,
    CONSTRAINT capture_tenant_sha256 UNIQUE (tenant, sha256)
);

CREATE TABLE job (
    -- Creation order: newest-first listing and its cursor, and FIFO claims.
    seq               INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id            TEXT NOT NULL,
    tenant            TEXT NOT NULL,
    capture_id        TEXT NOT NULL REFERENCES capture (capture_id),
    status            TEXT NOT NULL
                      CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    -- The job's request as accepted (garments, preset, options), JSON.
    request           TEXT NOT NULL,
    threads           INTEGER NOT NULL CHECK (threads >= 1),
    stage             TEXT,
    progress          REAL NOT NULL DEFAULT 0,
    -- Incremented by every claim; the fencing token of the attempt that holds the lease.
    attempt           INTEGER NOT NULL DEFAULT 0,
    max_attempts      INTEGER NOT NULL CHECK (max_attempts >= 1),
    run_after         INTEGER NOT NULL,
    lease_owner       TEXT,
    heartbeat_at      INTEGER,
    cancel_requested  INTEGER NOT NULL DEFAULT 0,
    -- Seconds per finished stage of the current attempt, JSON object.
    stage_seconds     TEXT NOT NULL DEFAULT '{}',
    -- Problem object of the last failure, JSON.
    error             TEXT,
    -- The attempt whose artifacts are published (its folder is the one served).
    published_attempt INTEGER,
    created_at        INTEGER NOT NULL,
    attempt_started_at INTEGER,
    finished_at       INTEGER,
    updated_at        INTEGER NOT NULL,
    CONSTRAINT job_id_unique UNIQUE (job_id)
);
CREATE INDEX job_claim ON job (status, run_after, seq);
CREATE INDEX job_tenant_seq ON job (tenant, seq);
CREATE INDEX job_tenant_status_seq ON job (tenant, status, seq);

CREATE TABLE job_event (
    -- Global and increasing: the SSE id, so Last-Event-ID replays exactly what was missed.
    event_id    INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id      TEXT NOT NULL REFERENCES job (job_id) ON DELETE CASCADE,
    attempt     INTEGER NOT NULL,
    kind        TEXT NOT NULL,
    data        TEXT NOT NULL,
    created_at  INTEGER NOT NULL
);
CREATE INDEX job_event_job ON job_event (job_id, event_id);

CREATE TABLE artifact (
    job_id       TEXT NOT NULL REFERENCES job (job_id) ON DELETE CASCADE,
    name         TEXT NOT NULL,
    attempt      INTEGER NOT NULL,
    bytes        INTEGER NOT NULL,
    sha256       TEXT NOT NULL,
    content_type TEXT NOT NULL,
    created_at   INTEGER NOT NULL,
    updated_at   INTEGER NOT NULL,
    PRIMARY KEY (job_id, name)
);

CREATE TABLE idempotency_key (
    tenant       TEXT NOT NULL,
    key          TEXT NOT NULL,
    -- sha256 of the canonical request body: the same key with another body is refused.
    fingerprint  TEXT NOT NULL,
    job_id       TEXT NOT NULL REFERENCES job (job_id) ON DELETE CASCADE,
    created_at   INTEGER NOT NULL,
    updated_at   INTEGER NOT NULL,
    PRIMARY KEY (tenant, key)
);
