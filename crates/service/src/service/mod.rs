//! The analysis service core, shared by the REST and gRPC front ends: submission with
//! validation, parameter-hash caching and attachment, the queue limit, the worker pool,
//! progress, cancellation, per-job time limits, event streams and shutdown.
//!
//! - Submission prepares the job with the engine (parsed and checked once; an invalid job
//!   never reaches the store), hashes it, and hands it to the [`Store`]: a hash with a stored result is a
//!   cache hit (`cached: true`, a job record that is already `succeeded`, nothing
//!   computed); a hash with a queued or running job attaches to that job (same id); any
//!   other job is queued, unless `queue_limit` jobs are already queued or running (or the
//!   submitting key's own quota of them is reached). The
//!   prepared job of a queued job is kept for this process's workers ([`HANDOFF_BYTES`]).
//! - Tenants: with API keys, a request acts for its key's tenant ([`Principal`]). The
//!   tenant is part of a job's parameter hash ([`engine::tenant_hash`]), so a cache hit or
//!   an attachment never crosses tenants, and a job, batch or result of another tenant is
//!   answered as not found, the same answer as for one that does not exist. Without keys
//!   (`None`) a request reaches every job.
//! - Workers are plain OS threads ([`worker`]); each claims a job from the store, takes its
//!   prepared job (or prepares the stored job text once, for a job submitted elsewhere or
//!   before a restart), runs the engine on its own thread, renews its lease and records progress from a heartbeat
//!   task on the runtime, and stores the result fenced by its lease.
//! - Cancellation raises the running job's flag at once when it runs in this process, and
//!   is recorded in the store for a worker elsewhere, which sees it on its next heartbeat.
//! - Shutdown stops claiming, raises every running job's flag with the reason
//!   "checkpoint", and puts those jobs back in the queue; the next start takes them again.

pub mod engine;
pub mod events;
pub mod isolation;
pub mod metrics;
mod net_state;
mod notify;
pub mod physics;
pub mod results;
pub mod study;
mod worker;

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use tokio::sync::{Notify, broadcast, watch};

use crate::auth::Principal;
use crate::store::{JobRecord, JobStatus, NewJob, Store, StoreError, StoredResult, Submission};
use engine::{AnyEngine, AnyJob};
pub use engine::{Computed, Engine, InvalidJob, NetStateFailure, Prepared, RunFailure, RunHooks};
pub use metrics::Metrics;

/// Settings of the service (the `serve` flags map onto these).
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// Worker threads; 0 accepts jobs but computes none (useful to inspect a queue).
    pub workers: usize,
    /// Queued plus running jobs beyond which submissions are refused (HTTP 429).
    pub queue_limit: i64,
    /// Per-job time limit of the computation.
    pub job_timeout: Duration,
    /// How long a claimed job stays leased without a heartbeat.
    pub lease: Duration,
    /// Heartbeat period: lease renewal, progress write, cancel check.
    pub heartbeat: Duration,
    /// How often an idle worker looks at the store for work submitted elsewhere.
    pub poll: Duration,
    /// Claims of one job (each start of a computation) before it fails instead.
    pub max_attempts: i64,
    /// Retry hint for refused submissions [s].
    pub retry_after_secs: u64,
    /// Test hook (fault injection): when set, a claimed job waits, marked running, until
    /// this file exists. Lets a test kill the server while a job is known to be running.
    pub hold_file: Option<PathBuf>,
    /// Finished job records older than this are deleted (their results stay in the
    /// cache); `None` keeps them.
    pub retention: Option<Duration>,
    /// Size limit of the result cache [bytes]: beyond it the least recently used results
    /// no job pins are evicted; `None`: no limit.
    pub cache_limit: Option<u64>,
    /// A result stays pinned this long after a job using it finished, so that its client
    /// can read it.
    pub result_pin: Duration,
    /// Interval of the clean-ups (retention, cache size).
    pub maintenance: Duration,
    /// Worker processes: each worker computes in a child process of its own (see
    /// [`isolation`]); `None` computes on the worker threads themselves (the engines of
    /// tests, which only exist in this process).
    pub isolation: Option<isolation::Isolation>,
    /// Most points of one design study, frontier points included (see [`study`]).
    pub study_limit: usize,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
            queue_limit: 1000,
            job_timeout: Duration::from_secs(600),
            lease: Duration::from_secs(30),
            heartbeat: Duration::from_millis(250),
            poll: Duration::from_secs(1),
            max_attempts: 3,
            retry_after_secs: 5,
            hold_file: None,
            retention: None,
            cache_limit: None,
            result_pin: Duration::from_secs(600),
            maintenance: Duration::from_secs(60),
            isolation: None,
            study_limit: study::DEFAULT_STUDY_LIMIT,
        }
    }
}

