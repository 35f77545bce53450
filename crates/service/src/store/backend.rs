//! The SQLite and PostgreSQL stores. Both run the same operations; the SQL of each is in
//! `queries/<backend>/<operation>.sql`, and one macro writes the two `Store`
//! implementations so that the Rust side cannot drift apart.
//!
//! SQLite: one writer connection (SQLite serialises writers anyway; one connection avoids
//! `SQLITE_BUSY` on lock upgrades) and a pool of readers, WAL journal, `synchronous=FULL`
//! so that an accepted job survives a crash of the process or the machine.
//! PostgreSQL: one pool; optionally every connection pinned to a schema (`search_path`),
//! which is how the tests isolate themselves.

use std::str::FromStr;
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
// The schema name is quoted as an identifier; it comes from the caller, not from users.
use sqlx::{AssertSqlSafe, ConnectOptions, Executor, PgPool, SqlitePool};

use super::series::{EncodedSeries, SeriesLayout};
use super::{
    Claimed, Ending, Heartbeat, JobRecord, JobStatus, NewJob, NewPoint, NewResult, NewStudy,
    OpenPoint, PendingPoint, PointOutcome, PointSubmission, Store, StoreError, StoredResult,
    StudyPointRow, StudyRecord, Submission, SubmittedAs,
};
use crate::auth::ApiKey;
use meshdeploy_engine::output::Series;

/// The SQL text of every operation of one backend.
macro_rules! sql_files {
    ($dir:literal: $($name:ident = $file:literal),* $(,)?) => {
        $(pub const $name: &str =
            include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../queries/", $dir, "/", $file, ".sql"));)*
    };
}

macro_rules! all_sql_files {
    ($dir:literal) => {
        sql_files!($dir:
            ACTIVE_JOB_BY_HASH = "active_job_by_hash",
            BATCH_JOBS = "batch_jobs",
            BUMP_RECORDED = "bump_recorded",
            CACHE_BYTES = "cache_bytes",
            CANCEL_QUEUED = "cancel_queued",
            CLAIM_JOB = "claim_job",
            COMPLETE_JOB = "complete_job",
            COUNT_ACTIVE = "count_active",
            COUNT_ACTIVE_BY_KEY = "count_active_by_key",
            COUNT_BY_STATUS = "count_by_status",
            DELETE_RESULT = "delete_result",
            EVICTION_CANDIDATES = "eviction_candidates",
            EXPIRE_BATCHES = "expire_batches",
            EXPIRE_JOBS = "expire_jobs",
            FINISH_JOB = "finish_job",
            FINISH_STUDY = "finish_study",
            GET_JOB = "get_job",
            GET_RESULT = "get_result",
            GET_STUDY = "get_study",
            GROW_STUDY = "grow_study",
            HEARTBEAT = "heartbeat",
            INSERT_BATCH_JOB = "insert_batch_job",
            INSERT_CACHED_JOBS = "insert_cached_jobs",
            INSERT_JOB = "insert_job",
            INSERT_KEY = "insert_key",
            INLINE_SERIES = "inline_series",
            INSERT_RESULT = "insert_result",
            INSERT_SERIES_BLOCK = "insert_series_block",
            INSERT_STUDY = "insert_study",
            INSERT_STUDY_POINT = "insert_study_point",
            JOB_SPEC = "job_spec",
            KEY_BY_TOKEN_HASH = "key_by_token_hash",
            LIST_KEYS = "list_keys",
            LIST_JOBS = "list_jobs",
            LIST_STUDIES = "list_studies",
            LIST_TENANT_JOBS = "list_tenant_jobs",
            MARK_SHARED = "mark_shared",
            PING = "ping",
            RECORD_POINT = "record_point",
            RECOVER_RUNNING = "recover_running",
            REQUEUE_JOB = "requeue_job",
            REQUEST_CANCEL = "request_cancel",
            RESULT_SAMPLES = "result_samples",
            RETRY_JOB = "retry_job",
            REVOKE_KEY = "revoke_key",
            RUNNING_STUDIES = "running_studies",
            SERIES_BLOCK = "series_block",
            SERIES_CHUNK = "series_chunk",
            SET_CACHED_POINTS = "set_cached_points",
            SET_LAYOUT = "set_layout",
            SET_POINT_JOB = "set_point_job",
            STORE_BYTES = "store_bytes",
            STUDY_CANCELLABLE_JOBS = "study_cancellable_jobs",
            STUDY_OPEN_POINTS = "study_open_points",
            STUDY_PENDING_POINTS = "study_pending_points",
            STUDY_ROWS = "study_rows",
            STUDY_ROWS_AFTER = "study_rows_after",
            STUDY_STORED_COUNT = "study_stored_count",
            TENANT_HAS_HASH = "tenant_has_hash",
            TOUCH_RESULT = "touch_result",
            TOUCH_RESULTS = "touch_results",
        );
    };
}

mod sqlite_sql {
    all_sql_files!("sqlite");
}
mod postgres_sql {
    all_sql_files!("postgres");
}

/// SQLite store (single instance).
#[derive(Debug, Clone)]
pub struct SqliteStore {
    read: SqlitePool,
    write: SqlitePool,
    /// Lease operations (claim, renew, complete, finish, requeue): the writer.
    lease: SqlitePool,
}

impl SqliteStore {
    /// Opens (creating if missing) the database file at `path` and migrates it.
    pub async fn open(path: &str) -> Result<Self, StoreError> {
        let options = SqliteConnectOptions::from_str(&format!("sqlite:{path}"))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let write = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options.clone())
            .await?;
        sqlx::migrate!("../../migrations/sqlite")
            .run(&write)
            .await?;
        let read = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options.read_only(true))
            .await?;
        let store = Self {
            read,
            lease: write.clone(),
            write,
        };
        store.convert_inline_series().await?;
        Ok(store)
    }
}

