//! Design studies in the service: a study's points are ordinary jobs of the queue, fed to
//! it a window at a time, and each point's outcome is recorded on the study once its job
//! has finished.
//!
//! - Submission parses the study ([`StudySpec::from_json`]), expands its design and checks
//!   every point with the engine's own checks (no net is form-found, nothing is solved), so
//!   an invalid point refuses the whole study as `points[k] (path=value, ...)` with its
//!   field. The study and its points (axis values and parameter hash) are stored in one
//!   transaction; nothing is queued yet, so no study fills the queue.
//! - A driver on every instance ([`drive`]) advances each running study: it records the
//!   outcomes of finished points (their metrics read once from the result's summary), then
//!   submits the next points as ordinary jobs. Points whose result is stored are answered
//!   from the cache at once; the others enter the queue while fewer than [`STUDY_WINDOW`]
//!   of the study's points are queued or running, so other jobs keep their turn. A point
//!   identical to an active job attaches to it, like any submission. With a `frontier`,
//!   once every point has finished the driver adds the next bisection points
//!   ([`StudySpec::frontier_round`]) until none is left; then the study is `done`.
//! - Every step is idempotent and guarded in the store (a point takes its job once, an
//!   outcome is recorded once, a frontier round is added once), so several instances
//!   drive the same studies on PostgreSQL, and a restarted instance resumes where the
//!   store says the study is.
//! - A study belongs to the tenant of its key; another tenant's study is not found.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;
use std::time::Duration;

use futures::Stream;
use serde::Serialize;
use serde_json::Value;
use tokio::sync::broadcast::error::RecvError;

use super::{InvalidJob, Service, ServiceError, lock, now_ms};
use crate::auth::Principal;
use crate::store::{
    JobStatus, NewJob, NewPoint, NewStudy, PendingPoint, PointOutcome, StudyPointRow, StudyRecord,
    SubmittedAs,
};
use meshdeploy_engine::JobError;
use meshdeploy_engine::study::{self, FrontierLine, PointKind, Ranking, Row, StudySpec};

/// Default largest number of points of one study (`serve --study-limit`), frontier points
/// included.
pub const DEFAULT_STUDY_LIMIT: usize = study::DEFAULT_MAX_POINTS;

/// Most points of one study queued or running at once.
pub const STUDY_WINDOW: usize = 64;

/// Most cached points a driver step answers for one study (the rest on the next step).
const CACHED_PER_STEP: i64 = 2_000;

/// Most ranked points a study's overview carries (its table has them all).
pub const RANKING_SHOWN: usize = 100;

meshdeploy_engine::named_enum! {
    /// Where a study stands. Its name is the `state` column and the API's field.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
    pub enum StudyState {
        /// Points are being computed (or wait for their turn).
        Running => "running",
        /// Every point has finished.
        Done => "done",
        /// Cancelled by request.
        Cancelled => "cancelled",
        /// Stopped: a metric named an object or an array (see `error`).
        Failed => "failed",
    }
}

/// The schema of a study's state: a string, one of the names (stated by hand, as for
/// [`JobStatus`], since the derive would not see the names through the macro).
impl utoipa::PartialSchema for StudyState {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, Type};
        ObjectBuilder::new()
            .schema_type(Type::String)
            .enum_values(Some(StudyState::NAMES))
            .description(Some("State of a study: running, done, cancelled or failed"))
            .into()
    }
}

impl utoipa::ToSchema for StudyState {}

/// A point not yet submitted, in the table: `pending` (or `cancelled` once its study is).
pub const PENDING: &str = "pending";

/// The studies' shared state in one service.
pub(crate) struct Studies {
    /// Parsed studies by id (a study's JSON never changes).
    specs: std::sync::Mutex<HashMap<String, Arc<StudySpec>>>,
    /// Ids of studies with newly recorded points or a new state, for event streams.
    pub(crate) changes: tokio::sync::broadcast::Sender<String>,
    /// Wakes the driver (a study was submitted).
    pub(crate) wake: tokio::sync::Notify,
}

impl Studies {
    pub(crate) fn new() -> Self {
        Self {
            specs: std::sync::Mutex::new(HashMap::new()),
            changes: tokio::sync::broadcast::channel(1024).0,
            wake: tokio::sync::Notify::new(),
        }
    }
}

