//! The REST front end (axum): thin handlers over [`Service`], `application/problem+json`
//! errors built in one place ([`problem`]) from the table of error codes ([`Code`]), OpenAPI generated from the handlers
//! (utoipa) at `/openapi.json`, `/healthz`, `/readyz`, Prometheus `/metrics`, a request id
//! (`x-request-id`, made if absent, echoed back) in every request's tracing span, a request
//! body limit, and gzip for responses whose client accepts it (large series).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{DefaultBodyLimit, FromRef, Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, Request, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Extension, Json, Router};
use futures::StreamExt;
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use tower_http::CompressionLevel;
use tower_http::compression::CompressionLayer;
use tower_http::compression::predicate::{NotForContentType, Predicate, SizeAbove};
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;
use utoipa::{OpenApi, ToSchema};

use super::codes::Code;
use super::openapi::{BatchBody, ClosedJobObjects, JobLinks, SharedErrors};
use super::studies;
use crate::auth::{self, Authenticator, Principal};
use crate::service::events::{DEFAULT_CHUNK_ROWS, JobEvent};
use crate::service::{Service, ServiceError, Submitted};
use crate::store::{JobRecord, JobStatus};
use axum::middleware::Next;
use meshdeploy_engine::output::Series;

/// Default request body limit [bytes].
pub const DEFAULT_BODY_LIMIT: usize = 8 * 1024 * 1024;
/// Responses smaller than this [bytes] are sent uncompressed (see the compression layer).
const COMPRESS_ABOVE: u16 = 8 * 1024;

/// Progress of a job.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ProgressView {
    /// Current phase: `net_curve`, `time_series` or `actual_motion`; null before the first
    /// progress report.
    pub phase: Option<String>,
    /// Fraction of the whole job done, 0..=1.
    pub fraction: f64,
}

/// A job as the API shows it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobView {
    pub id: String,
    /// Parameter hash (SHA-256 hex of the normalised job and the model version).
    pub hash: String,
    pub status: JobStatus,
    /// The result came from the cache; nothing was computed for this job.
    pub cached: bool,
    /// Only in submission answers: an identical job was queued or running, and this is
    /// that job.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attached: Option<bool>,
    pub name: Option<String>,
    pub batch_id: Option<String>,
    pub progress: ProgressView,
    /// Claims of the job by a worker so far.
    pub attempts: i64,
    /// A cancel was requested while the job was running.
    pub cancel_requested: bool,
    /// Milliseconds since the Unix epoch.
    pub created_at_ms: i64,
    pub started_at_ms: Option<i64>,
    pub finished_at_ms: Option<i64>,
    /// Samples of the series, once succeeded.
    pub samples: Option<i64>,
    /// The engine summary, once succeeded (only from `GET /v1/jobs/{id}` and `done`
    /// events).
    #[schema(value_type = Option<meshdeploy_engine::Summary>)]
    pub summary: Option<Box<RawValue>>,
    /// Why the job failed or was cancelled.
    pub error: Option<String>,
}

impl JobView {
    pub fn from_record(job: JobRecord) -> Self {
        let summary = job.summary.and_then(|s| RawValue::from_string(s).ok());
        Self {
            id: job.id,
            hash: job.hash,
            status: job.status.0,
            cached: job.cached,
            attached: None,
            name: job.name,
            batch_id: job.batch_id,
            progress: ProgressView {
                phase: job.phase,
                fraction: job.progress,
            },
            attempts: job.attempts,
            cancel_requested: job.cancel_requested,
            created_at_ms: job.created_at,
            started_at_ms: job.started_at,
            finished_at_ms: job.finished_at,
            samples: job.samples,
            summary,
            error: job.error,
        }
    }

    fn from_submitted(s: Submitted) -> Self {
        let mut view = Self::from_record(s.job);
        view.cached = s.cached;
        view.attached = Some(s.attached);
        view
    }
}

/// A page of jobs.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobPage {
    pub jobs: Vec<JobView>,
    /// Pass as `cursor` for the next page; null on the last page.
    pub next_cursor: Option<String>,
}

/// The jobs of a batch, in submission order.
#[derive(Debug, Serialize, ToSchema)]
pub struct BatchView {
    pub batch_id: String,
    pub jobs: Vec<JobView>,
}

