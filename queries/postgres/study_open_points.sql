-- The submitted points whose outcome is not recorded yet, with their job's status, and
-- the summary of those that succeeded (by hash: also when the job record has expired).
SELECT p.idx, p.job_id, j.status AS job_status, j.error AS job_error,
       r.summary AS summary
FROM study_points p
LEFT JOIN jobs j ON j.id = p.job_id
LEFT JOIN results r ON r.hash = p.hash AND (j.status = 'succeeded' OR j.id IS NULL)
WHERE p.study_id = $1 AND p.status IS NULL AND p.job_id IS NOT NULL
ORDER BY p.idx