/// A study's answer to its submission.
#[derive(Debug, Clone)]
pub struct StudyAccepted {
    pub study: StudyRecord,
    /// Points whose result is already stored: answered from the cache, nothing computed.
    pub cached: usize,
}

/// A study with its points.
#[derive(Debug, Clone)]
pub struct StudyTable {
    pub record: StudyRecord,
    pub spec: Arc<StudySpec>,
    pub rows: Vec<Row>,
    /// Whether each row's point was answered from the result cache.
    pub cached: Vec<bool>,
}

/// The crossings found so far along the frontier's axis, line by line.
#[derive(Debug, Clone, Serialize)]
pub struct FrontierView {
    pub axis: String,
    pub metric: String,
    pub tolerance: f64,
    pub lines: Vec<FrontierLine>,
}

/// A study's progress: counts by status and what is known so far.
#[derive(Debug, Clone, Serialize)]
pub struct StudyOverview {
    /// Points so far (design points, then frontier points).
    pub points: usize,
    /// Points whose job has finished (succeeded, failed or cancelled).
    pub done: usize,
    /// Points by status: `pending` (not yet queued), `queued`, `running`, `succeeded`,
    /// `failed`, `cancelled`.
    pub counts: BTreeMap<String, usize>,
    /// Points answered from the result cache.
    pub cached: usize,
    /// The ranking of the points finished so far (the best [`RANKING_SHOWN`]), if the
    /// study ranks.
    pub ranking: Option<Ranking>,
    /// The frontier so far, if the study has one.
    pub frontier: Option<FrontierView>,
}

impl StudyTable {
    pub fn state(&self) -> StudyState {
        self.record.state.parse().unwrap_or(StudyState::Running)
    }

    /// Counts, ranking and frontier of the rows.
    pub fn overview(&self) -> StudyOverview {
        let mut counts = BTreeMap::new();
        for name in std::iter::once(PENDING).chain(JobStatus::NAMES.iter().copied()) {
            counts.insert(name.to_string(), 0);
        }
        let mut done = 0;
        for row in &self.rows {
            *counts.entry(row.status.clone()).or_default() += 1;
            if row
                .status
                .parse::<JobStatus>()
                .is_ok_and(JobStatus::is_terminal)
            {
                done += 1;
            }
        }
        let cached = self.cached.iter().filter(|&&c| c).count();
        let ranking = self.spec.ranking(&self.rows).map(|mut r| {
            r.points.truncate(RANKING_SHOWN);
            r
        });
        StudyOverview {
            points: self.rows.len(),
            done,
            counts,
            cached,
            ranking,
            frontier: self.frontier(),
        }
    }

    /// The frontier of the rows finished so far.
    pub fn frontier(&self) -> Option<FrontierView> {
        let f = self.spec.frontier.as_ref()?;
        let finished: Vec<Row> = self
            .rows
            .iter()
            .filter(|r| {
                r.status
                    .parse::<JobStatus>()
                    .is_ok_and(JobStatus::is_terminal)
            })
            .cloned()
            .collect();
        Some(FrontierView {
            axis: f.axis.clone(),
            metric: f.metric.clone(),
            tolerance: f.tolerance,
            lines: self.spec.frontier_round(&finished, 0).lines,
        })
    }
}

fn invalid(e: JobError) -> ServiceError {
    ServiceError::Invalid(InvalidJob {
        path: e.path,
        message: e.message,
    })
}

/// The base job with a point's axis values set.
fn point_job(spec: &StudySpec, paths: &[Vec<study::Step>], values: &[Value]) -> Value {
    let mut job = spec.base.clone();
    for (steps, v) in paths.iter().zip(values) {
        // Each path was tried on the base job at submission.
        let _ = study::set_path(&mut job, steps, v.clone());
    }
    job
}

fn axis_paths(spec: &StudySpec) -> Result<Vec<Vec<study::Step>>, JobError> {
    spec.axes
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let steps = study::parse_path(&a.path).map_err(|m| JobError {
                path: format!("axes[{i}].path"),
                message: m,
            })?;
            let mut probe = spec.base.clone();
            study::set_path(&mut probe, &steps, Value::Null).map_err(|m| JobError {
                path: format!("axes[{i}].path"),
                message: m,
            })?;
            Ok(steps)
        })
        .collect()
}