/// A stored result.
#[derive(Debug, Serialize, ToSchema)]
pub struct ResultView {
    pub hash: String,
    pub samples: i64,
    #[schema(value_type = meshdeploy_engine::Summary)]
    pub summary: Box<RawValue>,
    /// Columns of equal length: `{"t": [...], "phi": [...], ...}`.
    #[schema(value_type = Object)]
    pub series: Box<RawValue>,
}

/// An RFC 9457 problem document.
#[derive(Debug, Serialize, ToSchema)]
pub struct Problem {
    /// Stable problem kind, `urn:meshdeploy:problem:<code>`.
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// JSON path of the offending field, for invalid jobs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// An error response: a problem document with its status (and a retry hint for 429).
pub struct ApiError {
    status: StatusCode,
    problem: Box<Problem>,
    retry_after: Option<u64>,
}

/// The one function that builds a problem from the table of error codes.
fn problem(code: Code, detail: String) -> ApiError {
    let status = code.http();
    ApiError {
        status,
        problem: Box::new(Problem {
            kind: code.problem_type(),
            title: code.title().into(),
            status: status.as_u16(),
            detail,
            field: None,
        }),
        retry_after: None,
    }
}

/// A service error as a problem: its code's row, plus the field of an invalid job and the
/// retry hint of a full queue or an unreachable database.
impl From<ServiceError> for ApiError {
    fn from(e: ServiceError) -> Self {
        let code = Code::of(&e);
        let mut p = problem(code, e.to_string());
        p.retry_after = Code::retry_after(&e);
        match e {
            ServiceError::Invalid(inv) => {
                p.problem.field = Some(inv.path).filter(|f| !f.is_empty())
            }
            ServiceError::Store(_) | ServiceError::Internal(_) => {
                tracing::error!(error = %p.problem.detail, code = code.slug(), "database or internal error");
            }
            _ => {}
        }
        p
    }
}

impl From<BytesRejection> for ApiError {
    fn from(r: BytesRejection) -> Self {
        let code = if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
            Code::BodyTooLarge
        } else {
            Code::BadBody
        };
        problem(code, r.body_text())
    }
}

/// A bad query parameter (or request header) `field`: 400 `bad-query`, like a query of the
/// wrong type.
pub(super) fn bad_query(field: &str, detail: String) -> ApiError {
    let mut p = problem(Code::BadQuery, format!("{field}: {detail}"));
    p.problem.field = Some(field.to_string());
    p
}

impl From<QueryRejection> for ApiError {
    fn from(r: QueryRejection) -> Self {
        problem(Code::BadQuery, r.body_text())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut res = (self.status, Json(self.problem)).into_response();
        res.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if let Some(secs) = self.retry_after {
            res.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        res
    }
}

pub(super) type ApiResult<T> = Result<T, ApiError>;

pub(super) fn utf8(body: &Bytes) -> ApiResult<&str> {
    std::str::from_utf8(body).map_err(|e| ServiceError::Malformed(format!("not UTF-8: {e}")).into())
}

/// Most finished-job documents kept (the map is emptied when full).
const FINISHED_DOCS: usize = 10_000;

/// The serialized `GET /v1/jobs/{id}` documents of finished jobs: a finished job never
/// changes, so polling one answers with shared bytes, without cloning the record, checking
/// its summary JSON again and serializing it.
/// Each document is kept with its job's `finished_at`, so that it is dropped once the job
/// is past the retention.
/// Each is kept with its job's tenant too, and answers only that tenant's requests.
#[derive(Default)]
struct FinishedDocs(Mutex<HashMap<String, FinishedDoc>>);

/// A finished job's document: its `finished_at`, its tenant, the JSON bytes.
type FinishedDoc = (Option<i64>, String, Bytes);

impl FinishedDocs {
    /// The document of job `id`, if kept, current, and `who`'s to see.
    fn get(&self, id: &str, svc: &Service, who: Option<&Principal>) -> Option<Bytes> {
        let mut docs = crate::service::lock(&self.0);
        let (finished_at, tenant, doc) = docs.get(id)?;
        if svc.expired(*finished_at) {
            docs.remove(id);
            return None;
        }
        who.is_none_or(|w| w.tenant == *tenant).then(|| doc.clone())
    }

