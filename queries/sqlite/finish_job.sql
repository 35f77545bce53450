-- Failed or cancelled, fenced by the lease holder.
UPDATE jobs
SET status = ?3, error = ?4, finished_at = ?5, locked_by = NULL, lease_until = NULL
WHERE id = ?1 AND locked_by = ?2 AND status = 'running'
