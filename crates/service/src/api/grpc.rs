//! The gRPC front end (tonic): the `meshdeploy.v1.Meshdeploy` service of
//! `proto/meshdeploy/v1/meshdeploy.proto` over [`Service`], plus the standard
//! `grpc.health.v1` health service (tonic-health) and server reflection in both
//! `grpc.reflection.v1` and `grpc.reflection.v1alpha` (tonic-reflection), so generic
//! clients work without the proto file. Service errors become statuses in one function
//! ([`status`]) from the table of error codes ([`Code`]): an invalid job is
//! `INVALID_ARGUMENT` with the same text as the REST problem's `detail`, a full queue
//! `RESOURCE_EXHAUSTED` with `retry-after` metadata. Job statuses and phases convert to
//! their protobuf enums in one place each (`From` and `TryFrom` below).

use std::pin::Pin;
use std::sync::Arc;

use futures::{Stream, StreamExt};
use tonic::{Request, Response, Status};

use super::codes::Code;
use crate::auth::Principal;
use crate::service::events::{DEFAULT_CHUNK_ROWS, JobEvent};
use crate::service::study::{StudyEvent, StudyTable};
use crate::service::{Service, ServiceError, Submitted};
use crate::store::{JobRecord, JobStatus};
use meshdeploy_engine::Phase;
use meshdeploy_engine::output::{Column, Series};

/// The generated protobuf types and tonic service of `meshdeploy.v1`.
pub mod pb {
    #![expect(clippy::all, clippy::pedantic, reason = "generated code")]
    tonic::include_proto!("meshdeploy.v1");
}

/// The encoded file descriptor set of the proto, for reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/meshdeploy_descriptor.bin"));

use pb::meshdeploy_server::{Meshdeploy, MeshdeployServer};

/// The one function that builds a gRPC status from the table of error codes
/// ([`Code`]): the code's gRPC code with the error's text (the REST problem's `detail`),
/// and `retry-after` metadata for a full queue or an unreachable database.
pub fn status(e: ServiceError) -> Status {
    let text = e.to_string();
    let code = Code::of(&e);
    let mut status = Status::new(code.grpc(), text);
    if let Some(v) = Code::retry_after(&e).and_then(|secs| secs.to_string().parse().ok()) {
        status.metadata_mut().insert("retry-after", v);
    }
    if let ServiceError::Store(_) | ServiceError::Internal(_) = e {
        tracing::error!(error = %status.message(), code = code.slug(), "database or internal error");
    }
    status
}

/// The one conversion of job statuses to protobuf.
impl From<JobStatus> for pb::JobStatus {
    fn from(s: JobStatus) -> Self {
        match s {
            JobStatus::Queued => Self::Queued,
            JobStatus::Running => Self::Running,
            JobStatus::Succeeded => Self::Succeeded,
            JobStatus::Failed => Self::Failed,
            JobStatus::Cancelled => Self::Cancelled,
        }
    }
}

/// A protobuf job status as a status; `UNSPECIFIED` is none.
impl TryFrom<pb::JobStatus> for JobStatus {
    type Error = pb::JobStatus;
    fn try_from(s: pb::JobStatus) -> Result<Self, pb::JobStatus> {
        JobStatus::ALL
            .into_iter()
            .find(|&status| pb::JobStatus::from(status) == s)
            .ok_or(s)
    }
}

/// The one conversion of phases to protobuf.
impl From<Phase> for pb::Phase {
    fn from(p: Phase) -> Self {
        match p {
            Phase::NetCurve => Self::NetCurve,
            Phase::TimeSeries => Self::TimeSeries,
            Phase::ActualMotion => Self::ActualMotion,
        }
    }
}

/// A protobuf phase as a phase; `UNSPECIFIED` is none.
impl TryFrom<pb::Phase> for Phase {
    type Error = pb::Phase;
    fn try_from(p: pb::Phase) -> Result<Self, pb::Phase> {
        Phase::ALL
            .into_iter()
            .find(|&phase| pb::Phase::from(phase) == p)
            .ok_or(p)
    }
}