    fn insert(&self, id: String, doc: FinishedDoc) {
        let mut docs = crate::service::lock(&self.0);
        if docs.len() >= FINISHED_DOCS {
            docs.clear();
        }
        docs.insert(id, doc);
    }
}

/// The caller of a request, when the server asks for keys (see [`authenticate`]).
pub(super) type Caller = Option<Extension<Principal>>;

pub(super) fn who(caller: &Caller) -> Option<&Principal> {
    caller.as_ref().map(|Extension(p)| p)
}

/// The handlers' state.
#[derive(Clone)]
struct RestState {
    svc: Arc<Service>,
    docs: Arc<FinishedDocs>,
}

impl FromRef<RestState> for Arc<Service> {
    fn from_ref(state: &RestState) -> Self {
        Arc::clone(&state.svc)
    }
}

fn json_response(body: Bytes) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

/// Lets a request in if its key has the scope the request needs (see [`crate::auth`]);
/// answers 401 (with `WWW-Authenticate: Bearer`) or 403 otherwise.
async fn authenticate(
    State(auth): State<Arc<Authenticator>>,
    mut request: Request<Body>,
    next: Next,
) -> Response {
    let Some(scope) = auth::rest_scope(request.method(), request.uri().path()) else {
        return next.run(request).await;
    };
    let header = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    match auth.check(header, scope).await {
        Ok(principal) => {
            if let Some(principal) = principal {
                request.extensions_mut().insert(principal);
            }
            next.run(request).await
        }
        Err(e) => {
            let unauthenticated = matches!(e, ServiceError::Unauthenticated(_));
            let mut response = ApiError::from(e).into_response();
            if unauthenticated {
                response
                    .headers_mut()
                    .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            }
            response
        }
    }
}

/// The router of the REST API, its requests checked by `auth`.
pub fn router(svc: Arc<Service>, body_limit: usize, auth: Arc<Authenticator>) -> Router {
    let state = RestState {
        svc,
        docs: Arc::default(),
    };
    let trace = TraceLayer::new_for_http().make_span_with(|req: &Request<_>| {
        let id = req
            .headers()
            .get("x-request-id")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("-");
        tracing::info_span!("http", method = %req.method(), uri = %req.uri(), request_id = %id)
    });
    Router::new()
        .route("/v1/jobs", get(list_jobs).post(submit_job))
        .route("/v1/jobs/events", get(list_events))
        .route("/v1/jobs/{id}", get(get_job).delete(cancel_job))
        .route("/v1/jobs/{id}/series", get(get_series))
        .route("/v1/jobs/{id}/net", get(get_net))
        .route("/v1/jobs/{id}/events", get(job_events))
        .route("/v1/batches", axum::routing::post(submit_batch))
        .route("/v1/batches/{id}", get(get_batch))
        .route("/v1/results/{hash}", get(get_result))
        .route(
            "/v1/studies",
            get(studies::list_studies).post(studies::submit_study),
        )
        .route(
            "/v1/studies/{id}",
            get(studies::get_study).delete(studies::cancel_study),
        )
        .route("/v1/studies/{id}/table", get(studies::get_table))
        .route("/v1/studies/{id}/events", get(studies::study_events))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .route("/openapi.json", get(openapi))
        .route("/", get(super::dashboard::index))
        .route("/ui/{*file}", get(super::dashboard::asset))
        .fallback(|| async { ApiError::from(ServiceError::NotFound("route".into())) })
        .with_state(state)
        .layer(axum::middleware::from_fn_with_state(auth, authenticate))
        .layer(DefaultBodyLimit::max(body_limit))
        // Compressed where it pays: series and other large bodies. The small job and
        // summary documents that dashboards poll go uncompressed: compressing them costs
        // more latency than it saves in transfer. zstd for clients that take it (browsers
        // do), gzip otherwise, both at their fastest level: a 100,001-sample series is
        // 22 MB of JSON, which gzip's default level takes seconds of a core to compress.
        .layer(
            CompressionLayer::new()
                .quality(CompressionLevel::Fastest)
                .compress_when(
                    SizeAbove::new(COMPRESS_ABOVE)
                        .and(NotForContentType::GRPC)
                        .and(NotForContentType::IMAGES)
                        .and(NotForContentType::SSE),
                ),
        )
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(trace)
        .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
}

/// Submit a job (the JSON job of `meshdeploy run`).
#[utoipa::path(post, path = "/v1/jobs",
    request_body(content = meshdeploy_engine::JobSpec, description = "The job of `meshdeploy run`", content_type = "application/json"),
    responses(
        (status = 202, description = "Queued, attached to an identical job, or answered from the cache", body = JobView),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body over the limit", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid job; `field` names it", body = Problem, content_type = "application/problem+json"),
    ))]