/// Errors of the service. Each has a code of the table in `api::codes` (slug, HTTP status,
/// gRPC code), from which REST's problem documents and gRPC's statuses are built.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// Not JSON at all (or not UTF-8): HTTP 400.
    #[error("malformed JSON: {0}")]
    Malformed(String),
    /// JSON, but not a valid job: HTTP 422, naming the field.
    #[error("{0}")]
    Invalid(InvalidJob),
    /// The queue is full: HTTP 429. `active` (the queued and running jobs) is told only to
    /// a request without keys, since with keys they are mostly other tenants' jobs.
    #[error("{}", queue_full(*.active, *.limit, *.retry_after_secs))]
    QueueFull {
        active: Option<i64>,
        limit: i64,
        retry_after_secs: u64,
    },
    #[error("{0} not found")]
    NotFound(String),
    /// The job exists but has no result (yet): HTTP 409.
    #[error("{0}")]
    NoResult(String),
    /// The request conflicts with the job's state (cancelling a finished job): HTTP 409.
    #[error("{0}")]
    Conflict(String),
    #[error("the server is shutting down")]
    ShuttingDown,
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("internal error: {0}")]
    Internal(String),
    /// No key, or one the store does not know or has revoked: HTTP 401.
    #[error("{0}")]
    Unauthenticated(String),
    /// A key without the request's scope: HTTP 403.
    #[error("{0}")]
    Forbidden(String),
    /// A key over its request rate or its queue quota: HTTP 429, retry after the hint.
    #[error("{message}; retry in {retry_after_secs} s")]
    QuotaExceeded {
        message: String,
        retry_after_secs: u64,
    },
}

/// The message of a full queue.
fn queue_full(active: Option<i64>, limit: i64, retry_after_secs: u64) -> String {
    match active {
        Some(active) => format!(
            "queue full: {active} jobs queued or running (limit {limit}); retry in \
             {retry_after_secs} s"
        ),
        None => format!(
            "queue full: the server's limit of {limit} jobs queued or running is reached; \
             retry in {retry_after_secs} s"
        ),
    }
}

/// Why a running job's cancel flag was raised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub(crate) enum StopReason {
    None = 0,
    User = 1,
    Timeout = 2,
    Checkpoint = 3,
    LeaseLost = 4,
}

/// A job running in this process.
pub(crate) struct Running {
    pub cancel: AtomicBool,
    reason: AtomicU8,
    /// Latest progress reported by the engine: (phase, fraction).
    pub progress: Mutex<Option<(meshdeploy_engine::Phase, f64)>>,
}

impl Running {
    fn new() -> Self {
        Self {
            cancel: AtomicBool::new(false),
            reason: AtomicU8::new(StopReason::None as u8),
            progress: Mutex::new(None),
        }
    }
    /// Raises the flag; the first reason given stays.
    pub fn stop(&self, reason: StopReason) {
        let _ = self.reason.compare_exchange(
            StopReason::None as u8,
            reason as u8,
            Ordering::SeqCst,
            Ordering::SeqCst,
        );
        self.cancel.store(true, Ordering::SeqCst);
    }
    pub fn reason(&self) -> StopReason {
        match self.reason.load(Ordering::SeqCst) {
            1 => StopReason::User,
            2 => StopReason::Timeout,
            3 => StopReason::Checkpoint,
            4 => StopReason::LeaseLost,
            _ => StopReason::None,
        }
    }
}

