-- A tenant's studies (every study when $1 is null), newest first.
SELECT id, tenant, key_id, name, spec, state, error, points, recorded, created_at, finished_at
FROM studies
WHERE ($1::text IS NULL OR tenant = $1)
ORDER BY seq DESC
LIMIT $2
