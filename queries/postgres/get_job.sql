SELECT j.seq, j.id, j.hash, j.name, j.batch_id, j.status, j.cached, j.phase, j.progress, j.error, j.attempts,
       j.cancel_requested, j.timeout_ms, j.created_at, j.started_at, j.finished_at, j.tenant,
       r.summary AS summary, r.samples AS samples
FROM jobs j LEFT JOIN results r ON r.hash = j.hash AND j.status = 'succeeded'
WHERE j.id = $1
