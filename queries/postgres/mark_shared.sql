UPDATE jobs SET shared = TRUE WHERE id = $1 AND NOT shared