/// The principal a study's points are submitted for: its key's tenant, or none.
fn owner(record: &StudyRecord) -> Option<Principal> {
    record.key_id.as_ref().map(|key| Principal {
        key_id: key.clone(),
        tenant: record.tenant.clone(),
        scopes: Vec::new(),
        queue_limit: i64::MAX,
    })
}

impl Service {
    /// Validates a study for `who` (every point checked, nothing solved) and stores it;
    /// the driver computes its points.
    pub async fn submit_study(
        &self,
        study_json: &str,
        who: Option<&Principal>,
    ) -> Result<StudyAccepted, ServiceError> {
        if !self.accepting() {
            return Err(ServiceError::ShuttingDown);
        }
        let spec = StudySpec::from_json(study_json).map_err(|e| {
            match serde_json::from_str::<serde::de::IgnoredAny>(study_json) {
                Err(s) if s.is_syntax() || s.is_eof() => ServiceError::Malformed(s.to_string()),
                _ => invalid(e),
            }
        })?;
        let limit = self.config.study_limit;
        let values = spec.point_values(limit).map_err(invalid)?;
        let paths = axis_paths(&spec).map_err(invalid)?;
        let id = uuid::Uuid::new_v4().to_string();
        let label = spec.name.clone().unwrap_or_else(|| format!("study {id}"));
        // Checking thousands of points is CPU work: off the runtime.
        let checked = {
            let engine = Arc::clone(&self.engine);
            let spec = spec.clone();
            let tenant = who.map(|w| w.tenant.clone());
            tokio::task::spawn_blocking(move || -> Result<Vec<NewPoint>, ServiceError> {
                let mut points = Vec::with_capacity(values.len());
                for (k, v) in values.into_iter().enumerate() {
                    let job = point_job(&spec, &paths, &v);
                    let prepared = engine.prepare(&job.to_string()).map_err(|e| {
                        let field = if e.path.is_empty() {
                            e.message
                        } else {
                            e.to_string()
                        };
                        ServiceError::Invalid(InvalidJob {
                            path: format!("points[{k}] ({})", spec.describe(&v)),
                            message: field,
                        })
                    })?;
                    let hash = match &tenant {
                        Some(t) => super::engine::tenant_hash(&prepared.hash, t),
                        None => prepared.hash,
                    };
                    points.push(NewPoint {
                        idx: k as i64,
                        kind: PointKind::Grid.as_str().to_string(),
                        axis_values: Value::Array(v).to_string(),
                        hash,
                    });
                }
                Ok(points)
            })
            .await
            .map_err(|e| ServiceError::Internal(format!("checking a study's points: {e}")))??
        };
        let study = NewStudy {
            id: id.clone(),
            tenant: who.map(|w| w.tenant.clone()).unwrap_or_default(),
            key_id: who.map(|w| w.key_id.clone()),
            name: Some(label).filter(|_| spec.name.is_some()),
            spec: study_json.to_string(),
            created_at: now_ms(),
        };
        self.store.insert_study(&study, &checked).await?;
        let cached = self.store.study_stored_count(&id).await?;
        lock(&self.studies.specs).insert(id.clone(), Arc::new(spec));
        self.metrics.studies_submitted.inc();
        self.studies.wake.notify_one();
        let record = self
            .store
            .get_study(&id)
            .await?
            .ok_or_else(|| ServiceError::Internal(format!("study {id} vanished")))?;
        Ok(StudyAccepted {
            study: record,
            cached: usize::try_from(cached).unwrap_or(0),
        })
    }

    /// Study `id`'s record, if `who` may see it.
    pub async fn study_record(
        &self,
        id: &str,
        who: Option<&Principal>,
    ) -> Result<StudyRecord, ServiceError> {
        match self.store.get_study(id).await? {
            Some(s) if who.is_none_or(|w| w.tenant == s.tenant) => Ok(s),
            _ => Err(ServiceError::NotFound(format!("study {id}"))),
        }
    }