/// The name of a protobuf job status code (`"queued"`, ...), `"unknown"` for
/// `UNSPECIFIED` or a code this version does not know.
pub fn status_name(code: i32) -> &'static str {
    pb::JobStatus::try_from(code)
        .ok()
        .and_then(|s| JobStatus::try_from(s).ok())
        .map_or("unknown", JobStatus::as_str)
}

/// The name of a protobuf phase code (`"net_curve"`, ...), `None` for `UNSPECIFIED` or a
/// code this version does not know.
pub fn phase_name(code: i32) -> Option<&'static str> {
    pb::Phase::try_from(code)
        .ok()
        .and_then(|p| Phase::try_from(p).ok())
        .map(Phase::as_str)
}

/// A job record as protobuf.
pub fn job_pb(job: JobRecord) -> pb::Job {
    let phase = job.phase().map_or(pb::Phase::Unspecified, pb::Phase::from);
    pb::Job {
        status: pb::JobStatus::from(job.status()) as i32,
        progress: Some(pb::Progress {
            phase: phase as i32,
            fraction: job.progress,
        }),
        id: job.id,
        hash: job.hash,
        cached: job.cached,
        name: job.name.unwrap_or_default(),
        batch_id: job.batch_id.unwrap_or_default(),
        summary_json: job.summary.unwrap_or_default(),
        error: job.error.unwrap_or_default(),
        attempts: u32::try_from(job.attempts).unwrap_or(u32::MAX),
        created_at_ms: job.created_at,
        started_at_ms: job.started_at.unwrap_or(0),
        finished_at_ms: job.finished_at.unwrap_or(0),
        samples: job.samples.and_then(|n| u64::try_from(n).ok()).unwrap_or(0),
    }
}

fn submitted_pb(s: Submitted) -> pb::Job {
    let cached = s.cached;
    let mut job = job_pb(s.job);
    job.cached = cached;
    job
}

/// Rows `[offset, offset + len)` of a series as a protobuf chunk.
pub fn chunk_pb(offset: usize, series: &Series) -> pb::SeriesChunk {
    pb::SeriesChunk {
        offset: offset as u64,
        rows: series.len() as u64,
        columns: series
            .columns()
            .iter()
            .map(|(name, c)| pb::Column {
                name: name.clone(),
                values: Some(match c {
                    Column::F64(v) => {
                        pb::column::Values::F64(pb::DoubleValues { values: v.clone() })
                    }
                    Column::Bool(v) => {
                        pb::column::Values::Bool(pb::BoolValues { values: v.clone() })
                    }
                }),
            })
            .collect(),
    }
}

type EventStream = Pin<Box<dyn Stream<Item = Result<pb::JobEvent, Status>> + Send + 'static>>;

fn event_stream(
    svc: &Arc<Service>,
    id: String,
    who: Option<Principal>,
    chunk_rows: u32,
) -> EventStream {
    let rows = if chunk_rows == 0 {
        DEFAULT_CHUNK_ROWS
    } else {
        chunk_rows as usize
    };
    let events = svc.events(id, who, rows, 0);
    Box::pin(async_stream::stream! {
        futures::pin_mut!(events);
        while let Some(event) = events.next().await {
            use pb::job_event::Event as E;
            match event {
                Ok(JobEvent::Status(job)) => {
                    yield Ok(pb::JobEvent { event: Some(E::Status(job_pb(job))) });
                }
                Ok(JobEvent::Chunk { offset, series }) => {
                    yield Ok(pb::JobEvent { event: Some(E::Chunk(chunk_pb(offset, &series))) });
                }
                Ok(JobEvent::Done(job)) => {
                    yield Ok(pb::JobEvent { event: Some(E::Done(job_pb(job))) });
                }
                Ok(JobEvent::Ended(job)) => {
                    let why = job.error.clone().unwrap_or_default();
                    let cancelled = job.status() == JobStatus::Cancelled;
                    yield Ok(pb::JobEvent { event: Some(E::Status(job_pb(job))) });
                    yield Err(if cancelled {
                        Status::cancelled(format!("job cancelled: {why}"))
                    } else {
                        Status::aborted(format!("job failed: {why}"))
                    });
                }
                Err(e) => yield Err(status(e)),
            }
        }
    })
}

