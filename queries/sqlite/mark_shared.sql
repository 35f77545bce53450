UPDATE jobs SET shared = 1 WHERE id = ?1 AND shared = 0
