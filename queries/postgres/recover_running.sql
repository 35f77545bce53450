-- At start-up of the single SQLite instance: jobs left running by a crashed process go
-- back to the queue (their attempt stays counted). Not used on PostgreSQL, where other
-- instances may hold running jobs: there expired leases are reclaimed instead.
UPDATE jobs SET status = 'queued', locked_by = NULL, lease_until = NULL, progress = 0, phase = NULL
WHERE status = 'running'
