INSERT INTO studies (id, tenant, key_id, name, spec, state, points, created_at)
VALUES ($1, $2, $3, $4, $5, 'running', $6, $7)
