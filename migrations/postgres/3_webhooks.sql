-- Webhooks: each tenant's signing secret, and the outbox of deliveries. A delivery row is written in the
-- transaction that writes its event, so a crash can lose neither; its attempts are kept for the API.

CREATE TABLE webhook_secret (
    tenant      TEXT PRIMARY KEY NOT NULL,
    -- `whsec_` + base64 of the key, as Standard Webhooks writes it.
    secret      TEXT NOT NULL,
    created_at  BIGINT NOT NULL,
    updated_at  BIGINT NOT NULL
);

CREATE TABLE webhook_delivery (
    -- Sent as `webhook-id`: the same on every attempt, so receivers can deduplicate.
    delivery_id     TEXT PRIMARY KEY NOT NULL,
    job_id          TEXT NOT NULL REFERENCES job (job_id) ON DELETE CASCADE,
    event_id        BIGINT NOT NULL REFERENCES job_event (event_id) ON DELETE CASCADE,
    tenant          TEXT NOT NULL,
    url             TEXT NOT NULL,
    kind            TEXT NOT NULL,
    status          TEXT NOT NULL CHECK (status IN ('pending', 'delivered', 'failed')),
    -- Attempts started; the fencing token of the one in flight.
    attempts        BIGINT NOT NULL DEFAULT 0,
    -- When a pending delivery is due; while an attempt is in flight, when its lease runs out.
    next_attempt_at BIGINT NOT NULL,
    -- The signed body, fixed by the first attempt so every retry sends the same bytes.
    body            BYTEA,
    created_at      BIGINT NOT NULL,
    updated_at      BIGINT NOT NULL,
    CONSTRAINT webhook_delivery_event UNIQUE (event_id)
);
CREATE INDEX webhook_delivery_due ON webhook_delivery (status, next_attempt_at);
-- A job's deliveries in event order (listing, and one at a time per job), and its last progress one.
CREATE INDEX webhook_delivery_job ON webhook_delivery (job_id, event_id);
CREATE INDEX webhook_delivery_job_kind ON webhook_delivery (job_id, kind, created_at);

CREATE TABLE webhook_attempt (
    delivery_id  TEXT NOT NULL REFERENCES webhook_delivery (delivery_id) ON DELETE CASCADE,
    attempt      BIGINT NOT NULL,
    started_at   BIGINT NOT NULL,
    -- NULL while in flight, or when the process stopped during the attempt.
    finished_at  BIGINT,
    -- The receiver's HTTP status; NULL when none came (network error, timeout, refused address).
    status_code  BIGINT,
    error        TEXT,
    created_at   BIGINT NOT NULL,
    updated_at   BIGINT NOT NULL,
    PRIMARY KEY (delivery_id, attempt)
);
