-- Design studies. A study is its JSON (`spec`) and its points; each point is an ordinary
-- job once it is submitted (`job_id`), and its outcome is recorded on the point once the
-- job has finished (`status`, `metrics`, `done_seq`), so that reading a study's table
-- never reads result summaries. `points` counts the study's points (design points first,
-- then frontier points round by round); `recorded` numbers the recorded outcomes, the
-- cursor of the study's event stream.
CREATE TABLE studies (
    seq          BIGSERIAL PRIMARY KEY,
    id           TEXT NOT NULL UNIQUE,
    tenant       TEXT NOT NULL DEFAULT '',
    key_id       TEXT,
    name         TEXT,
    spec         TEXT NOT NULL,
    state        TEXT NOT NULL CHECK (state IN ('running', 'done', 'cancelled', 'failed')),
    error        TEXT,
    points       BIGINT NOT NULL,
    recorded     BIGINT NOT NULL DEFAULT 0,
    created_at   BIGINT NOT NULL,
    finished_at  BIGINT
);
CREATE INDEX studies_running ON studies (state) WHERE state = 'running';

CREATE TABLE study_points (
    study_id     TEXT NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    idx          BIGINT NOT NULL,
    kind         TEXT NOT NULL,              -- 'grid' (a point of the design) or 'frontier'
    axis_values  TEXT NOT NULL,              -- JSON array, one value per axis
    hash         TEXT NOT NULL,              -- the point's parameter hash
    job_id       TEXT,                       -- null until submitted
    created      BOOLEAN NOT NULL DEFAULT FALSE, -- this study's submission queued the job
    cached       BOOLEAN NOT NULL DEFAULT FALSE, -- answered from the result cache
    status       TEXT,                       -- the job's final status, once recorded
    metrics      TEXT,                       -- JSON array of the study's columns
    error        TEXT,
    warnings     TEXT,                       -- JSON array of strings
    done_seq     BIGINT,                    -- order of recording, from 1
    PRIMARY KEY (study_id, idx)
);
CREATE INDEX study_points_open ON study_points (study_id, idx) WHERE status IS NULL;
CREATE INDEX study_points_done ON study_points (study_id, done_seq) WHERE done_seq IS NOT NULL;

-- A job another submission attached to: cancelling one study does not cancel it.
ALTER TABLE jobs ADD COLUMN shared BOOLEAN NOT NULL DEFAULT FALSE;
