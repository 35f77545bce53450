-- The least recently used results that no job pins: none queued or running with the
-- hash, none finished with it at or after $1.
SELECT hash, bytes FROM results r
WHERE NOT EXISTS (
    SELECT 1 FROM jobs j
    WHERE j.hash = r.hash AND (j.status IN ('queued', 'running') OR j.finished_at >= $1)
)
ORDER BY last_used, hash
LIMIT 100
