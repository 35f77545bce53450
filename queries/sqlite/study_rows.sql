-- Every point of a study, in order, with the live status of its job while unrecorded.
SELECT p.idx, p.kind, p.axis_values, p.job_id, p.cached, p.status, p.metrics, p.error,
       p.warnings, p.done_seq, j.status AS job_status
FROM study_points p
LEFT JOIN jobs j ON j.id = p.job_id AND p.status IS NULL
WHERE p.study_id = ?1
ORDER BY p.idx
