//! The persisted job queue and result cache: one [`Store`] trait, with SQLite (the
//! single-instance default) and PostgreSQL (shared by several instances) behind it.
//!
//! Jobs are rows of `jobs` with a status (`queued`, `running`, `succeeded`, `failed`,
//! `cancelled`); results are rows of `results` keyed by the parameter hash, so they outlive
//! the job records that produced them. The queue semantics are those of a lease queue:
//!
//! - a worker claims the oldest queued job (or a running one whose lease expired) and holds
//!   it until `lease_until`, renewing the lease with every [`Store::heartbeat`];
//! - completing, failing, requeueing and progress updates are fenced by the lease holder
//!   (`WHERE id = ? AND locked_by = ?`): zero rows means the worker lost the job;
//! - submission is idempotent by parameter hash through the unique partial index
//!   `jobs_active_hash` (one queued-or-running job per hash), not a check-then-insert;
//! - attempts are counted at every claim.
//!
//! A result's series is stored in compressed blocks, a chunk of rows per column
//! ([`series`]), and read a chunk at a time ([`Store::series_chunk`],
//! [`Store::series_block`]).
//!
//! The SQL lives in `queries/{sqlite,postgres}/*.sql`, one file per operation, next to the
//! migrations in `migrations/{sqlite,postgres}/`.

mod backend;
pub mod series;

use std::sync::Arc;

use serde::{Deserialize, Serialize};

pub use backend::{PostgresStore, SqliteStore};
pub use series::{EncodedSeries, SeriesLayout};

use crate::auth::ApiKey;

meshdeploy_engine::named_enum! {
    /// Status of a job. Its name is the one string form of the status: the `status` column,
    /// the REST field and query parameter, and SSE event names.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
    pub enum JobStatus {
        /// Waiting for a worker.
        Queued => "queued",
        /// Claimed by a worker and computing.
        Running => "running",
        /// Finished with a result.
        Succeeded => "succeeded",
        /// Finished without a result; `error` says why.
        Failed => "failed",
        /// Cancelled by request.
        Cancelled => "cancelled",
    }
}

/// The schema of a status: a string, one of the names. Stated by hand from
/// [`JobStatus::NAMES`], the serde form, which the derive would not see through the
/// `named_enum!` macro (it would state the variants' Rust names).
impl utoipa::PartialSchema for JobStatus {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, Type};
        ObjectBuilder::new()
            .schema_type(Type::String)
            .enum_values(Some(JobStatus::NAMES))
            .description(Some(
                "Status of a job: queued, running, succeeded, failed or cancelled",
            ))
            .into()
    }
}

impl utoipa::ToSchema for JobStatus {}

impl JobStatus {
    /// Succeeded, failed or cancelled: nothing will change any more.
    pub fn is_terminal(self) -> bool {
        matches!(self, Self::Succeeded | Self::Failed | Self::Cancelled)
    }
}

/// A job row (with the summary and sample count of its result once it succeeded).
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct JobRecord {
    /// Submission order; the list cursor.
    pub seq: i64,
    pub id: String,
    pub hash: String,
    pub name: Option<String>,
    pub batch_id: Option<String>,
    #[sqlx(try_from = "String")]
    pub status: StatusColumn,
    pub cached: bool,
    pub phase: Option<String>,
    pub progress: f64,
    pub error: Option<String>,
    pub attempts: i64,
    pub cancel_requested: bool,
    pub timeout_ms: i64,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    /// The tenant of the key that submitted the job (`""` when the server asks for none).
    pub tenant: String,
    /// Engine summary (JSON text), only from [`Store::get_job`] of a succeeded job.
    pub summary: Option<String>,
    pub samples: Option<i64>,
}

impl JobRecord {
    pub fn status(&self) -> JobStatus {
        self.status.0
    }

    /// The phase of the latest progress report, if any (and if this version knows it).
    pub fn phase(&self) -> Option<meshdeploy_engine::Phase> {
        self.phase.as_deref().and_then(|p| p.parse().ok())
    }
}

/// The `status` column, decoded from its text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusColumn(pub JobStatus);

impl TryFrom<String> for StatusColumn {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
            .map(StatusColumn)
            .map_err(|_| format!("unknown job status {s:?} in the database"))
    }
}

