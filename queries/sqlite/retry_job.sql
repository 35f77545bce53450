-- Back to the queue after an attempt that failed for a reason that may not recur (its
-- worker process died); the attempt counts.
UPDATE jobs
SET status = 'queued', locked_by = NULL, lease_until = NULL, progress = 0, phase = NULL
WHERE id = ?1 AND locked_by = ?2 AND status = 'running'
