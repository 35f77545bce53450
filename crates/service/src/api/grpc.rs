//! The gRPC front end (tonic): the `meshdeploy.v1.Meshdeploy` service of
//! `proto/meshdeploy/v1/meshdeploy.proto` over [`Service`], plus the standard
//! `grpc.health.v1` health service (tonic-health) and server reflection in both
//! `grpc.reflection.v1` and `grpc.reflection.v1alpha` (tonic-reflection), so generic
//! clients work without the proto file. Service errors map to status codes in one
//! function ([`status`]): an invalid job is `INVALID_ARGUMENT` with the same text as the
//! REST problem's `detail`, a full queue `RESOURCE_EXHAUSTED` with `retry-after` metadata.

use std::pin::Pin;
use std::sync::Arc;

use futures::{Stream, StreamExt};
use tonic::{Request, Response, Status};

use crate::service::events::{DEFAULT_CHUNK_ROWS, JobEvent};
use crate::service::{Service, ServiceError, Submitted};
use crate::store::{JobRecord, JobStatus};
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

/// The one mapping of service errors to gRPC.
pub fn status(e: ServiceError) -> Status {
    let text = e.to_string();
    match e {
        ServiceError::Malformed(_) | ServiceError::Invalid(_) => Status::invalid_argument(text),
        ServiceError::QueueFull {
            retry_after_secs, ..
        } => {
            let mut s = Status::resource_exhausted(text);
            if let Ok(v) = retry_after_secs.to_string().parse() {
                s.metadata_mut().insert("retry-after", v);
            }
            s
        }
        ServiceError::NotFound(_) => Status::not_found(text),
        ServiceError::NoResult(_) => Status::failed_precondition(text),
        ServiceError::ShuttingDown => Status::unavailable(text),
        ServiceError::Store(_) | ServiceError::Internal(_) => {
            tracing::error!(error = %text, "internal error");
            Status::internal(text)
        }
    }
}

fn status_pb(s: JobStatus) -> pb::JobStatus {
    match s {
        JobStatus::Queued => pb::JobStatus::Queued,
        JobStatus::Running => pb::JobStatus::Running,
        JobStatus::Succeeded => pb::JobStatus::Succeeded,
        JobStatus::Failed => pb::JobStatus::Failed,
        JobStatus::Cancelled => pb::JobStatus::Cancelled,
    }
}

fn phase_pb(p: Option<&str>) -> pb::Phase {
    match p {
        Some("net_curve") => pb::Phase::NetCurve,
        Some("time_series") => pb::Phase::TimeSeries,
        Some("actual_motion") => pb::Phase::ActualMotion,
        _ => pb::Phase::Unspecified,
    }
}

/// A job record as protobuf.
pub fn job_pb(job: JobRecord) -> pb::Job {
    pb::Job {
        status: status_pb(job.status()) as i32,
        progress: Some(pb::Progress {
            phase: phase_pb(job.phase.as_deref()) as i32,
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

fn event_stream(svc: &Arc<Service>, id: String, chunk_rows: u32) -> EventStream {
    let rows = if chunk_rows == 0 {
        DEFAULT_CHUNK_ROWS
    } else {
        chunk_rows as usize
    };
    let events = svc.events(id, rows);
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
        let job = request.into_inner().job_json;
        let s = self.svc.submit(&job).await.map_err(status)?;
        Ok(Response::new(submitted_pb(s)))
    }

    async fn submit_batch(
        &self,
        request: Request<pb::SubmitBatchRequest>,
    ) -> Result<Response<pb::SubmitBatchResponse>, Status> {
        let jobs = request.into_inner().jobs_json;
        let (batch_id, submitted) = self.svc.submit_batch(&jobs).await.map_err(status)?;
        Ok(Response::new(pb::SubmitBatchResponse {
            batch_id,
            jobs: submitted.into_iter().map(submitted_pb).collect(),
        }))
    }

    async fn get_job(
        &self,
        request: Request<pb::GetJobRequest>,
    ) -> Result<Response<pb::Job>, Status> {
        let job = self
            .svc
            .job(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(job_pb(job)))
    }

    async fn list_jobs(
        &self,
        request: Request<pb::ListJobsRequest>,
    ) -> Result<Response<pb::ListJobsResponse>, Status> {
        let r = request.into_inner();
        let filter = match pb::JobStatus::try_from(r.status) {
            Ok(pb::JobStatus::Unspecified) => None,
            Ok(pb::JobStatus::Queued) => Some(JobStatus::Queued),
            Ok(pb::JobStatus::Running) => Some(JobStatus::Running),
            Ok(pb::JobStatus::Succeeded) => Some(JobStatus::Succeeded),
            Ok(pb::JobStatus::Failed) => Some(JobStatus::Failed),
            Ok(pb::JobStatus::Cancelled) => Some(JobStatus::Cancelled),
            Err(_) => {
                return Err(Status::invalid_argument(format!(
                    "status: unknown job status {}",
                    r.status
                )));
            }
        };
        let limit = (r.limit != 0).then_some(r.limit);
        let (jobs, next) = self
            .svc
            .list(filter, Some(r.cursor.as_str()), limit)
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
        let job = self
            .svc
            .cancel(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(job_pb(job)))
    }

    type StreamSeriesStream = EventStream;

    async fn stream_series(
        &self,
        request: Request<pb::StreamSeriesRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let r = request.into_inner();
        self.svc.job(&r.id).await.map_err(status)?;
        Ok(Response::new(event_stream(&self.svc, r.id, r.chunk_rows)))
    }

    type AnalyzeStream = EventStream;

    async fn analyze(
        &self,
        request: Request<pb::AnalyzeRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let r = request.into_inner();
        let s = self.svc.submit(&r.job_json).await.map_err(status)?;
        Ok(Response::new(event_stream(
            &self.svc,
            s.job.id,
            r.chunk_rows,
        )))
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
