-- Points not submitted yet, in order: those whose result is stored (?2 true) or the
-- others.
SELECT p.idx, p.axis_values, p.hash FROM study_points p
WHERE p.study_id = ?1 AND p.job_id IS NULL AND p.status IS NULL
  AND (EXISTS (SELECT 1 FROM results r WHERE r.hash = p.hash)) = ?2
ORDER BY p.idx
LIMIT ?3
