-- API keys. A key's token is shown once, when it is created; the store keeps only the
-- SHA-256 of the token, by which a request's token is looked up.
CREATE TABLE api_keys (
    id          TEXT PRIMARY KEY,          -- the token's public part: mdk_<id>_<secret>
    tenant      TEXT NOT NULL,
    scopes      TEXT NOT NULL,             -- comma-separated: submit, read, admin
    token_hash  TEXT NOT NULL UNIQUE,      -- hex SHA-256 of the whole token
    created_at  BIGINT NOT NULL,
    revoked_at  BIGINT
);
