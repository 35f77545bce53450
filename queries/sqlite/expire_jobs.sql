-- Retention: finished job records older than ?1 go (their results stay, as the cache).
DELETE FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') AND finished_at < ?1