/// A study as protobuf; `cached` overrides the overview's count (a submission's answer
/// states the points whose result was stored).
pub fn study_pb(t: &StudyTable, cached: Option<usize>) -> pb::Study {
    let o = t.overview();
    let json = |v: Option<serde_json::Value>| v.map(|v| v.to_string()).unwrap_or_default();
    pb::Study {
        id: t.record.id.clone(),
        name: t.record.name.clone().unwrap_or_default(),
        state: t.record.state.clone(),
        error: t.record.error.clone().unwrap_or_default(),
        points: o.points as u64,
        done: o.done as u64,
        counts: o.counts.into_iter().map(|(k, v)| (k, v as u64)).collect(),
        cached: cached.unwrap_or(o.cached) as u64,
        ranking_json: json(o.ranking.and_then(|r| serde_json::to_value(r).ok())),
        frontier_json: json(o.frontier.and_then(|f| serde_json::to_value(f).ok())),
        created_at_ms: t.record.created_at,
        finished_at_ms: t.record.finished_at.unwrap_or(0),
    }
}

type StudyStream = Pin<Box<dyn Stream<Item = Result<pb::StudyEvent, Status>> + Send + 'static>>;

/// The caller of a call, when the server asks for keys (put there by [`AuthLayer`]).
fn caller<T>(request: &Request<T>) -> Option<Principal> {
    request.extensions().get::<Principal>().cloned()
}

/// The `meshdeploy.v1.Meshdeploy` implementation.
pub struct GrpcApi {
    svc: Arc<Service>,
}

#[tonic::async_trait]
impl Meshdeploy for GrpcApi {
    async fn submit_job(
        &self,
        request: Request<pb::SubmitJobRequest>,
    ) -> Result<Response<pb::Job>, Status> {
        let who = caller(&request);
        let job = request.into_inner().job_json;
        let s = self.svc.submit(&job, who.as_ref()).await.map_err(status)?;
        Ok(Response::new(submitted_pb(s)))
    }

    async fn submit_batch(
        &self,
        request: Request<pb::SubmitBatchRequest>,
    ) -> Result<Response<pb::SubmitBatchResponse>, Status> {
        let who = caller(&request);
        let jobs = request.into_inner().jobs_json;
        let (batch_id, submitted) = self
            .svc
            .submit_batch(&jobs, who.as_ref())
            .await
            .map_err(status)?;
        Ok(Response::new(pb::SubmitBatchResponse {
            batch_id,
            jobs: submitted.into_iter().map(submitted_pb).collect(),
        }))
    }

    async fn get_job(
        &self,
        request: Request<pb::GetJobRequest>,
    ) -> Result<Response<pb::Job>, Status> {
        let who = caller(&request);
        let job = self
            .svc
            .job(&request.into_inner().id, who.as_ref())
            .await
            .map_err(status)?;
        Ok(Response::new(job_pb(job)))
    }

    async fn list_jobs(
        &self,
        request: Request<pb::ListJobsRequest>,
    ) -> Result<Response<pb::ListJobsResponse>, Status> {
        let who = caller(&request);
        let r = request.into_inner();
        let filter = match pb::JobStatus::try_from(r.status) {
            Ok(pb::JobStatus::Unspecified) => None,
            Ok(known) => JobStatus::try_from(known).ok(),
            Err(_) => {
                return Err(status(ServiceError::Invalid(crate::service::InvalidJob {
                    path: "status".into(),
                    message: format!("unknown job status {}", r.status),
                })));
            }
        };
        let limit = (r.limit != 0).then_some(r.limit);
        let (jobs, next) = self
            .svc
            .list(who.as_ref(), filter, Some(r.cursor.as_str()), limit)
            .await
            .map_err(status)?;
        Ok(Response::new(pb::ListJobsResponse {
            jobs: jobs.into_iter().map(job_pb).collect(),
            next_cursor: next.unwrap_or_default(),
        }))
    }

