DELETE FROM batch_jobs WHERE job_id NOT IN (SELECT id FROM jobs)
