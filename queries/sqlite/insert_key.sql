INSERT INTO api_keys (id, tenant, scopes, token_hash, created_at, rate_limit, queue_limit)
VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)
