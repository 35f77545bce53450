SELECT id, tenant, scopes, created_at, revoked_at FROM api_keys WHERE token_hash = $1
