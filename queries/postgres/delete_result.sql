-- Its series blocks go with it (ON DELETE CASCADE).
DELETE FROM results WHERE hash = $1
