-- Points of a study whose result is stored.
SELECT count(*) FROM study_points p
WHERE p.study_id = ?1 AND EXISTS (SELECT 1 FROM results r WHERE r.hash = p.hash)
