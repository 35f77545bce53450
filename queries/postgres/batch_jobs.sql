SELECT j.seq, j.id, j.hash, j.name, j.batch_id, j.status, j.cached, j.phase, j.progress, j.error, j.attempts,
       j.cancel_requested, j.timeout_ms, j.created_at, j.started_at, j.finished_at, j.tenant,
       NULL::text AS summary, r.samples AS samples
FROM batch_jobs b
JOIN jobs j ON j.id = b.job_id
LEFT JOIN results r ON r.hash = j.hash AND j.status = 'succeeded'
WHERE b.batch_id = $1
ORDER BY b.position