    /// The parsed spec of a stored study.
    fn study_spec(&self, record: &StudyRecord) -> Result<Arc<StudySpec>, ServiceError> {
        if let Some(spec) = lock(&self.studies.specs).get(&record.id) {
            return Ok(Arc::clone(spec));
        }
        let spec = Arc::new(StudySpec::from_json(&record.spec).map_err(|e| {
            ServiceError::Internal(format!("stored study {} does not parse: {e}", record.id))
        })?);
        let mut specs = lock(&self.studies.specs);
        if specs.len() >= 1_000 {
            specs.clear();
        }
        specs.insert(record.id.clone(), Arc::clone(&spec));
        Ok(spec)
    }

    /// Study `id` with every point, if `who` may see it.
    pub async fn study(
        &self,
        id: &str,
        who: Option<&Principal>,
    ) -> Result<StudyTable, ServiceError> {
        let record = self.study_record(id, who).await?;
        let spec = self.study_spec(&record)?;
        let rows = self.store.study_rows(id).await?;
        Ok(self.table_of(record, spec, rows))
    }

    fn table_of(
        &self,
        record: StudyRecord,
        spec: Arc<StudySpec>,
        rows: Vec<StudyPointRow>,
    ) -> StudyTable {
        let cancelled = record.state == StudyState::Cancelled.as_str();
        let columns = spec.columns().len();
        let (rows, cached) = rows
            .into_iter()
            .map(|r| {
                let cached = r.cached;
                (row_of(r, columns, cancelled), cached)
            })
            .unzip();
        StudyTable {
            record,
            spec,
            rows,
            cached,
        }
    }

    /// `who`'s studies, newest first (at most `limit`).
    pub async fn list_studies(
        &self,
        who: Option<&Principal>,
        limit: u32,
    ) -> Result<Vec<StudyRecord>, ServiceError> {
        let tenant = who.map(|w| w.tenant.as_str());
        Ok(self
            .store
            .list_studies(tenant, i64::from(limit.clamp(1, 1000)))
            .await?)
    }

    /// Cancels a running study: no more of its points are queued, and its queued or
    /// running jobs that no other submission shares are cancelled.
    pub async fn cancel_study(
        &self,
        id: &str,
        who: Option<&Principal>,
    ) -> Result<StudyTable, ServiceError> {
        let record = self.study_record(id, who).await?;
        if !self
            .store
            .finish_study(
                id,
                StudyState::Cancelled.as_str(),
                Some("cancelled by request"),
                now_ms(),
            )
            .await?
        {
            return Err(ServiceError::Conflict(format!(
                "study {id} is already {}: only a running study can be cancelled",
                record.state
            )));
        }
        self.stop_points(id).await?;
        let _ = self.studies.changes.send(id.to_string());
        self.study(id, who).await
    }

