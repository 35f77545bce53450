SELECT id, tenant, key_id, name, spec, state, error, points, recorded, created_at, finished_at
FROM studies
WHERE id = ?1