/// What a submission inserts.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub id: String,
    pub hash: String,
    pub name: Option<String>,
    pub batch_id: Option<String>,
    /// The job JSON as submitted.
    pub spec: String,
    /// Per-job time limit [ms].
    pub timeout_ms: i64,
    /// The submitting key's tenant (`""` without keys); part of `hash` already.
    pub tenant: String,
    /// The submitting key, whose queue quota the job counts against.
    pub key_id: Option<String>,
}

/// How a submission was taken.
#[derive(Debug, Clone, PartialEq)]
pub enum Submission {
    /// A new queued job.
    Queued(JobRecord),
    /// An identical job was already queued or running; this is that job.
    Attached(JobRecord),
    /// The result was already stored: a new job record, succeeded and `cached`.
    Cached(JobRecord),
}

/// How a study point's job was submitted ([`Store::submit_points`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PointSubmission {
    pub job_id: String,
    pub how: SubmittedAs,
}

/// The kind of a [`Submission`], without the job's record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SubmittedAs {
    Queued,
    Attached,
    Cached,
}

impl Submission {
    pub fn job(&self) -> &JobRecord {
        match self {
            Self::Queued(j) | Self::Attached(j) | Self::Cached(j) => j,
        }
    }
    pub fn into_job(self) -> JobRecord {
        match self {
            Self::Queued(j) | Self::Attached(j) | Self::Cached(j) => j,
        }
    }
}

/// A job leased to a worker.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct Claimed {
    pub id: String,
    pub hash: String,
    pub spec: String,
    pub timeout_ms: i64,
    /// Attempts including this one.
    pub attempts: i64,
    pub cancel_requested: bool,
}

/// A result to store: the summary and the encoded series.
#[derive(Debug, Clone, PartialEq)]
pub struct NewResult {
    pub hash: String,
    /// Engine summary, JSON text.
    pub summary: String,
    pub series: EncodedSeries,
}

/// A stored result: its summary and the layout of its series, whose blocks
/// [`Store::series_chunk`] and [`Store::series_block`] read.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredResult {
    pub hash: String,
    /// Engine summary, JSON text.
    pub summary: String,
    pub samples: i64,
    pub layout: SeriesLayout,
}

/// Outcome of a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heartbeat {
    /// The worker still holds the job; `cancel_requested` tells it to stop.
    Held { cancel_requested: bool },
    /// The lease was lost (expired and taken by another worker, or the job was finished).
    Lost,
}

/// How a job ended, for [`Store::finish`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    Failed,
    Cancelled,
}

/// A design study to store: its JSON and who submitted it (see
/// [`crate::service::study`]).
#[derive(Debug, Clone)]
pub struct NewStudy {
    pub id: String,
    /// The submitting key's tenant (`""` without keys).
    pub tenant: String,
    pub key_id: Option<String>,
    pub name: Option<String>,
    /// The study JSON as submitted.
    pub spec: String,
    pub created_at: i64,
}

/// A point of a study to store: its place, kind, axis values and parameter hash.
#[derive(Debug, Clone)]
pub struct NewPoint {
    pub idx: i64,
    /// `grid` (a point of the design) or `frontier`.
    pub kind: String,
    /// JSON array, one value per axis.
    pub axis_values: String,
    pub hash: String,
}

/// A study row.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct StudyRecord {
    pub id: String,
    pub tenant: String,
    pub key_id: Option<String>,
    pub name: Option<String>,
    /// The study JSON as submitted.
    pub spec: String,
    /// `running`, `done`, `cancelled` or `failed`.
    pub state: String,
    pub error: Option<String>,
    /// Points so far (design points, then frontier points).
    pub points: i64,
    /// Outcomes recorded so far: the last event id of the study's stream.
    pub recorded: i64,
    pub created_at: i64,
    pub finished_at: Option<i64>,
}

/// A submitted point whose outcome is not recorded yet, with its job's status (`None`
/// when the job record has expired) and, once succeeded, the result's summary.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct OpenPoint {
    pub idx: i64,
    pub job_id: String,
    pub job_status: Option<String>,
    pub job_error: Option<String>,
    pub summary: Option<String>,
}

/// A point not submitted yet.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct PendingPoint {
    pub idx: i64,
    pub axis_values: String,
    pub hash: String,
}

/// The recorded outcome of a point whose job has finished.
#[derive(Debug, Clone, PartialEq)]
pub struct PointOutcome {
    pub idx: i64,
    pub status: JobStatus,
    /// JSON array of the study's columns.
    pub metrics: String,
    pub error: Option<String>,
    /// JSON array of strings.
    pub warnings: String,
}