async fn submit_job(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<Response> {
    let body = body?;
    let submitted = svc.submit(utf8(&body)?, who(&caller)).await?;
    let location = format!("/v1/jobs/{}", submitted.job.id);
    let mut res = (
        StatusCode::ACCEPTED,
        Json(JobView::from_submitted(submitted)),
    )
        .into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        res.headers_mut().insert(header::LOCATION, v);
    }
    Ok(res)
}

/// Submit several jobs: a JSON array of jobs, or `{"jobs": [...]}`. Every job is validated
/// before any is queued.
#[utoipa::path(post, path = "/v1/batches",
    request_body(content = BatchBody, description = "`[job, ...]` or `{\"jobs\": [job, ...]}`", content_type = "application/json"),
    responses(
        (status = 202, description = "Every job queued, attached or answered from the cache", body = BatchView),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "An invalid job; `field` is `jobs[i].<path>`", body = Problem, content_type = "application/problem+json"),
    ))]
async fn submit_batch(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<(StatusCode, Json<BatchView>)> {
    let body = body?;
    let expected = "expected a JSON array of jobs or {\"jobs\": [...]}";
    let parsed: serde_json::Value = serde_json::from_str(utf8(&body)?)
        .map_err(|e| ServiceError::Malformed(format!("{expected}: {e}")))?;
    let jobs = match parsed {
        serde_json::Value::Array(jobs) => jobs,
        serde_json::Value::Object(mut o) => match o.remove("jobs") {
            Some(serde_json::Value::Array(jobs)) => jobs,
            _ => return Err(ServiceError::Malformed(expected.into()).into()),
        },
        _ => return Err(ServiceError::Malformed(expected.into()).into()),
    };
    let jobs: Vec<String> = jobs.iter().map(serde_json::Value::to_string).collect();
    let (batch_id, submitted) = svc.submit_batch(&jobs, who(&caller)).await?;
    Ok((
        StatusCode::ACCEPTED,
        Json(BatchView {
            batch_id,
            jobs: submitted.into_iter().map(JobView::from_submitted).collect(),
        }),
    ))
}

/// A batch's jobs.
#[utoipa::path(get, path = "/v1/batches/{id}", params(("id" = String, Path)),
    responses((status = 200, description = "The batch's jobs, in submission order", body = BatchView),
        (status = 404, description = "No such batch", body = Problem, content_type = "application/problem+json")))]
