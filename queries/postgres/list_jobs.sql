-- Every tenant's jobs, newest first; the cursor is the seq of the last job of the
-- previous page.
SELECT j.seq, j.id, j.hash, j.name, j.batch_id, j.status, j.cached, j.phase, j.progress, j.error, j.attempts,
       j.cancel_requested, j.timeout_ms, j.created_at, j.started_at, j.finished_at, j.tenant,
       NULL::text AS summary, r.samples AS samples
FROM jobs j LEFT JOIN results r ON r.hash = j.hash AND j.status = 'succeeded'
WHERE ($1::text IS NULL OR j.status = $1) AND ($2::bigint IS NULL OR j.seq < $2)
ORDER BY j.seq DESC
LIMIT $3
