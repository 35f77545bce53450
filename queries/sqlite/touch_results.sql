-- Reads of many results (?1: a JSON array of hashes) at time ?2: each becomes the most
-- recently used (written at most once a minute).
UPDATE results SET last_used = ?2
WHERE hash IN (SELECT j.value FROM json_each(?1) AS j) AND last_used < ?2 - 60000
