UPDATE jobs SET status = 'cancelled', error = ?2, finished_at = ?3
WHERE id = ?1 AND status = 'queued'
