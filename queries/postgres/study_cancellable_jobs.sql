-- The active jobs this study queued that no other submission shares.
SELECT p.job_id
FROM study_points p JOIN jobs j ON j.id = p.job_id
WHERE p.study_id = $1 AND p.created AND p.status IS NULL AND NOT j.shared
  AND j.status IN ('queued', 'running')
