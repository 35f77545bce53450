SELECT id, tenant, scopes, created_at, revoked_at, rate_limit, queue_limit FROM api_keys ORDER BY created_at, id
