-- Renews the lease and records progress, fenced by the lease holder: no row means the
-- worker lost the job.
UPDATE jobs
SET lease_until = ?3, phase = COALESCE(?4, phase), progress = COALESCE(?5, progress)
WHERE id = ?1 AND locked_by = ?2 AND status = 'running'
RETURNING cancel_requested
