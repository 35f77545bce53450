-- Reserves $2 numbers of recorded outcomes; returns the last one.
UPDATE studies SET recorded = recorded + $2 WHERE id = $1 RETURNING recorded
