SELECT COUNT(*) FROM jobs WHERE status IN ('queued', 'running')
