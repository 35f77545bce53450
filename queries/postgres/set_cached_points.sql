-- Points of study $1 answered from the cache: $2 is a JSON array of {idx, id}, each point
-- and its (cached) job.
UPDATE study_points AS p SET job_id = j ->> 'id', created = FALSE, cached = TRUE
FROM json_array_elements($2::JSON) AS j
WHERE p.study_id = $1 AND p.idx = (j ->> 'idx')::BIGINT AND p.job_id IS NULL
