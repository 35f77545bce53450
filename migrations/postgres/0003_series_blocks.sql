-- Series in chunks: one compressed block per column and chunk of rows, so that no single
-- value comes near PostgreSQL's 1 GB field limit and a reader holds one chunk at a time.
-- `layout` (JSON: columns, rows, rows per chunk) describes the blocks; it is null only for
-- a result stored before, as JSON text in `series`, which the store converts when it opens.
ALTER TABLE results ADD COLUMN layout TEXT;

CREATE TABLE series_blocks (
    hash   TEXT NOT NULL REFERENCES results (hash) ON DELETE CASCADE,
    chunk  BIGINT NOT NULL,
    col    BIGINT NOT NULL,
    data   BYTEA NOT NULL,
    PRIMARY KEY (hash, chunk, col)
);