/// PostgreSQL store (shared by any number of instances).
#[derive(Debug, Clone)]
pub struct PostgresStore {
    read: PgPool,
    write: PgPool,
    /// Lease operations (claim, renew, complete, finish, requeue) commit asynchronously
    /// (`synchronous_commit = off`): a database crash can lose the last few hundred
    /// milliseconds of them, which only makes a job run again once its lease expires (results
    /// are deterministic and stored by hash), while it saves a WAL flush per operation.
    /// Submissions and cancellations stay synchronous: an accepted job is never lost.
    lease: PgPool,
}

impl PostgresStore {
    /// Connects to `url` and migrates. With `schema`, every connection uses that schema
    /// (created if missing) as its `search_path`.
    pub async fn connect(url: &str, schema: Option<&str>) -> Result<Self, StoreError> {
        let options = PgConnectOptions::from_str(url)?;
        let mut setup = Vec::new();
        if let Some(schema) = schema {
            let quoted = format!("\"{}\"", schema.replace('"', "\"\""));
            let mut conn = options.connect().await?;
            conn.execute(AssertSqlSafe(format!(
                "CREATE SCHEMA IF NOT EXISTS {quoted}"
            )))
            .await?;
            setup.push(format!("SET search_path TO {quoted}"));
        }
        let pool = Self::pool(&options, 8, setup.clone()).await?;
        sqlx::migrate!("../../migrations/postgres")
            .run(&pool)
            .await?;
        setup.push("SET synchronous_commit TO off".to_string());
        let lease = Self::pool(&options, 4, setup).await?;
        let store = Self {
            read: pool.clone(),
            write: pool,
            lease,
        };
        store.convert_inline_series().await?;
        Ok(store)
    }

    /// A pool whose connections run `setup` when they open.
    async fn pool(
        options: &PgConnectOptions,
        max: u32,
        setup: Vec<String>,
    ) -> Result<PgPool, StoreError> {
        let setup = std::sync::Arc::new(setup);
        Ok(PgPoolOptions::new()
            .max_connections(max)
            .after_connect(move |conn, _meta| {
                let setup = std::sync::Arc::clone(&setup);
                Box::pin(async move {
                    for statement in setup.iter() {
                        conn.execute(AssertSqlSafe(statement.clone())).await?;
                    }
                    Ok(())
                })
            })
            .connect_with(options.clone())
            .await?)
    }

    /// Drops `schema` and everything in it (test clean-up).
    pub async fn drop_schema(url: &str, schema: &str) -> Result<(), StoreError> {
        let options = PgConnectOptions::from_str(url)?;
        let mut conn = options.connect().await?;
        let quoted = format!("\"{}\"", schema.replace('"', "\"\""));
        conn.execute(AssertSqlSafe(format!(
            "DROP SCHEMA IF EXISTS {quoted} CASCADE"
        )))
        .await?;
        Ok(())
    }
}

