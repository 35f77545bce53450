-- Takes the oldest queued job (or a running one whose lease expired) and leases it to
-- worker $1 until $2 + $3. SKIP LOCKED lets concurrent instances claim different jobs.
UPDATE jobs
SET status = 'running', locked_by = $1, lease_until = $2 + $3, attempts = attempts + 1,
    started_at = $2, progress = 0, phase = NULL
WHERE seq = (
    SELECT seq FROM jobs
    WHERE status = 'queued' OR (status = 'running' AND lease_until < $2)
    ORDER BY seq
    LIMIT 1
    FOR UPDATE SKIP LOCKED
)
RETURNING id, hash, spec, timeout_ms, attempts, cancel_requested
