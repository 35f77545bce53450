-- A running job is stopped by its worker, which sees this flag (in-process at once,
-- from another instance on its next heartbeat).
UPDATE jobs SET cancel_requested = 1 WHERE id = ?1 AND status = 'running'