macro_rules! impl_store {
    ($store:ty, $sql:ident, $backend:literal, single_instance = $single:literal) => {
        #[async_trait::async_trait]
        impl Store for $store {
            fn backend(&self) -> &'static str {
                $backend
            }

            fn notify_pool(&self) -> Option<PgPool> {
                NotifyPool::pool(self)
            }

            async fn ping(&self) -> Result<(), StoreError> {
                sqlx::query($sql::PING).execute(&self.read).await?;
                Ok(())
            }

            async fn recover(&self) -> Result<u64, StoreError> {
                if !$single {
                    return Ok(0);
                }
                let done = sqlx::query($sql::RECOVER_RUNNING)
                    .execute(&self.write)
                    .await?;
                Ok(done.rows_affected())
            }

            async fn submit(&self, job: &NewJob, now_ms: i64) -> Result<Submission, StoreError> {
                // Twice at most: an active job we collided with may finish between our
                // insert and our select, and then the next round finds its result.
                for _ in 0..3 {
                    let mut tx = self.write.begin().await?;
                    let submission = submit_in!(&mut tx, $sql, job, now_ms);
                    tx.commit().await?;
                    if let Some(submission) = submission {
                        return Ok(submission);
                    }
                }
                Err(collided(job))
            }

            async fn submit_points(
                &self,
                study_id: &str,
                jobs: &[(i64, NewJob)],
                now_ms: i64,
            ) -> Result<Vec<PointSubmission>, StoreError> {
                let mut out: Vec<Option<PointSubmission>> = vec![None; jobs.len()];
                let mut tx = self.write.begin().await?;
                // The points whose result is stored, in three statements however many
                // they are (a study submitted again is mostly these).
                let rows: Vec<serde_json::Value> = jobs
                    .iter()
                    .map(|(_, j)| {
                        serde_json::json!({
                            "id": j.id, "hash": j.hash, "name": j.name, "spec": j.spec,
                            "timeout_ms": j.timeout_ms, "tenant": j.tenant, "key_id": j.key_id,
                        })
                    })
                    .collect();
                let inserted: std::collections::HashSet<String> =
                    sqlx::query_scalar($sql::INSERT_CACHED_JOBS)
                        .bind(serde_json::Value::Array(rows).to_string())
                        .bind(now_ms)
                        .fetch_all(&mut *tx)
                        .await?
                        .into_iter()
                        .collect();
                if !inserted.is_empty() {
                    let mut hashes = Vec::with_capacity(inserted.len());
                    let mut points = Vec::with_capacity(inserted.len());
                    for (k, (idx, job)) in jobs.iter().enumerate() {
                        if inserted.contains(&job.id) {
                            hashes.push(serde_json::Value::String(job.hash.clone()));
                            points.push(serde_json::json!({"idx": idx, "id": job.id}));
                            out[k] = Some(PointSubmission {
                                job_id: job.id.clone(),
                                how: SubmittedAs::Cached,
                            });
                        }
                    }
                    sqlx::query($sql::TOUCH_RESULTS)
                        .bind(serde_json::Value::Array(hashes).to_string())
                        .bind(now_ms)
                        .execute(&mut *tx)
                        .await?;
                    sqlx::query($sql::SET_CACHED_POINTS)
                        .bind(study_id)
                        .bind(serde_json::Value::Array(points).to_string())
                        .execute(&mut *tx)
                        .await?;
                }
                // The others one by one, in the order of their hashes, so that two
                // transactions inserting the same hashes wait for each other instead of
                // deadlocking.
                let mut order: Vec<usize> = (0..jobs.len()).filter(|&k| out[k].is_none()).collect();
                order.sort_by(|&a, &b| jobs[a].1.hash.cmp(&jobs[b].1.hash));
                for k in order {
                    let (idx, job) = &jobs[k];
                    let mut submission = None;
                    for _ in 0..3 {
                        submission = submit_in!(&mut tx, $sql, job, now_ms);
                        if submission.is_some() {
                            break;
                        }
                    }
                    let submission = submission.ok_or_else(|| collided(job))?;
                    let how = match &submission {
                        Submission::Queued(_) => SubmittedAs::Queued,
                        Submission::Attached(_) => SubmittedAs::Attached,
                        Submission::Cached(_) => SubmittedAs::Cached,
                    };
                    if how == SubmittedAs::Cached {
                        sqlx::query($sql::TOUCH_RESULT)
                            .bind(&job.hash)
                            .bind(now_ms)
                            .execute(&mut *tx)
                            .await?;
                    }
                    let job_id = submission.into_job().id;
                    sqlx::query($sql::SET_POINT_JOB)
                        .bind(study_id)
                        .bind(*idx)
                        .bind(&job_id)
                        .bind(how == SubmittedAs::Queued)
                        .bind(how == SubmittedAs::Cached)
                        .execute(&mut *tx)
                        .await?;
                    out[k] = Some(PointSubmission { job_id, how });
                }
                tx.commit().await?;
                Ok(out.into_iter().flatten().collect())
            }

            async fn add_batch(
                &self,
                batch_id: &str,
                job_ids: &[String],
            ) -> Result<(), StoreError> {
                let mut tx = self.write.begin().await?;
                for (position, id) in job_ids.iter().enumerate() {
                    sqlx::query($sql::INSERT_BATCH_JOB)
                        .bind(batch_id)
                        .bind(i64::try_from(position).unwrap_or(i64::MAX))
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                }
                tx.commit().await?;
                Ok(())
            }

            async fn batch_jobs(&self, batch_id: &str) -> Result<Vec<JobRecord>, StoreError> {
                Ok(sqlx::query_as($sql::BATCH_JOBS)
                    .bind(batch_id)
                    .fetch_all(&self.read)
                    .await?)
            }

            async fn get_job(&self, id: &str) -> Result<Option<JobRecord>, StoreError> {
                Ok(sqlx::query_as($sql::GET_JOB)
                    .bind(id)
                    .fetch_optional(&self.read)
                    .await?)
            }

            async fn list_jobs(
                &self,
                tenant: Option<&str>,
                status: Option<JobStatus>,
                before_seq: Option<i64>,
                limit: i64,
            ) -> Result<Vec<JobRecord>, StoreError> {
                // One query each, so that a tenant's page walks the tenant's index.
                let query = match tenant {
                    Some(tenant) => sqlx::query_as($sql::LIST_TENANT_JOBS)
                        .bind(status.map(JobStatus::as_str))
                        .bind(before_seq)
                        .bind(limit)
                        .bind(tenant),
                    None => sqlx::query_as($sql::LIST_JOBS)
                        .bind(status.map(JobStatus::as_str))
                        .bind(before_seq)
                        .bind(limit),
                };
                Ok(query.fetch_all(&self.read).await?)
            }

            async fn count_active(&self) -> Result<i64, StoreError> {
                Ok(sqlx::query_scalar($sql::COUNT_ACTIVE)
                    .fetch_one(&self.read)
                    .await?)
            }

            async fn count_active_by_key(&self, key_id: &str) -> Result<i64, StoreError> {
                Ok(sqlx::query_scalar($sql::COUNT_ACTIVE_BY_KEY)
                    .bind(key_id)
                    .fetch_one(&self.read)
                    .await?)
            }

            async fn tenant_has_hash(&self, tenant: &str, hash: &str) -> Result<bool, StoreError> {
                Ok(sqlx::query_scalar($sql::TENANT_HAS_HASH)
                    .bind(tenant)
                    .bind(hash)
                    .fetch_one(&self.read)
                    .await?)
            }

            async fn count_by_status(&self) -> Result<Vec<(JobStatus, i64)>, StoreError> {
                let rows: Vec<(String, i64)> = sqlx::query_as($sql::COUNT_BY_STATUS)
                    .fetch_all(&self.read)
                    .await?;
                Ok(rows
                    .into_iter()
                    .filter_map(|(s, n)| s.parse::<JobStatus>().ok().map(|s| (s, n)))
                    .collect())
            }

            async fn cancel(&self, id: &str, now_ms: i64) -> Result<bool, StoreError> {
                let mut tx = self.write.begin().await?;
                let cancelled = sqlx::query($sql::CANCEL_QUEUED)
                    .bind(id)
                    .bind("cancelled by request")
                    .bind(now_ms)
                    .execute(&mut *tx)
                    .await?
                    .rows_affected();
                if cancelled == 0 {
                    sqlx::query($sql::REQUEST_CANCEL)
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                }
                tx.commit().await?;
                Ok(cancelled == 1)
            }

            async fn claim(
                &self,
                worker: &str,
                now_ms: i64,
                lease_ms: i64,
            ) -> Result<Option<Claimed>, StoreError> {
                Ok(sqlx::query_as($sql::CLAIM_JOB)
                    .bind(worker)
                    .bind(now_ms)
                    .bind(lease_ms)
                    .fetch_optional(&self.lease)
                    .await?)
            }

            async fn heartbeat(
                &self,
                id: &str,
                worker: &str,
                lease_until_ms: i64,
                progress: Option<(&str, f64)>,
            ) -> Result<Heartbeat, StoreError> {
                let flag: Option<bool> = sqlx::query_scalar($sql::HEARTBEAT)
                    .bind(id)
                    .bind(worker)
                    .bind(lease_until_ms)
                    .bind(progress.map(|p| p.0))
                    .bind(progress.map(|p| p.1))
                    .fetch_optional(&self.lease)
                    .await?;
                Ok(match flag {
                    Some(cancel_requested) => Heartbeat::Held { cancel_requested },
                    None => Heartbeat::Lost,
                })
            }

            async fn complete(
                &self,
                id: &str,
                worker: &str,
                result: Option<&NewResult>,
                now_ms: i64,
            ) -> Result<bool, StoreError> {
                let mut tx = self.lease.begin().await?;
                let held = sqlx::query($sql::COMPLETE_JOB)
                    .bind(id)
                    .bind(worker)
                    .bind(result.is_none())
                    .bind(now_ms)
                    .execute(&mut *tx)
                    .await?
                    .rows_affected();
                if held == 0 {
                    tx.rollback().await?;
                    return Ok(false);
                }
                if let Some(result) = result {
                    let inserted = sqlx::query($sql::INSERT_RESULT)
                        .bind(&result.hash)
                        .bind(&result.summary)
                        .bind(count(result.series.layout.rows))
                        .bind(now_ms)
                        .bind(result.series.layout.to_json())
                        .bind(count(result.summary.len() + result.series.stored_bytes()))
                        .execute(&mut *tx)
                        .await?
                        .rows_affected();
                    // A result of the same hash stored first stays, blocks and all.
                    if inserted == 1 {
                        insert_blocks!(&mut *tx, $sql, &result.hash, &result.series);
                    }
                }
                tx.commit().await?;
                Ok(true)
            }

            async fn finish(
                &self,
                id: &str,
                worker: &str,
                ending: Ending,
                error: &str,
                now_ms: i64,
            ) -> Result<bool, StoreError> {
                let status = match ending {
                    Ending::Failed => JobStatus::Failed,
                    Ending::Cancelled => JobStatus::Cancelled,
                };
                let done = sqlx::query($sql::FINISH_JOB)
                    .bind(id)
                    .bind(worker)
                    .bind(status.as_str())
                    .bind(error)
                    .bind(now_ms)
                    .execute(&self.lease)
                    .await?;
                Ok(done.rows_affected() == 1)
            }

            async fn requeue(&self, id: &str, worker: &str) -> Result<bool, StoreError> {
                let done = sqlx::query($sql::REQUEUE_JOB)
                    .bind(id)
                    .bind(worker)
                    .execute(&self.lease)
                    .await?;
                Ok(done.rows_affected() == 1)
            }

            async fn retry(&self, id: &str, worker: &str) -> Result<bool, StoreError> {
                let done = sqlx::query($sql::RETRY_JOB)
                    .bind(id)
                    .bind(worker)
                    .execute(&self.lease)
                    .await?;
                Ok(done.rows_affected() == 1)
            }

            async fn get_result(&self, hash: &str) -> Result<Option<StoredResult>, StoreError> {
                let row: Option<(String, String, i64, Option<String>)> =
                    sqlx::query_as($sql::GET_RESULT)
                        .bind(hash)
                        .fetch_optional(&self.read)
                        .await?;
                let Some((hash, summary, samples, layout)) = row else {
                    return Ok(None);
                };
                let layout = layout.ok_or_else(|| {
                    StoreError::Corrupt(format!(
                        "the series of result {hash} is in an earlier version's form (JSON \
                         text), which an instance converts when it opens the store unless \
                         the text does not parse"
                    ))
                })?;
                let layout = SeriesLayout::from_json(&layout)
                    .map_err(|e| StoreError::Corrupt(format!("result {hash}: {e}")))?;
                Ok(Some(StoredResult {
                    hash,
                    summary,
                    samples,
                    layout,
                }))
            }

            async fn touch_result(&self, hash: &str, now_ms: i64) -> Result<(), StoreError> {
                sqlx::query($sql::TOUCH_RESULT)
                    .bind(hash)
                    .bind(now_ms)
                    .execute(&self.write)
                    .await?;
                Ok(())
            }

            async fn expire_jobs(&self, before_ms: i64) -> Result<u64, StoreError> {
                let mut tx = self.write.begin().await?;
                let gone = sqlx::query($sql::EXPIRE_JOBS)
                    .bind(before_ms)
                    .execute(&mut *tx)
                    .await?
                    .rows_affected();
                if gone > 0 {
                    sqlx::query($sql::EXPIRE_BATCHES).execute(&mut *tx).await?;
                }
                tx.commit().await?;
                Ok(gone)
            }

            async fn evict_results(
                &self,
                limit_bytes: i64,
                pinned_since_ms: i64,
            ) -> Result<(u64, i64), StoreError> {
                let (mut evicted, mut freed) = (0u64, 0i64);
                let mut total = self.cache_bytes().await?;
                while total > limit_bytes {
                    let candidates: Vec<(String, i64)> = sqlx::query_as($sql::EVICTION_CANDIDATES)
                        .bind(pinned_since_ms)
                        .fetch_all(&self.write)
                        .await?;
                    if candidates.is_empty() {
                        break;
                    }
                    for (hash, bytes) in candidates {
                        if total <= limit_bytes {
                            break;
                        }
                        // Each result in a transaction of its own: a job pinning it may
                        // have started since the candidates were read, and then it stays.
                        let gone = sqlx::query($sql::DELETE_RESULT)
                            .bind(&hash)
                            .execute(&self.write)
                            .await?
                            .rows_affected();
                        if gone == 1 {
                            evicted += 1;
                            freed += bytes;
                            total -= bytes;
                        }
                    }
                }
                Ok((evicted, freed))
            }

            async fn cache_bytes(&self) -> Result<i64, StoreError> {
                Ok(sqlx::query_scalar($sql::CACHE_BYTES)
                    .fetch_one(&self.read)
                    .await?)
            }

            async fn store_bytes(&self) -> Result<i64, StoreError> {
                Ok(sqlx::query_scalar($sql::STORE_BYTES)
                    .fetch_one(&self.read)
                    .await?)
            }

            async fn insert_key(&self, key: &ApiKey, token_hash: &str) -> Result<(), StoreError> {
                sqlx::query($sql::INSERT_KEY)
                    .bind(&key.id)
                    .bind(&key.tenant)
                    .bind(key.scopes_text())
                    .bind(token_hash)
                    .bind(key.created_at)
                    .bind(key.rate_limit)
                    .bind(key.queue_limit)
                    .execute(&self.write)
                    .await?;
                Ok(())
            }

            async fn list_keys(&self) -> Result<Vec<ApiKey>, StoreError> {
                let rows: Vec<KeyRow> = sqlx::query_as($sql::LIST_KEYS)
                    .fetch_all(&self.read)
                    .await?;
                rows.into_iter().map(key_of).collect()
            }

            async fn revoke_key(&self, id: &str, now_ms: i64) -> Result<bool, StoreError> {
                let done = sqlx::query($sql::REVOKE_KEY)
                    .bind(id)
                    .bind(now_ms)
                    .execute(&self.write)
                    .await?;
                Ok(done.rows_affected() == 1)
            }

            async fn key_by_token_hash(
                &self,
                token_hash: &str,
            ) -> Result<Option<ApiKey>, StoreError> {
                let row: Option<KeyRow> = sqlx::query_as($sql::KEY_BY_TOKEN_HASH)
                    .bind(token_hash)
                    .fetch_optional(&self.read)
                    .await?;
                row.map(key_of).transpose()
            }

            async fn series_chunk(
                &self,
                hash: &str,
                chunk: usize,
            ) -> Result<Vec<Vec<u8>>, StoreError> {
                Ok(sqlx::query_scalar($sql::SERIES_CHUNK)
                    .bind(hash)
                    .bind(count(chunk))
                    .fetch_all(&self.read)
                    .await?)
            }

            async fn series_block(
                &self,
                hash: &str,
                chunk: usize,
                column: usize,
            ) -> Result<Option<Vec<u8>>, StoreError> {
                Ok(sqlx::query_scalar($sql::SERIES_BLOCK)
                    .bind(hash)
                    .bind(count(chunk))
                    .bind(count(column))
                    .fetch_optional(&self.read)
                    .await?)
            }

            async fn active_job(&self, hash: &str) -> Result<Option<JobRecord>, StoreError> {
                Ok(sqlx::query_as($sql::ACTIVE_JOB_BY_HASH)
                    .bind(hash)
                    .fetch_optional(&self.read)
                    .await?)
            }

            async fn job_spec(&self, id: &str) -> Result<Option<String>, StoreError> {
                Ok(sqlx::query_scalar($sql::JOB_SPEC)
                    .bind(id)
                    .fetch_optional(&self.read)
                    .await?)
            }

            async fn result_samples(&self, hash: &str) -> Result<Option<i64>, StoreError> {
                Ok(sqlx::query_scalar($sql::RESULT_SAMPLES)
                    .bind(hash)
                    .fetch_optional(&self.read)
                    .await?)
            }

            async fn insert_study(
                &self,
                study: &NewStudy,
                points: &[NewPoint],
            ) -> Result<(), StoreError> {
                let mut tx = self.write.begin().await?;
                sqlx::query($sql::INSERT_STUDY)
                    .bind(&study.id)
                    .bind(&study.tenant)
                    .bind(&study.key_id)
                    .bind(&study.name)
                    .bind(&study.spec)
                    .bind(count(points.len()))
                    .bind(study.created_at)
                    .execute(&mut *tx)
                    .await?;
                insert_points!(&mut *tx, $sql, &study.id, points);
                tx.commit().await?;
                Ok(())
            }

            async fn get_study(&self, id: &str) -> Result<Option<StudyRecord>, StoreError> {
                Ok(sqlx::query_as($sql::GET_STUDY)
                    .bind(id)
                    .fetch_optional(&self.read)
                    .await?)
            }

            async fn list_studies(
                &self,
                tenant: Option<&str>,
                limit: i64,
            ) -> Result<Vec<StudyRecord>, StoreError> {
                Ok(sqlx::query_as($sql::LIST_STUDIES)
                    .bind(tenant)
                    .bind(limit)
                    .fetch_all(&self.read)
                    .await?)
            }

            async fn running_studies(&self) -> Result<Vec<String>, StoreError> {
                Ok(sqlx::query_scalar($sql::RUNNING_STUDIES)
                    .fetch_all(&self.read)
                    .await?)
            }

            async fn study_open_points(&self, id: &str) -> Result<Vec<OpenPoint>, StoreError> {
                Ok(sqlx::query_as($sql::STUDY_OPEN_POINTS)
                    .bind(id)
                    .fetch_all(&self.read)
                    .await?)
            }

            async fn study_pending_points(
                &self,
                id: &str,
                stored: bool,
                limit: i64,
            ) -> Result<Vec<PendingPoint>, StoreError> {
                Ok(sqlx::query_as($sql::STUDY_PENDING_POINTS)
                    .bind(id)
                    .bind(stored)
                    .bind(limit)
                    .fetch_all(&self.read)
                    .await?)
            }

            async fn set_point_job(
                &self,
                id: &str,
                idx: i64,
                job_id: &str,
                created: bool,
                cached: bool,
            ) -> Result<bool, StoreError> {
                let done = sqlx::query($sql::SET_POINT_JOB)
                    .bind(id)
                    .bind(idx)
                    .bind(job_id)
                    .bind(created)
                    .bind(cached)
                    .execute(&self.write)
                    .await?;
                Ok(done.rows_affected() == 1)
            }

            async fn record_points(
                &self,
                id: &str,
                outcomes: &[PointOutcome],
            ) -> Result<u64, StoreError> {
                if outcomes.is_empty() {
                    return Ok(0);
                }
                let mut tx = self.write.begin().await?;
                // The study's row first: its lock orders concurrent recorders.
                let last: i64 = sqlx::query_scalar($sql::BUMP_RECORDED)
                    .bind(id)
                    .bind(count(outcomes.len()))
                    .fetch_one(&mut *tx)
                    .await?;
                let first = last - count(outcomes.len()) + 1;
                let mut recorded = 0;
                for (seq, o) in (first..).zip(outcomes) {
                    recorded += sqlx::query($sql::RECORD_POINT)
                        .bind(id)
                        .bind(o.idx)
                        .bind(o.status.as_str())
                        .bind(&o.metrics)
                        .bind(&o.error)
                        .bind(&o.warnings)
                        .bind(seq)
                        .execute(&mut *tx)
                        .await?
                        .rows_affected();
                }
                tx.commit().await?;
                Ok(recorded)
            }

            async fn study_rows(&self, id: &str) -> Result<Vec<StudyPointRow>, StoreError> {
                Ok(sqlx::query_as($sql::STUDY_ROWS)
                    .bind(id)
                    .fetch_all(&self.read)
                    .await?)
            }

            async fn study_rows_after(
                &self,
                id: &str,
                after: i64,
                limit: i64,
            ) -> Result<Vec<StudyPointRow>, StoreError> {
                Ok(sqlx::query_as($sql::STUDY_ROWS_AFTER)
                    .bind(id)
                    .bind(after)
                    .bind(limit)
                    .fetch_all(&self.read)
                    .await?)
            }

            async fn grow_study(
                &self,
                id: &str,
                from: i64,
                points: &[NewPoint],
            ) -> Result<bool, StoreError> {
                let mut tx = self.write.begin().await?;
                let grown = sqlx::query($sql::GROW_STUDY)
                    .bind(id)
                    .bind(count(points.len()))
                    .bind(from)
                    .execute(&mut *tx)
                    .await?
                    .rows_affected();
                if grown == 0 {
                    tx.rollback().await?;
                    return Ok(false);
                }
                insert_points!(&mut *tx, $sql, id, points);
                tx.commit().await?;
                Ok(true)
            }

            async fn finish_study(
                &self,
                id: &str,
                state: &str,
                error: Option<&str>,
                now_ms: i64,
            ) -> Result<bool, StoreError> {
                let done = sqlx::query($sql::FINISH_STUDY)
                    .bind(id)
                    .bind(state)
                    .bind(error)
                    .bind(now_ms)
                    .execute(&self.write)
                    .await?;
                Ok(done.rows_affected() == 1)
            }

            async fn study_stored_count(&self, id: &str) -> Result<i64, StoreError> {
                Ok(sqlx::query_scalar($sql::STUDY_STORED_COUNT)
                    .bind(id)
                    .fetch_one(&self.read)
                    .await?)
            }

            async fn study_cancellable_jobs(&self, id: &str) -> Result<Vec<String>, StoreError> {
                Ok(sqlx::query_scalar($sql::STUDY_CANCELLABLE_JOBS)
                    .bind(id)
                    .fetch_all(&self.read)
                    .await?)
            }
        }

        impl $store {
            /// Converts every result stored as JSON text (before series were stored in
            /// blocks) to blocks, one result per transaction; returns how many. Several
            /// instances opening one database at once convert each result once: the
            /// blocks and the layout are written only where the layout is still missing.
            /// A series that does not parse stays as it is, logged; reading it is an
            /// error naming it, and the store serves everything else.
            async fn convert_inline_series(&self) -> Result<u64, StoreError> {
                let mut converted = 0;
                let mut after = String::new();
                loop {
                    let row: Option<(String, String)> = sqlx::query_as($sql::INLINE_SERIES)
                        .bind(&after)
                        .fetch_optional(&self.write)
                        .await?;
                    let Some((hash, text)) = row else {
                        return Ok(converted);
                    };
                    after = hash.clone();
                    let encoded = tokio::task::spawn_blocking(move || {
                        serde_json::from_str::<Series>(&text).map(|s| EncodedSeries::encode(&s))
                    })
                    .await;
                    let encoded = match encoded {
                        Ok(Ok(encoded)) => encoded,
                        Ok(Err(e)) => {
                            tracing::error!(%hash, error = %e, "a stored series does not parse; left as it is");
                            continue;
                        }
                        Err(e) => {
                            tracing::error!(%hash, error = %e, "converting a stored series failed");
                            continue;
                        }
                    };
                    let mut tx = self.write.begin().await?;
                    let set = sqlx::query($sql::SET_LAYOUT)
                        .bind(&hash)
                        .bind(encoded.layout.to_json())
                        .bind(count(encoded.stored_bytes()))
                        .execute(&mut *tx)
                        .await?
                        .rows_affected();
                    if set == 1 {
                        insert_blocks!(&mut *tx, $sql, &hash, &encoded);
                        converted += 1;
                        tracing::info!(%hash, "stored series converted to blocks");
                    }
                    tx.commit().await?;
                }
            }
        }
    };
}