    async fn cancel_job(
        &self,
        request: Request<pb::CancelJobRequest>,
    ) -> Result<Response<pb::Job>, Status> {
        let who = caller(&request);
        let job = self
            .svc
            .cancel(&request.into_inner().id, who.as_ref())
            .await
            .map_err(status)?;
        Ok(Response::new(job_pb(job)))
    }

    type StreamSeriesStream = EventStream;

    async fn stream_series(
        &self,
        request: Request<pb::StreamSeriesRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let who = caller(&request);
        let r = request.into_inner();
        self.svc.job(&r.id, who.as_ref()).await.map_err(status)?;
        Ok(Response::new(event_stream(
            &self.svc,
            r.id,
            who,
            r.chunk_rows,
        )))
    }

    type AnalyzeStream = EventStream;

    async fn analyze(
        &self,
        request: Request<pb::AnalyzeRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let who = caller(&request);
        let r = request.into_inner();
        let s = self
            .svc
            .submit(&r.job_json, who.as_ref())
            .await
            .map_err(status)?;
        Ok(Response::new(event_stream(
            &self.svc,
            s.job.id,
            who,
            r.chunk_rows,
        )))
    }

    async fn submit_study(
        &self,
        request: Request<pb::SubmitStudyRequest>,
    ) -> Result<Response<pb::Study>, Status> {
        let who = caller(&request);
        let json = request.into_inner().study_json;
        let accepted = self
            .svc
            .submit_study(&json, who.as_ref())
            .await
            .map_err(status)?;
        let table = self
            .svc
            .study(&accepted.study.id, who.as_ref())
            .await
            .map_err(status)?;
        Ok(Response::new(study_pb(&table, Some(accepted.cached))))
    }

    async fn get_study(
        &self,
        request: Request<pb::GetStudyRequest>,
    ) -> Result<Response<pb::Study>, Status> {
        let who = caller(&request);
        let id = request.into_inner().id;
        Ok(Response::new(self.study_pb(&id, who.as_ref()).await?))
    }

    async fn cancel_study(
        &self,
        request: Request<pb::CancelStudyRequest>,
    ) -> Result<Response<pb::Study>, Status> {
        let who = caller(&request);
        let id = request.into_inner().id;
        let table = self
            .svc
            .cancel_study(&id, who.as_ref())
            .await
            .map_err(status)?;
        Ok(Response::new(study_pb(&table, None)))
    }

    type StreamStudyStream = StudyStream;

    async fn stream_study(
        &self,
        request: Request<pb::StreamStudyRequest>,
    ) -> Result<Response<StudyStream>, Status> {
        let who = caller(&request);
        let r = request.into_inner();
        let spec = self
            .svc
            .study(&r.id, who.as_ref())
            .await
            .map_err(status)?
            .spec;
        let events = self.svc.study_events(r.id, who, r.after_seq.max(0));
        Ok(Response::new(Box::pin(async_stream::stream! {
            futures::pin_mut!(events);
            while let Some(event) = events.next().await {
                use pb::study_event::Event as E;
                match event {
                    Ok(StudyEvent::Row { seq, row }) => {
                        let row = pb::StudyRow {
                            seq,
                            index: row.index as u64,
                            kind: serde_json::to_value(row.kind)
                                .ok()
                                .and_then(|k| k.as_str().map(str::to_string))
                                .unwrap_or_default(),
                            status: row.status.clone(),
                            job_id: row.job_id.clone().unwrap_or_default(),
                            row_json: serde_json::to_string(&spec.row_object(&row)).unwrap_or_default(),
                        };
                        yield Ok(pb::StudyEvent { event: Some(E::Row(row)) });
                    }
                    Ok(StudyEvent::Ended(table)) => {
                        yield Ok(pb::StudyEvent { event: Some(E::Done(study_pb(&table, None))) });
                    }
                    Err(e) => yield Err(status(e)),
                }
            }
        })))
    }
}

impl GrpcApi {
    async fn study_pb(&self, id: &str, who: Option<&Principal>) -> Result<pb::Study, Status> {
        let table = self.svc.study(id, who).await.map_err(status)?;
        Ok(study_pb(&table, None))
    }
}

