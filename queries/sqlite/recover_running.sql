-- At start-up of the single SQLite instance: jobs left running by a crashed process go
-- back to the queue (their attempt stays counted).
UPDATE jobs SET status = 'queued', locked_by = NULL, lease_until = NULL, progress = 0, phase = NULL
WHERE status = 'running'
