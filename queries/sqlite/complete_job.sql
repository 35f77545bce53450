UPDATE jobs
SET status = 'succeeded', cached = ?3, progress = 1, finished_at = ?4, locked_by = NULL,
    lease_until = NULL
WHERE id = ?1 AND locked_by = ?2 AND status = 'running'
