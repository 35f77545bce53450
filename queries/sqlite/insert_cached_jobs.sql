-- Jobs answered from the result cache, many in one statement: ?1 is a JSON array of
-- {id, hash, name, spec, timeout_ms, tenant, key_id}; a job is inserted (succeeded and
-- cached) only if its result is stored. Answers the inserted ids.
INSERT INTO jobs (id, hash, name, spec, status, cached, progress, timeout_ms, created_at, finished_at,
                  tenant, key_id)
SELECT j.value ->> 'id', j.value ->> 'hash', j.value ->> 'name', j.value ->> 'spec', 'succeeded', 1, 1,
       j.value ->> 'timeout_ms', ?2, ?2, j.value ->> 'tenant', j.value ->> 'key_id'
FROM json_each(?1) AS j
WHERE EXISTS (SELECT 1 FROM results r WHERE r.hash = j.value ->> 'hash')
RETURNING id