    /// Cancels the active jobs study `id` queued that nothing else shares.
    async fn stop_points(&self, id: &str) -> Result<(), ServiceError> {
        for job in self.store.study_cancellable_jobs(id).await? {
            match self.cancel(&job, None).await {
                Ok(_) | Err(ServiceError::Conflict(_)) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// One step of study `id`: record finished points, submit the next ones, add a
    /// frontier round or end the study. Returns whether the next step should follow at
    /// once: points answered from the cache have finished already, and the next step
    /// records them (and ends the study if they were the last).
    pub(crate) async fn advance_study(&self, id: &str) -> Result<bool, ServiceError> {
        let Some(record) = self.store.get_study(id).await? else {
            return Ok(false);
        };
        if record.state != StudyState::Running.as_str() {
            return Ok(false);
        }
        let spec = self.study_spec(&record)?;
        let columns = spec.columns();
        let mut outcomes = Vec::new();
        let mut active = 0usize;
        for p in self.store.study_open_points(id).await? {
            let status = p.job_status.as_deref().map(str::parse::<JobStatus>);
            let outcome = match status {
                Some(Ok(JobStatus::Queued | JobStatus::Running)) => {
                    active += 1;
                    continue;
                }
                Some(Ok(JobStatus::Succeeded)) | None => match p.summary {
                    Some(summary) => match succeeded(&spec, &summary) {
                        Ok((metrics, warnings)) => PointOutcome {
                            idx: p.idx,
                            status: JobStatus::Succeeded,
                            metrics,
                            error: None,
                            warnings,
                        },
                        Err(e) => {
                            let i = columns.iter().position(|c| *c == e.metric).unwrap_or(0);
                            let message = format!("metrics[{i}]: {e}");
                            self.store
                                .finish_study(
                                    id,
                                    StudyState::Failed.as_str(),
                                    Some(&message),
                                    now_ms(),
                                )
                                .await?;
                            self.stop_points(id).await?;
                            let _ = self.studies.changes.send(id.to_string());
                            return Ok(false);
                        }
                    },
                    None => PointOutcome {
                        idx: p.idx,
                        status: JobStatus::Failed,
                        metrics: empty_metrics(columns.len()),
                        error: Some(
                            "the point's result is no longer stored (evicted from the result \
                             cache); submitting the study again computes it"
                                .into(),
                        ),
                        warnings: "[]".into(),
                    },
                },
                Some(Ok(status)) => PointOutcome {
                    idx: p.idx,
                    status,
                    metrics: empty_metrics(columns.len()),
                    error: p.job_error,
                    warnings: "[]".into(),
                },
                Some(Err(_)) => continue,
            };
            outcomes.push(outcome);
        }
        let mut changed = self.store.record_points(id, &outcomes).await? > 0;

        // The next points: every one whose result is stored, then new work while the
        // window has room.
        let paths = axis_paths(&spec)
            .map_err(|e| ServiceError::Internal(format!("stored study {id}: {e}")))?;
        let who = owner(&record);
        let mut pending: Vec<(PendingPoint, bool)> = self
            .store
            .study_pending_points(id, true, CACHED_PER_STEP)
            .await?
            .into_iter()
            .map(|p| (p, true))
            .collect();
        let room = STUDY_WINDOW.saturating_sub(active);
        if room > 0 {
            pending.extend(
                self.store
                    .study_pending_points(id, false, room as i64)
                    .await?
                    .into_iter()
                    .map(|p| (p, false)),
            );
        }
        let submitted_any = !pending.is_empty();
        let answered = pending.iter().any(|(_, stored)| *stored);
        if submitted_any {
            self.submit_points(&record, &spec, &paths, who.as_ref(), pending)
                .await?;
        }
        if submitted_any {
            changed = true;
        }
        if changed {
            let _ = self.studies.changes.send(id.to_string());
        }
        if active > 0 || submitted_any {
            return Ok(answered);
        }

        // Every point has finished: a frontier round, or the end.
        let rows = self.store.study_rows(id).await?;
        if rows.iter().any(|r| r.status.is_none()) {
            return Ok(false);
        }
        let table = self.table_of(record.clone(), Arc::clone(&spec), rows);
        if spec.frontier.is_some() {
            let budget = self.config.study_limit.saturating_sub(table.rows.len());
            let round = spec.frontier_round(&table.rows, budget);
            if !round.points.is_empty() {
                let from = table.rows.len();
                let mut points = Vec::with_capacity(round.points.len());
                for (j, values) in round.points.into_iter().enumerate() {
                    let job = point_job(&spec, &paths, &values).to_string();
                    let hash = match self.prepare(&job, who.as_ref()) {
                        Ok(p) => p.hash,
                        Err(ServiceError::Invalid(e)) => {
                            // A bisection value the job refuses ends the frontier there.
                            tracing::warn!(study = id, error = %e, "a frontier point is invalid");
                            continue;
                        }
                        Err(e) => return Err(e),
                    };
                    points.push(NewPoint {
                        idx: (from + j) as i64,
                        kind: PointKind::Frontier.as_str().to_string(),
                        axis_values: Value::Array(values).to_string(),
                        hash,
                    });
                }
                if !points.is_empty() {
                    // Indices stay contiguous: renumber what is kept.
                    for (j, p) in points.iter_mut().enumerate() {
                        p.idx = (from + j) as i64;
                    }
                    self.store.grow_study(id, from as i64, &points).await?;
                    let _ = self.studies.changes.send(id.to_string());
                    self.studies.wake.notify_one();
                    return Ok(false);
                }
            }
        }
        if self
            .store
            .finish_study(id, StudyState::Done.as_str(), None, now_ms())
            .await?
        {
            self.metrics.studies_done.inc();
            let _ = self.studies.changes.send(id.to_string());
        }
        Ok(false)
    }

    /// Submits pending points of a study as jobs, in one store transaction: a point whose
    /// result is stored as a cache hit, the others prepared for this process's workers.
    async fn submit_points(
        &self,
        record: &StudyRecord,
        spec: &StudySpec,
        paths: &[Vec<study::Step>],
        who: Option<&Principal>,
        pending: Vec<(PendingPoint, bool)>,
    ) -> Result<(), ServiceError> {
        let id = &record.id;
        let columns = spec.columns().len();
        let label = record.name.clone().unwrap_or_else(|| format!("study {id}"));
        let timeout_ms = i64::try_from(self.config.job_timeout.as_millis()).unwrap_or(i64::MAX);
        let mut jobs = Vec::with_capacity(pending.len());
        let mut refused = Vec::new();
        let mut handed = Vec::new();
        for (p, stored) in pending {
            let values: Vec<Value> = serde_json::from_str(&p.axis_values).map_err(|e| {
                ServiceError::Internal(format!("stored point {id}[{}]: {e}", p.idx))
            })?;
            let mut job = point_job(spec, paths, &values);
            let name = format!("{label} [{}]", p.idx);
            if let Value::Object(o) = &mut job {
                o.insert("name".into(), Value::String(name.clone()));
            }
            let text = job.to_string();
            let new_id = uuid::Uuid::new_v4().to_string();
            // A point without a stored result is prepared for the worker that takes it.
            // (Checked at submission: only a changed engine refuses it now.)
            let hash = if self.config.isolation.is_none() && !stored {
                match self.prepare(&text, who) {
                    Ok(prepared) => {
                        lock(&self.handoff).insert(new_id.clone(), prepared.job);
                        handed.push(new_id.clone());
                        prepared.hash
                    }
                    Err(ServiceError::Invalid(e)) => {
                        refused.push(PointOutcome {
                            idx: p.idx,
                            status: JobStatus::Failed,
                            metrics: empty_metrics(columns),
                            error: Some(format!("invalid point: {e}")),
                            warnings: "[]".into(),
                        });
                        continue;
                    }
                    Err(e) => return Err(e),
                }
            } else {
                p.hash.clone()
            };
            jobs.push((
                p.idx,
                NewJob {
                    id: new_id,
                    hash,
                    name: Some(name),
                    batch_id: None,
                    spec: text,
                    timeout_ms,
                    tenant: record.tenant.clone(),
                    key_id: record.key_id.clone(),
                },
            ));
        }
        self.store.record_points(id, &refused).await?;
        let submissions = self.store.submit_points(id, &jobs, now_ms()).await;
        let queued: std::collections::HashSet<&str> = submissions
            .as_ref()
            .map(|subs| {
                subs.iter()
                    .filter(|s| s.how == SubmittedAs::Queued)
                    .map(|s| s.job_id.as_str())
                    .collect()
            })
            .unwrap_or_default();
        {
            let mut handoff = lock(&self.handoff);
            for job in handed.iter().filter(|j| !queued.contains(j.as_str())) {
                handoff.take(job);
            }
        }
        let n_queued = queued.len();
        for s in submissions? {
            self.metrics.submitted.inc();
            match s.how {
                SubmittedAs::Queued => {}
                SubmittedAs::Attached => self.metrics.attached.inc(),
                SubmittedAs::Cached => self.metrics.cache_hits.inc(),
            }
        }
        for _ in 0..n_queued {
            self.work.notify_one();
        }
        Ok(())
    }

    /// The recorded rows of study `id` after event number `after`, then, once the study
    /// has ended and every row has been sent, the study itself: the study's event stream.
    pub fn study_events(
        self: &Arc<Self>,
        id: String,
        who: Option<Principal>,
        after: i64,
    ) -> impl Stream<Item = Result<StudyEvent, ServiceError>> + Send + 'static {
        let svc = Arc::clone(self);
        async_stream::try_stream! {
            let mut changes = svc.studies.changes.subscribe();
            let mut stopping = svc.stopping.subscribe();
            let mut after = after;
            loop {
                let record = svc.study_record(&id, who.as_ref()).await?;
                let spec = svc.study_spec(&record)?;
                let columns = spec.columns().len();
                loop {
                    let rows = svc.store.study_rows_after(&id, after, 500).await?;
                    if rows.is_empty() {
                        break;
                    }
                    for r in rows {
                        let seq = r.done_seq.unwrap_or(after);
                        after = after.max(seq);
                        yield StudyEvent::Row { seq, row: row_of(r, columns, false) };
                    }
                }
                if record.state != StudyState::Running.as_str() && after >= record.recorded {
                    yield StudyEvent::Ended(svc.study(&id, who.as_ref()).await?);
                    break;
                }
                if !svc.accepting() {
                    Err(ServiceError::ShuttingDown)?;
                }
                super::events::wait_for_change(&mut changes, &mut stopping, Some(&id), Duration::from_millis(500))
                    .await;
            }
        }
    }
}

/// One event of a study's stream.
#[derive(Debug, Clone)]
pub enum StudyEvent {
    /// A point finished; `seq` numbers the recorded points of the study from 1.
    Row { seq: i64, row: Row },
    /// The study has ended and every row was sent: the study with every point.
    Ended(StudyTable),
}

fn empty_metrics(n: usize) -> String {
    Value::Array(vec![Value::Null; n]).to_string()
}

/// The metrics and warnings of a succeeded point, as stored.
fn succeeded(spec: &StudySpec, summary: &str) -> Result<(String, String), study::NotScalar> {
    let doc: Value = serde_json::from_str(summary).unwrap_or(Value::Null);
    let metrics = spec.row_values(&doc)?;
    let warnings = doc
        .get("warnings")
        .cloned()
        .filter(Value::is_array)
        .unwrap_or_else(|| Value::Array(Vec::new()));
    Ok((Value::Array(metrics).to_string(), warnings.to_string()))
}

/// A stored point as a row of the table.
fn row_of(r: StudyPointRow, columns: usize, cancelled: bool) -> Row {
    let parse = |text: Option<&str>| text.and_then(|t| serde_json::from_str::<Value>(t).ok());
    let values = match parse(Some(&r.axis_values)) {
        Some(Value::Array(v)) => v,
        _ => Vec::new(),
    };
    let metrics = match parse(r.metrics.as_deref()) {
        Some(Value::Array(v)) if v.len() == columns => v,
        _ => vec![Value::Null; columns],
    };
    let warnings = match parse(r.warnings.as_deref()) {
        Some(Value::Array(v)) => v
            .into_iter()
            .filter_map(|w| w.as_str().map(str::to_string))
            .collect(),
        _ => Vec::new(),
    };
    let status = r
        .status
        .or(r.job_status)
        .unwrap_or_else(|| if cancelled { "cancelled" } else { PENDING }.to_string());
    Row {
        index: usize::try_from(r.idx).unwrap_or(0),
        kind: serde_json::from_value(Value::String(r.kind)).unwrap_or(PointKind::Grid),
        values,
        status,
        metrics,
        error: r.error,
        warnings,
        job_id: r.job_id,
    }
}

/// Advances every running study until the service stops: at once when a study is
/// submitted or the last pass answered points from the cache, soon after jobs change (at
/// most every 50 ms), and every second otherwise.
pub(crate) async fn drive(svc: Arc<Service>) {
    let mut stop = svc.stopping.subscribe();
    let mut changes = svc.changes.subscribe();
    // A step that answered points from the cache asks for the next at once: those
    // points have finished, and no job change will announce them.
    let mut again = false;
    loop {
        if std::mem::take(&mut again) {
            tokio::task::yield_now().await;
        } else {
            tokio::select! {
            _ = stop.changed() => return,
            () = svc.studies.wake.notified() => {}
            changed = changes.recv() => {
                if matches!(changed, Err(RecvError::Closed)) {
                    return;
                }
                // Many jobs change at once: one step for them all.
                tokio::time::sleep(Duration::from_millis(50)).await;
                while changes.try_recv().is_ok() {}
            }
            () = tokio::time::sleep(Duration::from_secs(1)) => {}
            }
        }
        if *stop.borrow() {
            return;
        }
        let ids = match svc.store.running_studies().await {
            Ok(ids) => ids,
            Err(e) => {
                tracing::warn!(error = %e, "listing running studies failed");
                continue;
            }
        };
        for id in ids {
            match svc.advance_study(&id).await {
                Ok(at_once) => again |= at_once,
                Err(ServiceError::ShuttingDown) => return,
                Err(e) => tracing::warn!(study = %id, error = %e, "advancing a study failed"),
            }
        }
    }
}
