-- Job queue and result cache (PostgreSQL, shared by every instance).
-- Times are milliseconds since the Unix epoch.
CREATE TABLE results (
    hash        TEXT PRIMARY KEY,          -- SHA-256 of the normalised job + model version
    summary     TEXT NOT NULL,             -- engine summary, JSON
    series      TEXT NOT NULL,             -- time series, JSON {"t":[...],...}
    samples     BIGINT NOT NULL,
    created_at  BIGINT NOT NULL
);

CREATE TABLE jobs (
    seq              BIGSERIAL PRIMARY KEY,  -- submission order, list cursor
    id               TEXT NOT NULL UNIQUE,
    hash             TEXT NOT NULL,
    name             TEXT,
    batch_id         TEXT,
    spec             TEXT NOT NULL,        -- the job JSON as submitted
    status           TEXT NOT NULL CHECK (status IN ('queued','running','succeeded','failed','cancelled')),
    cached           BOOLEAN NOT NULL DEFAULT FALSE,
    phase            TEXT,
    progress         DOUBLE PRECISION NOT NULL DEFAULT 0,
    error            TEXT,
    attempts         BIGINT NOT NULL DEFAULT 0,
    locked_by        TEXT,
    lease_until      BIGINT,
    cancel_requested BOOLEAN NOT NULL DEFAULT FALSE,
    timeout_ms       BIGINT NOT NULL,
    created_at       BIGINT NOT NULL,
    started_at       BIGINT,
    finished_at      BIGINT
);

-- One active (queued or running) job per parameter hash: identical submissions attach.
CREATE UNIQUE INDEX jobs_active_hash ON jobs (hash) WHERE status IN ('queued', 'running');
CREATE INDEX jobs_status_seq ON jobs (status, seq);

CREATE TABLE batch_jobs (
    batch_id  TEXT NOT NULL,
    position  BIGINT NOT NULL,
    job_id    TEXT NOT NULL,
    PRIMARY KEY (batch_id, position)
);
