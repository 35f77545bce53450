-- Adds $2 points to a running study that still has $3: the instance whose round this is
-- adds them, any other finds the count changed and adds nothing.
UPDATE studies SET points = points + $2 WHERE id = $1 AND points = $3 AND state = 'running'
