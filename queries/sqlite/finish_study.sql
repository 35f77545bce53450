UPDATE studies SET state = ?2, error = ?3, finished_at = ?4 WHERE id = ?1 AND state = 'running'
