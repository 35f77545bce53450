-- A new job; does nothing when an active job with the same hash exists (unique index
-- jobs_active_hash), in which case the submission attaches to that job.
INSERT INTO jobs (id, hash, name, batch_id, spec, status, cached, progress, timeout_ms, created_at, finished_at,
                  tenant, key_id)
VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)
ON CONFLICT DO NOTHING