/// The service: cloneable handle over shared state.
pub struct Service {
    pub(crate) store: Arc<dyn Store>,
    pub(crate) engine: Arc<dyn AnyEngine>,
    pub(crate) config: ServiceConfig,
    pub metrics: Metrics,
    /// Ids of jobs that changed (status or progress), for event streams.
    pub(crate) changes: broadcast::Sender<String>,
    /// Wakes an idle worker when a job was queued.
    pub(crate) work: Notify,
    pub(crate) running: Mutex<HashMap<String, Arc<Running>>>,
    pub(crate) stopping: watch::Sender<bool>,
    /// This process's name in `locked_by`.
    pub(crate) instance: String,
    workers: Mutex<Vec<std::thread::JoinHandle<()>>>,
    /// Finished jobs never change: the last ones read are kept here, so that polling a
    /// finished job does not touch the database.
    finished: Mutex<HashMap<String, JobRecord>>,
    /// Prepared jobs of queued jobs, by job id, for this process's workers.
    pub(crate) handoff: Mutex<Handoff>,
    /// One lock per API key, held from the check of its queue quota to the end of its
    /// submission, so that concurrent submissions of one key through this instance cannot
    /// pass the check together.
    quota_locks: Mutex<HashMap<String, Arc<tokio::sync::Mutex<()>>>>,
    /// Design studies: parsed specs, change notifications, the driver's wake-up.
    pub(crate) studies: study::Studies,
}

/// Most finished jobs kept in memory (the map is emptied when full).
const FINISHED_MEMO: usize = 10_000;

/// Memory budget of the prepared jobs kept from submission for this process's workers
/// [bytes], as the engine estimates it ([`Engine::size_hint`] plus the job text): 256 MiB,
/// some hundreds of jobs with nets of 1e4 elements. Beyond it the oldest are dropped, and
/// a worker prepares such a job again from its stored text.
pub const HANDOFF_BYTES: usize = 256 << 20;

/// Prepared jobs by job id, oldest dropped first beyond [`HANDOFF_BYTES`].
#[derive(Default)]
pub(crate) struct Handoff {
    jobs: HashMap<String, (u64, AnyJob)>,
    by_age: BTreeMap<u64, String>,
    next: u64,
    bytes: usize,
}

impl Handoff {
    /// Keeps `job` for job `id`, unless it alone is over the budget.
    fn insert(&mut self, id: String, job: AnyJob) {
        if job.size > HANDOFF_BYTES {
            return;
        }
        while self.bytes + job.size > HANDOFF_BYTES {
            let Some((_, oldest)) = self.by_age.pop_first() else {
                break;
            };
            if let Some((_, dropped)) = self.jobs.remove(&oldest) {
                self.bytes -= dropped.size;
            }
        }
        self.next += 1;
        self.bytes += job.size;
        self.by_age.insert(self.next, id.clone());
        if let Some((age, old)) = self.jobs.insert(id, (self.next, job)) {
            self.by_age.remove(&age);
            self.bytes -= old.size;
        }
    }

    /// Takes the prepared job of job `id`, if it is kept.
    pub(crate) fn take(&mut self, id: &str) -> Option<AnyJob> {
        let (age, job) = self.jobs.remove(id)?;
        self.by_age.remove(&age);
        self.bytes -= job.size;
        Some(job)
    }
}

/// A submission's answer.
#[derive(Debug, Clone)]
pub struct Submitted {
    pub job: JobRecord,
    /// The result came from the cache.
    pub cached: bool,
    /// An identical job was already queued or running; this is that job.
    pub attached: bool,
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

impl Service {
    /// Recovers the store (jobs left running by a crash go back to the queue on SQLite)
    /// and starts the worker threads. Must be called within a tokio runtime.
    pub async fn start<E: Engine>(
        store: Arc<dyn Store>,
        engine: Arc<E>,
        config: ServiceConfig,
    ) -> Result<Arc<Self>, ServiceError> {
        let engine: Arc<dyn AnyEngine> = engine;
        let recovered = store.recover().await?;
        if recovered > 0 {
            tracing::info!(
                recovered,
                "jobs left running by a previous process requeued"
            );
        }
        let (changes, _) = broadcast::channel(1024);
        let service = Arc::new(Self {
            store,
            engine,
            metrics: Metrics::new(),
            changes,
            work: Notify::new(),
            running: Mutex::new(HashMap::new()),
            stopping: watch::channel(false).0,
            instance: format!("{}-{}", hostname(), uuid::Uuid::new_v4().simple()),
            workers: Mutex::new(Vec::new()),
            finished: Mutex::new(HashMap::new()),
            handoff: Mutex::new(Handoff::default()),
            quota_locks: Mutex::new(HashMap::new()),
            studies: study::Studies::new(),
            config,
        });
        let handle = tokio::runtime::Handle::current();
        let mut threads = Vec::new();
        for n in 0..service.config.workers {
            let svc = Arc::clone(&service);
            let handle = handle.clone();
            let thread = std::thread::Builder::new()
                .name(format!("meshdeploy-worker-{n}"))
                .spawn(move || worker::supervise(svc, handle, n))
                .map_err(|e| ServiceError::Internal(format!("cannot start a worker: {e}")))?;
            threads.push(thread);
        }
        *lock(&service.workers) = threads;
        if let Some(pool) = service.store.notify_pool() {
            tokio::spawn(notify::listen(Arc::clone(&service), pool));
        }
        tokio::spawn(study::drive(Arc::clone(&service)));
        if service.config.retention.is_some() || service.config.cache_limit.is_some() {
            tokio::spawn(maintain(Arc::clone(&service)));
        }
        Ok(service)
    }

