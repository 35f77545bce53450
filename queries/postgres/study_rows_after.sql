-- Recorded points after the cursor $2, in the order they were recorded.
SELECT p.idx, p.kind, p.axis_values, p.job_id, p.cached, p.status, p.metrics, p.error,
       p.warnings, p.done_seq, NULL::text AS job_status
FROM study_points p
WHERE p.study_id = $1 AND p.done_seq > $2
ORDER BY p.done_seq
LIMIT $3
