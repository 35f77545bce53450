-- Jobs answered from the result cache, many in one statement: $1 is a JSON array of
-- {id, hash, name, spec, timeout_ms, tenant, key_id}; a job is inserted (succeeded and
-- cached) only if its result is stored. Answers the inserted ids.
INSERT INTO jobs (id, hash, name, spec, status, cached, progress, timeout_ms, created_at, finished_at,
                  tenant, key_id)
SELECT j ->> 'id', j ->> 'hash', j ->> 'name', j ->> 'spec', 'succeeded', TRUE, 1,
       (j ->> 'timeout_ms')::BIGINT, $2, $2, j ->> 'tenant', j ->> 'key_id'
FROM json_array_elements($1::JSON) AS j
WHERE EXISTS (SELECT 1 FROM results r WHERE r.hash = j ->> 'hash')
RETURNING id