    pub fn store(&self) -> &Arc<dyn Store> {
        &self.store
    }

    pub fn config(&self) -> &ServiceConfig {
        &self.config
    }

    /// Not shutting down.
    pub fn accepting(&self) -> bool {
        !*self.stopping.borrow()
    }

    /// Validates and submits one job for `who`.
    pub async fn submit(
        &self,
        job_json: &str,
        who: Option<&Principal>,
    ) -> Result<Submitted, ServiceError> {
        let prepared = self.prepare(job_json, who)?;
        let _quota = self.quota_lock(who).await;
        if let Err(full) = self.check_queue(1, who).await {
            // A job that attaches or is answered from the cache adds nothing to the queue.
            let hash = &prepared.hash;
            if self.store.result_samples(hash).await?.is_none()
                && self.store.active_job(hash).await?.is_none()
            {
                return Err(full);
            }
        }
        self.submit_prepared(job_json, prepared, None, who).await
    }

    /// Validates every job (nothing is submitted if one is invalid; the error path is
    /// prefixed `jobs[i]`), then submits them all as one batch.
    pub async fn submit_batch(
        &self,
        jobs: &[String],
        who: Option<&Principal>,
    ) -> Result<(String, Vec<Submitted>), ServiceError> {
        if jobs.is_empty() {
            return Err(ServiceError::Invalid(InvalidJob {
                path: "jobs".into(),
                message: "a batch needs at least one job".into(),
            }));
        }
        let mut prepared = Vec::with_capacity(jobs.len());
        for (i, job) in jobs.iter().enumerate() {
            prepared.push(self.prepare(job, who).map_err(|e| match e {
                ServiceError::Invalid(mut inv) => {
                    inv.path = if inv.path.is_empty() {
                        format!("jobs[{i}]")
                    } else {
                        format!("jobs[{i}].{}", inv.path)
                    };
                    ServiceError::Invalid(inv)
                }
                ServiceError::Malformed(m) => ServiceError::Malformed(format!("jobs[{i}]: {m}")),
                other => other,
            })?);
        }
        let adding = i64::try_from(jobs.len()).unwrap_or(i64::MAX);
        // A batch larger than the whole queue or quota never fits: no retry can help.
        let room = who.map_or(self.config.queue_limit, |w| {
            w.queue_limit.min(self.config.queue_limit)
        });
        if adding > room {
            return Err(ServiceError::Invalid(InvalidJob {
                path: "jobs".into(),
                message: format!(
                    "a batch of {adding} jobs is larger than the {} of {room} queued or \
                     running jobs; submit it in parts",
                    if who.is_some_and(|w| w.queue_limit < self.config.queue_limit) {
                        "API key's queue quota"
                    } else {
                        "server's queue limit"
                    }
                ),
            }));
        }
        let _quota = self.quota_lock(who).await;
        self.check_queue(adding, who).await?;
        let batch_id = uuid::Uuid::new_v4().to_string();
        let mut out = Vec::with_capacity(jobs.len());
        for (job, prep) in jobs.iter().zip(prepared) {
            out.push(
                self.submit_prepared(job, prep, Some(&batch_id), who)
                    .await?,
            );
        }
        let ids: Vec<String> = out.iter().map(|s| s.job.id.clone()).collect();
        self.store.add_batch(&batch_id, &ids).await?;
        Ok((batch_id, out))
    }

