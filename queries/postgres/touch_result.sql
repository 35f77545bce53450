-- A read of the result: it becomes the most recently used (written at most once a minute).
UPDATE results SET last_used = $2 WHERE hash = $1 AND last_used < $2 - 60000