/// One submission in the transaction `tx` (see [`Store::submit`]): `Some` submission, or
/// `None` when the active job it collided with finished in between (try again).
macro_rules! submit_in {
    ($tx:expr, $sql:ident, $job:expr, $now_ms:expr) => {{
        let job: &NewJob = $job;
        let now_ms: i64 = $now_ms;
        let samples: Option<i64> = sqlx::query_scalar($sql::RESULT_SAMPLES)
            .bind(&job.hash)
            .fetch_optional(&mut **$tx)
            .await?;
        let cached = samples.is_some();
        let (status, progress, finished) = if cached {
            (JobStatus::Succeeded, 1.0, Some(now_ms))
        } else {
            (JobStatus::Queued, 0.0, None)
        };
        let inserted = sqlx::query($sql::INSERT_JOB)
            .bind(&job.id)
            .bind(&job.hash)
            .bind(&job.name)
            .bind(&job.batch_id)
            .bind(&job.spec)
            .bind(status.as_str())
            .bind(cached)
            .bind(progress)
            .bind(job.timeout_ms)
            .bind(now_ms)
            .bind(finished)
            .bind(&job.tenant)
            .bind(&job.key_id)
            .execute(&mut **$tx)
            .await?
            .rows_affected();
        if inserted == 1 {
            let record = sqlx::query_as::<_, JobRecord>($sql::GET_JOB)
                .bind(&job.id)
                .fetch_one(&mut **$tx)
                .await?;
            Some(if cached {
                Submission::Cached(record)
            } else {
                Submission::Queued(record)
            })
        } else {
            let active = sqlx::query_as::<_, JobRecord>($sql::ACTIVE_JOB_BY_HASH)
                .bind(&job.hash)
                .fetch_optional(&mut **$tx)
                .await?;
            if let Some(active) = &active {
                sqlx::query($sql::MARK_SHARED)
                    .bind(&active.id)
                    .execute(&mut **$tx)
                    .await?;
            }
            active.map(Submission::Attached)
        }
    }};
}