    /// The engine's prepared job, its hash that of `who`'s tenant. A job the engine
    /// refuses is read once more, to tell malformed JSON (HTTP 400) from an invalid job
    /// (HTTP 422).
    fn prepare(
        &self,
        job_json: &str,
        who: Option<&Principal>,
    ) -> Result<Prepared<AnyJob>, ServiceError> {
        if !self.accepting() {
            return Err(ServiceError::ShuttingDown);
        }
        let mut prepared = self.engine.prepare(job_json).map_err(|invalid| {
            match serde_json::from_str::<serde::de::IgnoredAny>(job_json) {
                Err(e) if e.is_syntax() || e.is_eof() => ServiceError::Malformed(e.to_string()),
                _ => ServiceError::Invalid(invalid),
            }
        })?;
        if let Some(who) = who {
            prepared.hash = engine::tenant_hash(&prepared.hash, &who.tenant);
        }
        Ok(prepared)
    }

    /// The lock of `who`'s key (see `quota_locks`); nothing without keys.
    async fn quota_lock(
        &self,
        who: Option<&Principal>,
    ) -> Option<tokio::sync::OwnedMutexGuard<()>> {
        let who = who?;
        let lock = {
            let mut locks = lock(&self.quota_locks);
            if locks.len() >= FINISHED_MEMO {
                // Locks nobody holds or waits for.
                locks.retain(|_, l| Arc::strong_count(l) > 1);
            }
            Arc::clone(locks.entry(who.key_id.clone()).or_default())
        };
        Some(lock.lock_owned().await)
    }

    /// Room for `adding` more active jobs: in the queue, and in `who`'s queue quota.
    async fn check_queue(&self, adding: i64, who: Option<&Principal>) -> Result<(), ServiceError> {
        let active = self.store.count_active().await?;
        if active + adding > self.config.queue_limit {
            return Err(ServiceError::QueueFull {
                active: who.is_none().then_some(active),
                limit: self.config.queue_limit,
                retry_after_secs: self.config.retry_after_secs,
            });
        }
        if let Some(who) = who {
            let own = self.store.count_active_by_key(&who.key_id).await?;
            if own + adding > who.queue_limit {
                return Err(ServiceError::QuotaExceeded {
                    message: format!(
                        "API key {} has {own} jobs queued or running, and its quota is {} \
                         (this submission adds {adding})",
                        who.key_id, who.queue_limit
                    ),
                    retry_after_secs: self.config.retry_after_secs,
                });
            }
        }
        Ok(())
    }

    /// Whether `who` may see `job`: its tenant's, or any job without keys.
    fn visible(job: &JobRecord, who: Option<&Principal>) -> bool {
        who.is_none_or(|w| w.tenant == job.tenant)
    }

    async fn submit_prepared(
        &self,
        job_json: &str,
        prepared: Prepared<AnyJob>,
        batch_id: Option<&str>,
        who: Option<&Principal>,
    ) -> Result<Submitted, ServiceError> {
        let new = NewJob {
            id: uuid::Uuid::new_v4().to_string(),
            hash: prepared.hash,
            name: prepared.name,
            batch_id: batch_id.map(str::to_string),
            spec: job_json.to_string(),
            timeout_ms: i64::try_from(self.config.job_timeout.as_millis()).unwrap_or(i64::MAX),
            tenant: who.map(|w| w.tenant.clone()).unwrap_or_default(),
            key_id: who.map(|w| w.key_id.clone()),
        };
        self.metrics.submitted.inc();
        // Kept before the job is in the store, so that a worker claiming it at once finds
        // it; dropped again unless the job was queued. Worker processes prepare their jobs
        // themselves.
        if self.config.isolation.is_none() {
            lock(&self.handoff).insert(new.id.clone(), prepared.job);
        }
        let submission = self.store.submit(&new, now_ms()).await;
        if !matches!(submission, Ok(Submission::Queued(_))) {
            lock(&self.handoff).take(&new.id);
        }
        let submission = submission?;
        let (cached, attached) = match &submission {
            Submission::Queued(_) => {
                self.work.notify_one();
                (false, false)
            }
            Submission::Attached(_) => {
                self.metrics.attached.inc();
                (false, true)
            }
            Submission::Cached(job) => {
                self.metrics.cache_hits.inc();
                if let Err(e) = self.store.touch_result(&job.hash, now_ms()).await {
                    tracing::warn!(error = %e, "marking a result used failed");
                }
                (true, false)
            }
        };
        Ok(Submitted {
            job: submission.into_job(),
            cached,
            attached,
        })
    }

    /// Job `id`, if `who` may see it (another tenant's job is not found).
    pub async fn job(&self, id: &str, who: Option<&Principal>) -> Result<JobRecord, ServiceError> {
        let job = self.job_record(id).await?;
        if Self::visible(&job, who) {
            Ok(job)
        } else {
            Err(ServiceError::NotFound(format!("job {id}")))
        }
    }

