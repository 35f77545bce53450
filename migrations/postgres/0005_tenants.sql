-- Tenants and quotas. A job belongs to the tenant of the key that submitted it (''
-- when the server asks for no keys); its parameter hash includes the tenant, so results
-- and cache hits never cross tenants. `key_id` counts a key's active jobs against its
-- queue quota. A key's own quotas, when set, replace the server's defaults. Jobs stored
-- before this migration belong to no tenant (''): a server without keys sees them, a
-- key's tenant does not.
ALTER TABLE jobs ADD COLUMN tenant TEXT NOT NULL DEFAULT '';
ALTER TABLE jobs ADD COLUMN key_id TEXT;
CREATE INDEX jobs_tenant_seq ON jobs (tenant, seq);
CREATE INDEX jobs_tenant_hash ON jobs (tenant, hash);
CREATE INDEX jobs_key_active ON jobs (key_id) WHERE status IN ('queued', 'running');
ALTER TABLE api_keys ADD COLUMN rate_limit  DOUBLE PRECISION;  -- requests per second
ALTER TABLE api_keys ADD COLUMN queue_limit BIGINT;           -- queued plus running jobs
