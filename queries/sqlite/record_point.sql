UPDATE study_points SET status = ?3, metrics = ?4, error = ?5, warnings = ?6, done_seq = ?7
WHERE study_id = ?1 AND idx = ?2 AND status IS NULL