    /// Job `id`, whoever's.
    pub(crate) async fn job_record(&self, id: &str) -> Result<JobRecord, ServiceError> {
        {
            let mut memo = lock(&self.finished);
            if let Some(job) = memo.get(id) {
                if !self.expired(job.finished_at) {
                    return Ok(job.clone());
                }
                memo.remove(id);
            }
        }
        let job = self
            .store
            .get_job(id)
            .await?
            .ok_or_else(|| ServiceError::NotFound(format!("job {id}")))?;
        if job.status().is_terminal() {
            let mut memo = lock(&self.finished);
            if memo.len() >= FINISHED_MEMO {
                memo.clear();
            }
            memo.insert(job.id.clone(), job.clone());
        }
        Ok(job)
    }

    /// Whether a job finished at `finished_at` is past the retention: gone from the store,
    /// whichever instance deleted it, so the memos of finished jobs no longer answer it.
    pub fn expired(&self, finished_at: Option<i64>) -> bool {
        self.config
            .retention
            .is_some_and(|r| finished_at.is_some_and(|f| f < now_ms() - ms(r)))
    }

    /// The jobs of batch `id`, if `who` may see them (another tenant's batch is not
    /// found).
    pub async fn batch(
        &self,
        id: &str,
        who: Option<&Principal>,
    ) -> Result<Vec<JobRecord>, ServiceError> {
        let jobs = self.store.batch_jobs(id).await?;
        if jobs.is_empty() || !jobs.iter().all(|j| Self::visible(j, who)) {
            return Err(ServiceError::NotFound(format!("batch {id}")));
        }
        Ok(jobs)
    }

    /// A page of `who`'s jobs, newest first, and the cursor of the next page.
    pub async fn list(
        &self,
        who: Option<&Principal>,
        status: Option<JobStatus>,
        cursor: Option<&str>,
        limit: Option<u32>,
    ) -> Result<(Vec<JobRecord>, Option<String>), ServiceError> {
        let limit = i64::from(limit.unwrap_or(100));
        if !(1..=1000).contains(&limit) {
            return Err(ServiceError::Invalid(InvalidJob {
                path: "limit".into(),
                message: format!("must be in 1..=1000, got {limit}"),
            }));
        }
        let before = match cursor.filter(|c| !c.is_empty()) {
            None => None,
            Some(c) => Some(c.parse::<i64>().map_err(|_| {
                ServiceError::Invalid(InvalidJob {
                    path: "cursor".into(),
                    message: format!("not a cursor returned by this server: {c:?}"),
                })
            })?),
        };
        let tenant = who.map(|w| w.tenant.as_str());
        let jobs = self.store.list_jobs(tenant, status, before, limit).await?;
        let next = if i64::try_from(jobs.len()).unwrap_or(0) == limit {
            jobs.last().map(|j| j.seq.to_string())
        } else {
            None
        };
        Ok((jobs, next))
    }

    /// Cancels a job: a queued one at once, a running one as soon as its worker sees the
    /// flag (at once in this process). A finished job is returned unchanged.
    pub async fn cancel(
        &self,
        id: &str,
        who: Option<&Principal>,
    ) -> Result<JobRecord, ServiceError> {
        let job = self.job(id, who).await?;
        if job.status().is_terminal() {
            return Err(ServiceError::Conflict(format!(
                "job {id} is already {}: only a queued or running job can be cancelled",
                job.status().as_str()
            )));
        }
        if self.store.cancel(id, now_ms()).await? {
            lock(&self.handoff).take(id);
        }
        if let Some(running) = lock(&self.running).get(id) {
            running.stop(StopReason::User);
        }
        let _ = self.changes.send(id.to_string());
        self.job_record(id).await
    }

    /// The stored result of a parameter hash, marked used, if `who` has a job with that
    /// hash (another tenant's result is not found).
    pub async fn result(
        &self,
        hash: &str,
        who: Option<&Principal>,
    ) -> Result<StoredResult, ServiceError> {
        let not_found = || ServiceError::NotFound(format!("result {hash}"));
        if let Some(who) = who
            && !self.store.tenant_has_hash(&who.tenant, hash).await?
        {
            return Err(not_found());
        }
        self.stored_result(hash).await?.ok_or_else(not_found)
    }

