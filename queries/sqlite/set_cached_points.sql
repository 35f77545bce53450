-- Points of study ?1 answered from the cache: ?2 is a JSON array of {idx, id}, each point
-- and its (cached) job. Materialized first: SQLite then joins through an index of its
-- own rather than scanning the array once per point.
WITH n (idx, id) AS MATERIALIZED (
    SELECT j.value ->> 'idx', j.value ->> 'id' FROM json_each(?2) AS j
)
UPDATE study_points SET job_id = n.id, created = 0, cached = 1
FROM n
WHERE study_points.study_id = ?1 AND study_points.idx = n.idx AND study_points.job_id IS NULL