/// A point of a study as its table shows it: the recorded outcome, or the live status of
/// its job (`job_status`) while there is none.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct StudyPointRow {
    pub idx: i64,
    pub kind: String,
    pub axis_values: String,
    pub job_id: Option<String>,
    pub cached: bool,
    pub status: Option<String>,
    pub metrics: Option<String>,
    pub error: Option<String>,
    pub warnings: Option<String>,
    pub done_seq: Option<i64>,
    pub job_status: Option<String>,
}

/// A database failure (connection, SQL, migration).
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Sql(#[from] sqlx::Error),
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("unsupported database URL {0:?}: expected sqlite:PATH, a file path, or postgres://...")]
    Url(String),
    /// The database holds something this version cannot read.
    #[error("stored data unreadable: {0}")]
    Corrupt(String),
}

impl StoreError {
    /// The database could not be reached (a dropped connection, an exhausted pool): the
    /// same write may succeed later. Any other error (a value the database refuses, such as
    /// a result beyond its size limit) fails the same way again.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            StoreError::Sql(
                sqlx::Error::Io(_)
                    | sqlx::Error::Tls(_)
                    | sqlx::Error::Protocol(_)
                    | sqlx::Error::PoolTimedOut
                    | sqlx::Error::PoolClosed
                    | sqlx::Error::WorkerCrashed
            )
        )
    }
}

