INSERT INTO api_keys (id, tenant, scopes, token_hash, created_at)
VALUES ($1, $2, $3, $4, $5)
