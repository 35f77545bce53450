-- Reads of many results ($1: a JSON array of hashes) at time $2: each becomes the most
-- recently used (written at most once a minute).
UPDATE results SET last_used = $2
WHERE hash IN (SELECT json_array_elements_text($1::JSON)) AND last_used < $2 - 60000
