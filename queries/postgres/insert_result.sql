-- Results are keyed by parameter hash and outlive job records; the first one stays.
INSERT INTO results (hash, summary, series, samples, created_at)
VALUES ($1, $2, $3, $4, $5)
ON CONFLICT (hash) DO NOTHING