async fn get_batch(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Json<BatchView>> {
    let jobs = svc.batch(&id, who(&caller)).await?;
    Ok(Json(BatchView {
        batch_id: id,
        jobs: jobs.into_iter().map(JobView::from_record).collect(),
    }))
}

/// A job: status, progress, the summary once succeeded, the error once failed.
#[utoipa::path(get, path = "/v1/jobs/{id}", params(("id" = String, Path)),
    responses((status = 200, description = "The job", body = JobView),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json")))]
async fn get_job(
    State(st): State<RestState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Response> {
    if let Some(doc) = st.docs.get(&id, &st.svc, who(&caller)) {
        return Ok(json_response(doc));
    }
    let job = st.svc.job(&id, who(&caller)).await?;
    let finished = job.status().is_terminal();
    let finished_at = job.finished_at;
    let tenant = job.tenant.clone();
    let doc = Bytes::from(
        serde_json::to_vec(&JobView::from_record(job))
            .map_err(|e| ServiceError::Internal(format!("serializing a job: {e}")))?,
    );
    if finished {
        st.docs.insert(id, (finished_at, tenant, doc.clone()));
    }
    Ok(json_response(doc))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct ListQuery {
    /// Only jobs of this status.
    status: Option<String>,
    /// Page size, 1..=1000 (default 100).
    #[param(minimum = 1, maximum = 1000)]
    limit: Option<u32>,
    /// `next_cursor` of the previous page.
    cursor: Option<String>,
}

/// Jobs, newest first.
#[utoipa::path(get, path = "/v1/jobs", params(ListQuery),
    responses((status = 200, description = "A page of jobs, newest first", body = JobPage),
        (status = 400, description = "A bad query parameter", body = Problem, content_type = "application/problem+json")))]
async fn list_jobs(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    q: Result<Query<ListQuery>, QueryRejection>,
) -> ApiResult<Json<JobPage>> {
    let Query(q) = q?;
    let status = status_filter(q.status.as_deref())?;
    let (jobs, next_cursor) = svc
        .list(who(&caller), status, q.cursor.as_deref(), q.limit)
        .await
        .map_err(list_error)?;
    Ok(Json(JobPage::of(jobs, next_cursor)))
}

/// The `status` filter of a listing: empty or absent for every status.
fn status_filter(status: Option<&str>) -> ApiResult<Option<JobStatus>> {
    match status.filter(|s| !s.is_empty()) {
        None => Ok(None),
        Some(s) => Ok(Some(
            s.parse::<JobStatus>()
                .map_err(|e| bad_query("status", e.to_string()))?,
        )),
    }
}

/// A listing's invalid parameter is a bad query, by name.
fn list_error(e: ServiceError) -> ApiError {
    match e {
        ServiceError::Invalid(inv) => bad_query(&inv.path, inv.message),
        other => other.into(),
    }
}

impl JobPage {
    fn of(jobs: Vec<JobRecord>, next_cursor: Option<String>) -> Self {
        Self {
            jobs: jobs.into_iter().map(JobView::from_record).collect(),
            next_cursor,
        }
    }
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct ListEventsQuery {
    /// Only jobs of this status.
    status: Option<String>,
    /// Page size, 1..=1000 (default 100).
    #[param(minimum = 1, maximum = 1000)]
    limit: Option<u32>,
}

/// The first page of jobs, followed: an SSE stream whose `jobs` events each carry the
/// page (`JobPage`, as `GET /v1/jobs` answers it), one at once and another whenever a job
/// on it changes status or progress (at most four a second). It lasts until the client
/// goes away or the server stops.
#[utoipa::path(get, path = "/v1/jobs/events", params(ListEventsQuery),
    responses((status = 200, description = "SSE: `jobs` events, each a JobPage", content_type = "text/event-stream", body = String),
        (status = 400, description = "A bad query parameter", body = Problem, content_type = "application/problem+json")))]
async fn list_events(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    q: Result<Query<ListEventsQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = q?;
    let status = status_filter(q.status.as_deref())?;
    // The parameters are checked before the stream starts, so a bad one is a 400.
    svc.list(who(&caller), status, None, q.limit)
        .await
        .map_err(list_error)?;
    let events = svc.list_events(who(&caller).cloned(), status, q.limit).map(
        |page| -> Result<Event, axum::Error> {
            match page {
                Ok((jobs, next)) => Event::default()
                    .event("jobs")
                    .json_data(JobPage::of(jobs, next)),
                Err(e) => Ok(Event::default().event("error").data(e.to_string())),
            }
        },
    );
    Ok(Sse::new(events)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response())
}

/// Cancel a job: a queued one at once, a running one within a second; a finished one is
/// a conflict (409).
#[utoipa::path(delete, path = "/v1/jobs/{id}", params(("id" = String, Path)),
    responses((status = 202, description = "Cancelled, or the cancel requested of a running job", body = JobView),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has finished", body = Problem, content_type = "application/problem+json")))]
async fn cancel_job(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<(StatusCode, Json<JobView>)> {
    Ok((
        StatusCode::ACCEPTED,
        Json(JobView::from_record(svc.cancel(&id, who(&caller)).await?)),
    ))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct SeriesQuery {
    /// `json` (columns), `csv` or `ndjson` (one object per sample); default from
    /// `Accept`, else `json`.
    #[param(pattern = "^(json|csv|ndjson)$")]
    format: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum SeriesFormat {
    Json,
    Csv,
    Ndjson,
}

fn series_format(q: &SeriesQuery, headers: &HeaderMap) -> ApiResult<SeriesFormat> {
    if let Some(f) = q.format.as_deref() {
        return match f {
            "json" => Ok(SeriesFormat::Json),
            "csv" => Ok(SeriesFormat::Csv),
            "ndjson" => Ok(SeriesFormat::Ndjson),
            other => Err(bad_query(
                "format",
                format!("must be json, csv or ndjson; got {other:?}"),
            )),
        };
    }
    let accept = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    Ok(if accept.contains("text/csv") {
        SeriesFormat::Csv
    } else if accept.contains("ndjson") {
        SeriesFormat::Ndjson
    } else {
        SeriesFormat::Json
    })
}

/// The series of a succeeded job as JSON, CSV or NDJSON.
#[utoipa::path(get, path = "/v1/jobs/{id}/series", params(("id" = String, Path), SeriesQuery),
    responses(
        (status = 200, description = "The series: `application/json` (columns), `text/csv` or `application/x-ndjson`",
            content((Object = "application/json"), (String = "text/csv"), (String = "application/x-ndjson"))),
        (status = 400, description = "A bad query parameter", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has not succeeded", body = Problem, content_type = "application/problem+json"),
    ))]
async fn get_series(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
    q: Result<Query<SeriesQuery>, QueryRejection>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let Query(q) = q?;
    let format = series_format(&q, &headers)?;
    let (_, result) = svc.job_result(&id, who(&caller)).await?;
    let series = svc.series(&result);
    let (content_type, body) = match format {
        SeriesFormat::Json => ("application/json", Body::from_stream(series.json())),
        SeriesFormat::Csv => ("text/csv", Body::from_stream(series.csv())),
        SeriesFormat::Ndjson => ("application/x-ndjson", Body::from_stream(series.ndjson())),
    };
    Ok(([(header::CONTENT_TYPE, content_type)], body).into_response())
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct NetQuery {
    /// The deployment angle [deg], in the job's range `[start, 90]` (the answer's
    /// `phi_range_deg`).
    phi_deg: f64,
}

/// The state of a succeeded job's cable net at one deployment angle: node positions,
/// element tensions (0 when slack) and lengths, the net's elastic energy and the truss's
/// joints and members, as the job's deployment continuation reaches them from the design
/// state. Computed for each request (a generated net is form-found again), nothing cached.
#[utoipa::path(get, path = "/v1/jobs/{id}/net", params(("id" = String, Path), NetQuery),
    responses(
        (status = 200, description = "The net at the angle", body = meshdeploy_engine::net_state::NetState),
        (status = 400, description = "`phi_deg` missing or not a number", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has not succeeded (`no-result`), or has no cable net (`conflict`)", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`phi_deg` outside the job's deployment range or not finite; `field` is `phi_deg`", body = Problem, content_type = "application/problem+json"),
    ))]
async fn get_net(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
    q: Result<Query<NetQuery>, QueryRejection>,
) -> ApiResult<Json<meshdeploy_engine::net_state::NetState>> {
    let Query(q) = q?;
    Ok(Json(svc.net_state(&id, who(&caller), q.phi_deg).await?))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct EventsQuery {
    /// Rows per `series` event (default 500).
    chunk_rows: Option<usize>,
}

/// One `series` event's data.
#[derive(Debug, Serialize, ToSchema)]
pub struct SeriesChunkView {
    /// Index of the chunk's first sample.
    pub offset: usize,
    pub rows: usize,
    /// Columns of this chunk.
    #[schema(value_type = Object)]
    pub series: Series,
}

/// Server-Sent Events: `progress` (a job) whenever status or progress changes, then
/// `series` chunks (every sample once, in order), then `done` (the job with its summary);
/// `failed` or `cancelled` (the job) instead for a job that did not succeed. Each event's
/// `id` is the number of series rows sent up to it; a client that reconnects with that
/// `Last-Event-ID` gets the rest of the series only.
#[utoipa::path(get, path = "/v1/jobs/{id}/events", params(("id" = String, Path), EventsQuery),
    responses((status = 200, description = "An event stream", content_type = "text/event-stream"),
              (status = 400, description = "A bad query parameter or Last-Event-ID", body = Problem, content_type = "application/problem+json"),
              (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json")))]
async fn job_events(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
    headers: HeaderMap,
    q: Result<Query<EventsQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = q?;
    let from_row = match headers.get("last-event-id") {
        None => 0,
        Some(v) => v
            .to_str()
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .ok_or_else(|| {
                bad_query(
                    "Last-Event-ID",
                    format!("must be the id of an event of this stream (a row count), got {v:?}"),
                )
            })?,
    };
    svc.job(&id, who(&caller)).await?;
    // Every event's id is the rows sent so far.
    let mut sent = from_row;
    let principal = who(&caller).cloned();
    let events = svc
        .events(
            id,
            principal,
            q.chunk_rows.unwrap_or(DEFAULT_CHUNK_ROWS),
            from_row,
        )
        .map(move |e| -> Result<Event, axum::Error> {
            let event = match e {
                Ok(JobEvent::Status(job)) => Event::default()
                    .event("progress")
                    .json_data(JobView::from_record(job)),
                Ok(JobEvent::Chunk { offset, series }) => {
                    sent = offset + series.len();
                    Event::default().event("series").json_data(SeriesChunkView {
                        offset,
                        rows: series.len(),
                        series,
                    })
                }
                Ok(JobEvent::Done(job)) => Event::default()
                    .event("done")
                    .json_data(JobView::from_record(job)),
                Ok(JobEvent::Ended(job)) => {
                    let name = job.status().as_str();
                    Event::default()
                        .event(name)
                        .json_data(JobView::from_record(job))
                }
                Err(e) => Ok(Event::default().event("error").data(e.to_string())),
            };
            event.map(|e| e.id(sent.to_string()))
        });
    Ok(Sse::new(events)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response())
}

/// A stored result by parameter hash: summary and series.
#[utoipa::path(get, path = "/v1/results/{hash}", params(("hash" = String, Path)),
    responses((status = 200, description = "The stored result", body = ResultView),
        (status = 404, description = "No such result", body = Problem, content_type = "application/problem+json")))]
async fn get_result(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(hash): Path<String>,
) -> ApiResult<Response> {
    let r = svc.result(&hash, who(&caller)).await?;
    // The fields of `ResultView`, the series streamed.
    let head = format!(
        "{{\"hash\":{},\"samples\":{},\"summary\":{},\"series\":",
        serde_json::Value::String(r.hash.clone()),
        r.samples,
        r.summary
    );
    let body = futures::stream::once(async move { Ok(Bytes::from(head)) })
        .chain(svc.series(&r).json())
        .chain(futures::stream::once(async {
            Ok(Bytes::from_static(b"}"))
        }));
    Ok((
        [(header::CONTENT_TYPE, "application/json")],
        Body::from_stream(body),
    )
        .into_response())
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", security(()), responses((status = 200, description = "ok")))]
async fn healthz() -> &'static str {
    "ok"
}

/// Readiness: the database answers and the server is not shutting down.
#[utoipa::path(get, path = "/readyz", security(()), responses((status = 200, description = "ready"), (status = 503, description = "not ready")))]
async fn readyz(State(svc): State<Arc<Service>>) -> Response {
    match svc.ready().await {
        Ok(()) => "ready".into_response(),
        Err(why) => (StatusCode::SERVICE_UNAVAILABLE, format!("not ready: {why}")).into_response(),
    }
}

/// Prometheus metrics.
#[utoipa::path(get, path = "/metrics", responses((status = 200, description = "text exposition format", content_type = "text/plain")))]
async fn metrics(State(svc): State<Arc<Service>>) -> ApiResult<Response> {
    let text = svc.render_metrics().await?;
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], text).into_response())
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "meshdeploy",
        description = "Deployment dynamics of mesh reflector antennas: the analysis service."
    ),
    paths(
        submit_job,
        submit_batch,
        get_batch,
        get_job,
        list_jobs,
        cancel_job,
        get_series,
        get_net,
        job_events,
        list_events,
        get_result,
        studies::submit_study,
        studies::list_studies,
        studies::get_study,
        studies::cancel_study,
        studies::get_table,
        studies::study_events,
        healthz,
        readyz,
        metrics
    ),
    components(schemas(
        JobView,
        ProgressView,
        JobPage,
        BatchView,
        ResultView,
        Problem,
        SeriesChunkView,
        JobStatus,
        studies::StudyAcceptedView,
        studies::StudyListItem,
        studies::StudyList,
        studies::StudyView,
        crate::service::study::StudyState,
        meshdeploy_engine::JobSpec,
        meshdeploy_engine::Summary,
        meshdeploy_engine::output::Evaluation
    )),
    modifiers(&BearerKeys, &SharedErrors, &ClosedJobObjects, &JobLinks),
    security(("api_key" = []))
)]
struct ApiDoc;

/// The API key scheme of `--auth required` (see [`crate::auth`]): a bearer token on every
/// path but the open ones, which declare no security of their own.
struct BearerKeys;

impl utoipa::Modify for BearerKeys {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "api_key",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "An API key of `meshdeploy keys create`, needed when the server runs \
                         with `--auth required` (401 without it, 403 without the request's \
                         scope)",
                    ))
                    .build(),
            ),
        );
    }
}

/// The OpenAPI document of this API.
pub fn openapi_doc() -> utoipa::openapi::OpenApi {
    ApiDoc::openapi()
}

async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(openapi_doc())
}
