UPDATE study_points SET job_id = $3, created = $4, cached = $5
WHERE study_id = $1 AND idx = $2 AND job_id IS NULL
