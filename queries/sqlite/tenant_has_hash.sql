-- Whether a tenant has a job record with this parameter hash (the results it may read).
SELECT EXISTS (SELECT 1 FROM jobs WHERE tenant = ?1 AND hash = ?2)
