-- Queued plus running jobs of one API key (its queue quota).
SELECT COUNT(*) FROM jobs WHERE key_id = ?1 AND status IN ('queued', 'running')