/// The gRPC router: meshdeploy.v1, health and reflection (v1 and v1alpha).
pub async fn routes(
    svc: Arc<Service>,
    body_limit: usize,
) -> Result<(tonic::service::Routes, tonic_health::server::HealthReporter), String> {
    let (health, health_service) = tonic_health::server::health_reporter();
    health.set_serving::<MeshdeployServer<GrpcApi>>().await;
    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| format!("gRPC reflection: {e}"))?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()
        .map_err(|e| format!("gRPC reflection: {e}"))?;
    let api = MeshdeployServer::new(GrpcApi { svc })
        .max_decoding_message_size(body_limit)
        .max_encoding_message_size(64 * 1024 * 1024);
    let routes = tonic::service::Routes::new(api)
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha);
    Ok((routes, health))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each status and phase converts to the protobuf value whose name is its own name in
    /// upper case after the enum's prefix, and back.
    #[test]
    fn statuses_and_phases_convert_to_protobuf_by_name() {
        for s in JobStatus::ALL {
            let p = pb::JobStatus::from(s);
            assert_eq!(
                p.as_str_name(),
                format!("JOB_STATUS_{}", s.as_str().to_uppercase())
            );
            assert_eq!(JobStatus::try_from(p), Ok(s));
            assert_eq!(status_name(p as i32), s.as_str());
        }
        for phase in Phase::ALL {
            let p = pb::Phase::from(phase);
            assert_eq!(
                p.as_str_name(),
                format!("PHASE_{}", phase.as_str().to_uppercase())
            );
            assert_eq!(Phase::try_from(p), Ok(phase));
            assert_eq!(phase_name(p as i32), Some(phase.as_str()));
        }
        assert_eq!(status_name(pb::JobStatus::Unspecified as i32), "unknown");
        assert_eq!(status_name(99), "unknown");
        assert_eq!(phase_name(pb::Phase::Unspecified as i32), None);
    }
}

/// The gRPC side of [`crate::auth`]: a layer that checks each call's `authorization`
/// metadata against the scope its method needs, and answers `UNAUTHENTICATED` or
/// `PERMISSION_DENIED` without calling the method.
#[derive(Clone)]
pub struct AuthLayer(pub Arc<crate::auth::Authenticator>);

impl<S> tower::Layer<S> for AuthLayer {
    type Service = Authenticated<S>;
    fn layer(&self, inner: S) -> Self::Service {
        Authenticated {
            inner,
            auth: Arc::clone(&self.0),
        }
    }
}

/// A gRPC service behind [`AuthLayer`].
#[derive(Clone)]
pub struct Authenticated<S> {
    inner: S,
    auth: Arc<crate::auth::Authenticator>,
}

impl<S, B> tower::Service<axum::http::Request<B>> for Authenticated<S>
where
    S: tower::Service<axum::http::Request<B>, Response = axum::http::Response<tonic::body::Body>>
        + Clone
        + Send
        + 'static,
    S::Future: Send + 'static,
    B: Send + 'static,
{
    type Response = axum::http::Response<tonic::body::Body>;
    type Error = S::Error;
    type Future =
        Pin<Box<dyn std::future::Future<Output = Result<Self::Response, S::Error>> + Send>>;

    fn poll_ready(
        &mut self,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: axum::http::Request<B>) -> Self::Future {
        // The clone that was made ready serves this call; a fresh one waits for the next.
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let auth = Arc::clone(&self.auth);
        Box::pin(async move {
            let mut request = request;
            if let Some(scope) = crate::auth::grpc_scope(request.uri().path()) {
                let header = request
                    .headers()
                    .get("authorization")
                    .and_then(|v| v.to_str().ok());
                match auth.check(header, scope).await {
                    Ok(Some(principal)) => {
                        request.extensions_mut().insert(principal);
                    }
                    Ok(None) => {}
                    Err(e) => return Ok(status(e).into_http()),
                }
            }
            inner.call(request).await
        })
    }
}
