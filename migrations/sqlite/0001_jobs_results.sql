-- Job queue and result cache (SQLite, single instance).
-- Times are milliseconds since the Unix epoch.
CREATE TABLE results (
    hash        TEXT PRIMARY KEY,          -- SHA-256 of the normalised job + model version
    summary     TEXT NOT NULL,             -- engine summary, JSON
    series      TEXT NOT NULL,             -- time series, JSON {"t":[...],...}
    samples     INTEGER NOT NULL,
    created_at  INTEGER NOT NULL
);

CREATE TABLE jobs (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,  -- submission order, list cursor
    id               TEXT NOT NULL UNIQUE,
    hash             TEXT NOT NULL,
    name             TEXT,
    batch_id         TEXT,
    spec             TEXT NOT NULL,        -- the job JSON as submitted
    status           TEXT NOT NULL CHECK (status IN ('queued','running','succeeded','failed','cancelled')),
    cached           INTEGER NOT NULL DEFAULT 0,
    phase            TEXT,
    progress         REAL NOT NULL DEFAULT 0,
    error            TEXT,
    attempts         INTEGER NOT NULL DEFAULT 0,
    locked_by        TEXT,
    lease_until      INTEGER,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    timeout_ms       INTEGER NOT NULL,
    created_at       INTEGER NOT NULL,
    started_at       INTEGER,
    finished_at      INTEGER
);

-- One active (queued or running) job per parameter hash: identical submissions attach.
CREATE UNIQUE INDEX jobs_active_hash ON jobs (hash) WHERE status IN ('queued', 'running');
CREATE INDEX jobs_status_seq ON jobs (status, seq);

CREATE TABLE batch_jobs (
    batch_id  TEXT NOT NULL,
    position  INTEGER NOT NULL,
    job_id    TEXT NOT NULL,
    PRIMARY KEY (batch_id, position)
);
