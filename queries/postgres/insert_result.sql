-- Results are keyed by parameter hash and outlive job records; the first one stays. The
-- series is in series_blocks; `series` holds text only for results stored before them.
INSERT INTO results (hash, summary, series, samples, created_at, layout, bytes, last_used)
VALUES ($1, $2, '', $3, $4, $5, $6, $4)
ON CONFLICT (hash) DO NOTHING