    /// The stored result of a parameter hash, marked used.
    async fn stored_result(&self, hash: &str) -> Result<Option<StoredResult>, ServiceError> {
        let Some(result) = self.store.get_result(hash).await? else {
            return Ok(None);
        };
        if let Err(e) = self.store.touch_result(hash, now_ms()).await {
            tracing::warn!(error = %e, "marking a result used failed");
        }
        Ok(Some(result))
    }

    /// The series of a stored result, to read a chunk at a time.
    pub fn series(&self, result: &StoredResult) -> results::StoredSeries {
        results::StoredSeries::new(
            Arc::clone(&self.store),
            result.hash.clone(),
            result.layout.clone(),
        )
    }

    /// The result of a succeeded job `who` may see.
    pub async fn job_result(
        &self,
        id: &str,
        who: Option<&Principal>,
    ) -> Result<(JobRecord, StoredResult), ServiceError> {
        let job = self.job(id, who).await?;
        if job.status() != JobStatus::Succeeded {
            return Err(ServiceError::NoResult(format!(
                "job {id} is {}, it has no series{}",
                job.status().as_str(),
                job.error
                    .as_deref()
                    .map(|e| format!(" ({e})"))
                    .unwrap_or_default()
            )));
        }
        let result = self.stored_result(&job.hash).await?.ok_or_else(|| {
            ServiceError::NoResult(format!(
                "job {id} succeeded, but its result has been evicted from the result cache \
                 (the server's --cache-size); submitting the job again computes it"
            ))
        })?;
        Ok((job, result))
    }

    /// Database reachable and not shutting down.
    pub async fn ready(&self) -> Result<(), String> {
        if !self.accepting() {
            return Err("shutting down".into());
        }
        self.store.ping().await.map_err(|e| e.to_string())
    }

    /// Prometheus text exposition, with the job gauges read from the store.
    pub async fn render_metrics(&self) -> Result<String, ServiceError> {
        let counts = self.store.count_by_status().await?;
        let sizes = metrics::StoreSizes {
            store: self.store.store_bytes().await?,
            results: self.store.cache_bytes().await?,
        };
        Ok(self.metrics.render(&counts, sizes))
    }

    /// Graceful shutdown: refuse submissions, stop claiming, checkpoint running jobs back
    /// to the queue, and wait for the worker threads.
    pub async fn shutdown(&self) {
        self.stopping.send_replace(true);
        for running in lock(&self.running).values() {
            running.stop(StopReason::Checkpoint);
        }
        self.work.notify_waiters();
        let threads = std::mem::take(&mut *lock(&self.workers));
        let joined = tokio::task::spawn_blocking(move || {
            for t in threads {
                let _ = t.join();
            }
        });
        let _ = joined.await;
    }
}

/// Locks a mutex, recovering the data if a panicking thread poisoned it (the data here are
/// maps and progress values that stay consistent at every step).
/// The clean-ups, every `maintenance` interval until the service stops: finished job
/// records past the retention, then results beyond the cache's size limit. Every instance
/// runs them; they are idempotent.
async fn maintain(svc: Arc<Service>) {
    let mut stop = svc.stopping.subscribe();
    let mut tick = tokio::time::interval(svc.config.maintenance);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = stop.changed() => return,
            _ = tick.tick() => {}
        }
        let now = now_ms();
        if let Some(retention) = svc.config.retention {
            match svc.store.expire_jobs(now - ms(retention)).await {
                Ok(0) => {}
                Ok(n) => {
                    svc.metrics.expired.inc_by(n);
                    tracing::info!(jobs = n, "finished job records past the retention deleted");
                }
                Err(e) => tracing::warn!(error = %e, "deleting expired jobs failed"),
            }
        }
        if let Some(limit) = svc.config.cache_limit {
            let limit = i64::try_from(limit).unwrap_or(i64::MAX);
            match svc
                .store
                .evict_results(limit, now - ms(svc.config.result_pin))
                .await
            {
                Ok((0, _)) => {}
                Ok((n, bytes)) => {
                    svc.metrics.evicted.inc_by(n);
                    tracing::info!(results = n, bytes, "least recently used results evicted");
                }
                Err(e) => tracing::warn!(error = %e, "evicting results failed"),
            }
        }
    }
}

/// A duration in milliseconds, as the store keeps times.
pub(crate) fn ms(d: Duration) -> i64 {
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}

/// The text of a caught panic.
pub(crate) fn panic_message(panic: &Box<dyn std::any::Any + Send>) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "meshdeploy".into())
}
