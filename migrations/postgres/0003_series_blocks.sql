-- Series in chunks: one compressed block per column and chunk of rows, so that no single
-- value comes near PostgreSQL's 1 GB field limit and a reader holds one chunk at a time.
-- `layout` (JSON: columns, rows, rows per chunk) describes the blocks; it is null only for
-- a result stored before, as JSON text in `series`, which the store converts when it opens.
ALTER TABLE results ADD COLUMN layout TEXT;
-- The result cache's accounting: stored bytes (summary and blocks) and the last use [ms],
-- by which the least recently used results go first beyond the cache's size limit.
ALTER TABLE results ADD COLUMN bytes BIGINT NOT NULL DEFAULT 0;
ALTER TABLE results ADD COLUMN last_used BIGINT NOT NULL DEFAULT 0;
CREATE INDEX results_last_used ON results (last_used);
-- Which jobs pin a result.
CREATE INDEX jobs_hash ON jobs (hash);

CREATE TABLE series_blocks (
    hash   TEXT NOT NULL REFERENCES results (hash) ON DELETE CASCADE,
    chunk  BIGINT NOT NULL,
    col    BIGINT NOT NULL,
    data   BYTEA NOT NULL,
    PRIMARY KEY (hash, chunk, col)
);
