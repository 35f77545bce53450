-- Checkpoint at shutdown: back to the queue, this attempt not counted.
UPDATE jobs
SET status = 'queued', locked_by = NULL, lease_until = NULL, progress = 0, phase = NULL,
    attempts = attempts - 1
WHERE id = ?1 AND locked_by = ?2 AND status = 'running'
