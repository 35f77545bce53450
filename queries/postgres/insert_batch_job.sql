INSERT INTO batch_jobs (batch_id, position, job_id) VALUES ($1, $2, $3)