/// The error of a submission that kept colliding with finishing jobs.
fn collided(job: &NewJob) -> StoreError {
    StoreError::Sql(sqlx::Error::Protocol(format!(
        "submission of {} kept colliding with finishing jobs",
        job.hash
    )))
}

/// Inserts the points of study `id` in the transaction `tx`.
macro_rules! insert_points {
    ($tx:expr, $sql:ident, $id:expr, $points:expr) => {
        for p in $points {
            sqlx::query($sql::INSERT_STUDY_POINT)
                .bind($id)
                .bind(p.idx)
                .bind(&p.kind)
                .bind(&p.axis_values)
                .bind(&p.hash)
                .execute($tx)
                .await?;
        }
    };
}

/// Inserts every block of an encoded series in the transaction `tx`.
macro_rules! insert_blocks {
    ($tx:expr, $sql:ident, $hash:expr, $series:expr) => {
        for block in &$series.blocks {
            sqlx::query($sql::INSERT_SERIES_BLOCK)
                .bind($hash)
                .bind(count(block.chunk))
                .bind(count(block.column))
                .bind(&block.data)
                .execute($tx)
                .await?;
        }
    };
}

/// A row of `api_keys` without the token hash: id, tenant, scopes, created, revoked, and
/// the key's own quotas.
type KeyRow = (
    String,
    String,
    String,
    i64,
    Option<i64>,
    Option<f64>,
    Option<i64>,
);

fn key_of(
    (id, tenant, scopes, created_at, revoked_at, rate_limit, queue_limit): KeyRow,
) -> Result<ApiKey, StoreError> {
    let scopes = crate::auth::parse_scopes(&scopes)
        .map_err(|e| StoreError::Corrupt(format!("API key {id}: {e}")))?;
    Ok(ApiKey {
        id,
        tenant,
        scopes,
        created_at,
        revoked_at,
        rate_limit,
        queue_limit,
    })
}

/// A count or index as the databases' integer.
fn count(n: usize) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}

/// Which stores have a pool to LISTEN on.
trait NotifyPool {
    fn pool(&self) -> Option<PgPool>;
}

impl NotifyPool for SqliteStore {
    fn pool(&self) -> Option<PgPool> {
        None
    }
}

impl NotifyPool for PostgresStore {
    fn pool(&self) -> Option<PgPool> {
        Some(self.read.clone())
    }
}

impl_store!(SqliteStore, sqlite_sql, "sqlite", single_instance = true);
impl_store!(
    PostgresStore,
    postgres_sql,
    "postgres",
    single_instance = false
);
