-- The next result (by hash, after ?1) stored as JSON text before series were stored in
-- blocks.
SELECT hash, series FROM results WHERE layout IS NULL AND hash > ?1 ORDER BY hash LIMIT 1
