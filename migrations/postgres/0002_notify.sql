-- Instances notice new work and job changes at once through LISTEN/NOTIFY instead of
-- waiting for their next poll. Channels carry a tag of the schema (the first 16 hex digits
-- of its MD5: channel names are limited to 63 bytes), so that instances sharing a database
-- but not a schema (tests, staging next to production) do not wake each other.
--   meshdeploy_work_<tag>:    a job became queued (submitted or put back);
--   meshdeploy_changes_<tag>: a job's status, phase or progress changed (payload: id).
CREATE FUNCTION meshdeploy_notify_jobs() RETURNS trigger AS $$
BEGIN
    IF NEW.status = 'queued' AND (TG_OP = 'INSERT' OR OLD.status IS DISTINCT FROM 'queued') THEN
        PERFORM pg_notify('meshdeploy_work_' || left(md5(current_schema()), 16), '');
    END IF;
    IF TG_OP = 'INSERT'
       OR NEW.status IS DISTINCT FROM OLD.status
       OR NEW.phase IS DISTINCT FROM OLD.phase
       OR NEW.progress IS DISTINCT FROM OLD.progress THEN
        PERFORM pg_notify('meshdeploy_changes_' || left(md5(current_schema()), 16), NEW.id);
    END IF;
    RETURN NEW;
END;
$$ LANGUAGE plpgsql;

CREATE TRIGGER jobs_notify
AFTER INSERT OR UPDATE ON jobs
FOR EACH ROW EXECUTE FUNCTION meshdeploy_notify_jobs();
