SELECT j.seq, j.id, j.hash, j.name, j.batch_id, j.status, j.cached, j.phase, j.progress, j.error, j.attempts,
       j.cancel_requested, j.timeout_ms, j.created_at, j.started_at, j.finished_at, j.tenant,
       NULL AS summary, NULL AS samples
FROM jobs j
WHERE j.hash = ?1 AND j.status IN ('queued', 'running')