/// The job queue and result cache.
#[async_trait::async_trait]
pub trait Store: Send + Sync + 'static {
    /// `"sqlite"` or `"postgres"`.
    fn backend(&self) -> &'static str;
    /// The database answers.
    async fn ping(&self) -> Result<(), StoreError>;
    /// Start-up recovery. SQLite (one instance owns the file): jobs left running by a
    /// crashed process go back to the queue; returns how many. PostgreSQL: nothing, since
    /// other instances may be running them; expired leases are reclaimed by `claim`.
    async fn recover(&self) -> Result<u64, StoreError>;
    /// Submits a job: a cache hit if the hash has a result, an attachment if an identical
    /// job is active, a new queued job otherwise.
    async fn submit(&self, job: &NewJob, now_ms: i64) -> Result<Submission, StoreError>;
    /// Records that `job_ids` form batch `batch_id`, in this order.
    async fn add_batch(&self, batch_id: &str, job_ids: &[String]) -> Result<(), StoreError>;
    async fn batch_jobs(&self, batch_id: &str) -> Result<Vec<JobRecord>, StoreError>;
    async fn get_job(&self, id: &str) -> Result<Option<JobRecord>, StoreError>;
    /// Newest first; `before_seq` is the cursor (seq of the last job of the previous page);
    /// only `tenant`'s jobs if it is given.
    async fn list_jobs(
        &self,
        tenant: Option<&str>,
        status: Option<JobStatus>,
        before_seq: Option<i64>,
        limit: i64,
    ) -> Result<Vec<JobRecord>, StoreError>;
    /// Queued plus running.
    async fn count_active(&self) -> Result<i64, StoreError>;
    /// Queued plus running jobs submitted with key `key_id`.
    async fn count_active_by_key(&self, key_id: &str) -> Result<i64, StoreError>;
    /// Whether `tenant` has a job record with parameter hash `hash`.
    async fn tenant_has_hash(&self, tenant: &str, hash: &str) -> Result<bool, StoreError>;
    async fn count_by_status(&self) -> Result<Vec<(JobStatus, i64)>, StoreError>;
    /// Cancels a queued job (returns true) or flags a running one for its worker (false).
    async fn cancel(&self, id: &str, now_ms: i64) -> Result<bool, StoreError>;
    /// Leases the next job to `worker` for `lease_ms`.
    async fn claim(
        &self,
        worker: &str,
        now_ms: i64,
        lease_ms: i64,
    ) -> Result<Option<Claimed>, StoreError>;
    /// Renews the lease to `lease_until_ms` and records progress.
    async fn heartbeat(
        &self,
        id: &str,
        worker: &str,
        lease_until_ms: i64,
        progress: Option<(&str, f64)>,
    ) -> Result<Heartbeat, StoreError>;
    /// Stores the result (first one per hash wins; `None`: the hash's stored result, a
    /// cache hit) and marks the job succeeded; false (and nothing written) if the worker
    /// no longer holds the job.
    async fn complete(
        &self,
        id: &str,
        worker: &str,
        result: Option<&NewResult>,
        now_ms: i64,
    ) -> Result<bool, StoreError>;
    /// Marks a held job failed or cancelled with `error`; false if not held.
    async fn finish(
        &self,
        id: &str,
        worker: &str,
        ending: Ending,
        error: &str,
        now_ms: i64,
    ) -> Result<bool, StoreError>;
    /// Puts a held job back in the queue (shutdown checkpoint); false if not held.
    async fn requeue(&self, id: &str, worker: &str) -> Result<bool, StoreError>;
    /// Puts a held job back in the queue after a failed attempt that counts (its worker
    /// process died); false if not held.
    async fn retry(&self, id: &str, worker: &str) -> Result<bool, StoreError>;
    async fn get_result(&self, hash: &str) -> Result<Option<StoredResult>, StoreError>;
    /// Marks the result of `hash` used at `now_ms` (for the cache's least-recently-used
    /// order; written at most once a minute per result).
    async fn touch_result(&self, hash: &str, now_ms: i64) -> Result<(), StoreError>;
    /// Deletes the records of jobs finished before `before_ms` (and their batch entries);
    /// returns how many.
    async fn expire_jobs(&self, before_ms: i64) -> Result<u64, StoreError>;
    /// Deletes least recently used results until the stored results take at most
    /// `limit_bytes`, sparing those a job pins (queued or running with the hash, or
    /// finished with it at or after `pinned_since_ms`); returns how many went and the
    /// bytes they took.
    async fn evict_results(
        &self,
        limit_bytes: i64,
        pinned_since_ms: i64,
    ) -> Result<(u64, i64), StoreError>;
    /// Bytes of the stored results (summaries and series blocks).
    async fn cache_bytes(&self) -> Result<i64, StoreError>;
    /// Bytes the whole store takes (SQLite: the file; PostgreSQL: this schema's tables).
    async fn store_bytes(&self) -> Result<i64, StoreError>;
    /// Stores a new API key with the hash of its token (never the token).
    async fn insert_key(&self, key: &ApiKey, token_hash: &str) -> Result<(), StoreError>;
    /// Every key, oldest first, revoked ones included.
    async fn list_keys(&self) -> Result<Vec<ApiKey>, StoreError>;
    /// Revokes key `id` at `now_ms`; false if there is no such key or it was revoked.
    async fn revoke_key(&self, id: &str, now_ms: i64) -> Result<bool, StoreError>;
    /// The key whose token has this hash, revoked or not.
    async fn key_by_token_hash(&self, token_hash: &str) -> Result<Option<ApiKey>, StoreError>;
    /// The blocks of chunk `chunk` of the series of `hash`, columns in order (empty if
    /// there is no such chunk).
    async fn series_chunk(&self, hash: &str, chunk: usize) -> Result<Vec<Vec<u8>>, StoreError>;
    /// The block of column `column` in chunk `chunk` of the series of `hash`.
    async fn series_block(
        &self,
        hash: &str,
        chunk: usize,
        column: usize,
    ) -> Result<Option<Vec<u8>>, StoreError>;
    /// The queued or running job with this hash, if any.
    async fn active_job(&self, hash: &str) -> Result<Option<JobRecord>, StoreError>;
    /// Stores a study and its points (none submitted yet) in one transaction.
    async fn insert_study(&self, study: &NewStudy, points: &[NewPoint]) -> Result<(), StoreError>;
    async fn get_study(&self, id: &str) -> Result<Option<StudyRecord>, StoreError>;
    /// Newest first, at most `limit`; only `tenant`'s if it is given.
    async fn list_studies(
        &self,
        tenant: Option<&str>,
        limit: i64,
    ) -> Result<Vec<StudyRecord>, StoreError>;
    /// Ids of the studies still running, oldest first.
    async fn running_studies(&self) -> Result<Vec<String>, StoreError>;
    /// The submitted points of study `id` whose outcome is not recorded yet.
    async fn study_open_points(&self, id: &str) -> Result<Vec<OpenPoint>, StoreError>;
    /// The first `limit` points of study `id` not submitted yet whose result is stored
    /// (`stored`) or not.
    async fn study_pending_points(
        &self,
        id: &str,
        stored: bool,
        limit: i64,
    ) -> Result<Vec<PendingPoint>, StoreError>;
    /// Submits points of study `id` (its index and job each) in one transaction, each as
    /// [`Store::submit`] would, and records each point's job; the submissions in order.
    async fn submit_points(
        &self,
        study_id: &str,
        jobs: &[(i64, NewJob)],
        now_ms: i64,
    ) -> Result<Vec<PointSubmission>, StoreError>;
    /// Points of study `id` whose result is stored.
    async fn study_stored_count(&self, id: &str) -> Result<i64, StoreError>;
    /// Records that point `idx` of study `id` is job `job_id` (`created`: this submission
    /// queued it; `cached`: answered from the cache); false if it already had a job.
    async fn set_point_job(
        &self,
        id: &str,
        idx: i64,
        job_id: &str,
        created: bool,
        cached: bool,
    ) -> Result<bool, StoreError>;
    /// Records the outcomes of finished points, numbering them in order after the study's
    /// last recorded one; an outcome already recorded stays. Returns how many were.
    async fn record_points(&self, id: &str, outcomes: &[PointOutcome]) -> Result<u64, StoreError>;
    /// Every point of study `id`, in order.
    async fn study_rows(&self, id: &str) -> Result<Vec<StudyPointRow>, StoreError>;
    /// The points of study `id` recorded after number `after`, in the order recorded.
    async fn study_rows_after(
        &self,
        id: &str,
        after: i64,
        limit: i64,
    ) -> Result<Vec<StudyPointRow>, StoreError>;
    /// Adds `points` to running study `id` if it still has `from` points (false, and
    /// nothing added, if another instance grew it first).
    async fn grow_study(
        &self,
        id: &str,
        from: i64,
        points: &[NewPoint],
    ) -> Result<bool, StoreError>;
    /// Ends running study `id` with `state` (`done`, `cancelled`, `failed`); false if it
    /// was not running.
    async fn finish_study(
        &self,
        id: &str,
        state: &str,
        error: Option<&str>,
        now_ms: i64,
    ) -> Result<bool, StoreError>;
    /// The active jobs study `id` queued that no other submission attached to.
    async fn study_cancellable_jobs(&self, id: &str) -> Result<Vec<String>, StoreError>;
    /// The job JSON of job `id` as submitted, if there is such a job.
    async fn job_spec(&self, id: &str) -> Result<Option<String>, StoreError>;
    /// Sample count of the stored result of `hash`, if any.
    async fn result_samples(&self, hash: &str) -> Result<Option<i64>, StoreError>;
    /// A PostgreSQL pool to LISTEN on for job notifications (migration 0002: new work and
    /// job changes, so that every instance notices them at once); `None` for a store only
    /// one process uses (SQLite), where in-process notifications suffice.
    fn notify_pool(&self) -> Option<sqlx::PgPool> {
        None
    }
}

/// Opens the store named by `url` (`postgres://...` or `postgresql://...` for PostgreSQL;
/// `sqlite:PATH`, `sqlite://PATH` or a plain file path for SQLite, created if missing) and
/// applies its migrations.
pub async fn connect(url: &str) -> Result<Arc<dyn Store>, StoreError> {
    if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        Ok(Arc::new(PostgresStore::connect(url, None).await?))
    } else if let Some(path) = url
        .strip_prefix("sqlite://")
        .or(url.strip_prefix("sqlite:"))
    {
        Ok(Arc::new(SqliteStore::open(path).await?))
    } else if url.contains("://") {
        Err(StoreError::Url(url.to_string()))
    } else {
        Ok(Arc::new(SqliteStore::open(url).await?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lost connection is worth a retry; a value the database refuses is not, so the
    /// worker fails such a job with its cause instead of computing it again and again.
    #[test]
    fn only_an_unreachable_database_is_transient() {
        let io = std::io::Error::new(std::io::ErrorKind::ConnectionReset, "reset");
        assert!(StoreError::Sql(sqlx::Error::Io(io)).is_transient());
        assert!(StoreError::Sql(sqlx::Error::PoolTimedOut).is_transient());
        assert!(!StoreError::Sql(sqlx::Error::RowNotFound).is_transient());
        assert!(!StoreError::Sql(sqlx::Error::ColumnNotFound("series".into())).is_transient());
        assert!(!StoreError::Url("x".into()).is_transient());
    }
}
