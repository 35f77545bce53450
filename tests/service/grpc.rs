//! gRPC API against a real server with the test engine: streams deliver every sample once
//! and in order, errors carry the same text as REST, garbage protobuf is refused while the
//! server keeps serving, and health and reflection (v1, v1alpha) answer generic clients.

use crate::common::limits::WAIT_LIMIT;
use crate::common::*;
use bytes::{Buf, BufMut};
use meshdeploy::api::grpc::pb;
use meshdeploy::client::{ClientError, GrpcClient, GrpcEvents, SeriesBuilder};
use meshdeploy::store::JobStatus;
use prost::Message;
use tonic::Code;
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::transport::Channel;

/// Collects a stream: (statuses seen, rows of t, rows of x, rows of even, final job).
/// `running` is told when the stream delivers its first `Running` status.
async fn collect(
    mut stream: GrpcEvents,
    mut running: Option<tokio::sync::oneshot::Sender<()>>,
) -> (
    Vec<i32>,
    Vec<f64>,
    Vec<f64>,
    Vec<bool>,
    Option<pb::Job>,
    Option<ClientError>,
) {
    let (mut statuses, mut t, mut x, mut even, mut done) = (vec![], vec![], vec![], vec![], None);
    let mut series = SeriesBuilder::default();
    loop {
        match stream.next().await {
            Ok(Some(event)) => match event {
                pb::job_event::Event::Status(j) => {
                    if j.status == pb::JobStatus::Running as i32
                        && let Some(tx) = running.take()
                    {
                        let _ = tx.send(());
                    }
                    statuses.push(j.status)
                }
                pb::job_event::Event::Chunk(c) => {
                    assert_eq!(c.offset as usize, t.len(), "contiguous chunks");
                    assert_eq!(c.columns.len(), 3);
                    series.append(c.clone()).unwrap();
                    for col in c.columns {
                        match (col.name.as_str(), col.values.unwrap()) {
                            ("t", pb::column::Values::F64(v)) => t.extend(v.values),
                            ("x", pb::column::Values::F64(v)) => x.extend(v.values),
                            ("even", pb::column::Values::Bool(v)) => even.extend(v.values),
                            (name, _) => panic!("unexpected column {name}"),
                        }
                    }
                }
                pb::job_event::Event::Done(j) => done = Some(j),
            },
            end => {
                // The client's assembly of the chunks agrees with the columns read here.
                let series = series.finish();
                assert_eq!(series.len(), t.len());
                if !t.is_empty() {
                    assert_eq!(series.f64("t").unwrap(), t);
                    assert_eq!(series.f64("x").unwrap(), x);
                }
                let error = end.err();
                return (statuses, t, x, even, done, error);
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn analyze_and_stream_series_deliver_every_sample_once_in_order() {
    let s = start_test_server(|_| {}).await;
    let c = s.grpc_client().await;
    let n = 2345;
    // Analyze: submit and stream in one call; the gate holds the job so progress shows.
    let stream = c.analyze(&job("gate", n, 0.5), 300).await.unwrap();
    let (seen_running, running) = tokio::sync::oneshot::channel();
    let reader = tokio::spawn(collect(stream, Some(seen_running)));
    let id = loop {
        let page = c
            .list(pb::ListJobsRequest {
                status: pb::JobStatus::Running as i32,
                limit: 10,
                cursor: String::new(),
            })
            .await
            .unwrap();
        if let Some(j) = page.jobs.first() {
            break j.id.clone();
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    };
    // The stream reports the job's state when it is polled, not every transition: the gate
    // stays shut until the stream has shown the job running, so that the stream cannot
    // first look after the job has finished.
    tokio::time::timeout(WAIT_LIMIT, running)
        .await
        .expect("the stream showed the job running within the wait limit")
        .expect("the reader is alive");
    s.engine.open_gate();
    let (statuses, t, x, even, done, error) = reader.await.unwrap();
    assert!(error.is_none(), "{error:?}");
    assert!(statuses.contains(&(pb::JobStatus::Running as i32)));
    let expected = expected_series(n, 0.5);
    assert_eq!(t, expected.f64("t").unwrap());
    assert_eq!(x, expected.f64("x").unwrap());
    assert_eq!(even.len(), n);
    assert!(even.iter().enumerate().all(|(k, e)| *e == (k % 2 == 0)));
    let done = done.unwrap();
    assert_eq!(done.id, id);
    assert_eq!(done.status, pb::JobStatus::Succeeded as i32);
    assert_eq!(done.samples, n as u64);
    let summary: serde_json::Value = serde_json::from_str(&done.summary_json).unwrap();
    assert_eq!(summary["samples"], n);

    // StreamSeries of the finished job: the same rows; the default chunk is 500 rows.
    let stream = c.stream_series(&id, 0).await.unwrap();
    let (_, t2, x2, _, done2, error) = collect(stream, None).await;
    assert!(error.is_none());
    assert_eq!(t2, t);
    assert_eq!(x2, x);
    assert_eq!(done2.unwrap().hash, done.hash);

    // A second identical submission is a cache hit, over gRPC too.
    let again = c.submit(&job("gate", n, 0.5)).await.unwrap();
    assert!(again.cached);
    assert_eq!(again.status, pb::JobStatus::Succeeded as i32);
    assert_eq!(c.job(&again.id).await.unwrap().hash, done.hash);
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_cache_hits_total").await, 1.0);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn errors_map_to_codes_with_the_rest_text() {
    let s = start_test_server(|c| {
        c.service.workers = 1;
        c.service.queue_limit = 1;
    })
    .await;
    let c = s.grpc_client().await;
    let bad = serde_json::json!({"mode": "quick", "samples": 0}).to_string();
    let status = c.submit(&bad).await.unwrap_err();
    assert_eq!(status.grpc_code(), Some(Code::InvalidArgument));
    let problem = s.rest.submit(&bad).await.unwrap_err();
    assert_eq!(status.detail(), problem.detail());
    assert_eq!(
        status.detail(),
        Some("samples: must be in 1..=1000000, got 0")
    );

    let status = c
        .submit_batch(vec![job("quick", 1, 1.0), "{".into()])
        .await
        .unwrap_err();
    assert_eq!(status.grpc_code(), Some(Code::InvalidArgument));
    let message = status.detail().unwrap();
    assert!(
        message.starts_with("malformed JSON: jobs[1]: "),
        "{message}"
    );

    let status = c.job("nope").await.unwrap_err();
    assert_eq!(
        (status.grpc_code(), status.detail()),
        (Some(Code::NotFound), Some("job nope not found"))
    );
    let status = c.stream_series("nope", 0).await.err().unwrap();
    assert_eq!(status.grpc_code(), Some(Code::NotFound));

    // Queue full: one spinning job fills the limit of 1.
    let spin = c.submit(&job("spin", 1, 1.0)).await.unwrap();
    let status = c.submit(&job("quick", 2, 1.0)).await.unwrap_err();
    match status {
        ClientError::Grpc {
            code, retry_after, ..
        } => assert_eq!((code, retry_after), (Code::ResourceExhausted, Some(5))),
        other => panic!("{other:?}"),
    }

    // Cancel over gRPC; the stream of a cancelled job ends with CANCELLED.
    s.wait_status(&spin.id, JobStatus::Running).await;
    let cancelled = c.cancel(&spin.id).await.unwrap();
    assert_eq!(cancelled.id, spin.id);
    let stream = c.stream_series(&spin.id, 0).await.unwrap();
    let (statuses, t, _, _, done, error) = collect(stream, None).await;
    assert!(t.is_empty() && done.is_none());
    assert_eq!(*statuses.last().unwrap(), pb::JobStatus::Cancelled as i32);
    assert_eq!(error.unwrap().grpc_code(), Some(Code::Cancelled));
    // A finished job cannot be cancelled again.
    s.wait_status(&spin.id, JobStatus::Cancelled).await;
    let again = c.cancel(&spin.id).await.unwrap_err();
    assert_eq!(
        again.grpc_code(),
        Some(Code::FailedPrecondition),
        "{again:?}"
    );
    s.stop().await;
}

/// Sends raw bytes as the request message, decodes the answer as a `Job`.
#[derive(Clone, Default)]
struct RawCodec;
struct RawEncoder;
struct JobDecoder;

impl Encoder for RawEncoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(&mut self, item: Vec<u8>, dst: &mut EncodeBuf<'_>) -> Result<(), tonic::Status> {
        dst.put_slice(&item);
        Ok(())
    }
}

impl Decoder for JobDecoder {
    type Item = pb::Job;
    type Error = tonic::Status;
    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<pb::Job>, tonic::Status> {
        let bytes = src.copy_to_bytes(src.remaining());
        pb::Job::decode(bytes)
            .map(Some)
            .map_err(|e| tonic::Status::internal(e.to_string()))
    }
}

impl Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = pb::Job;
    type Encoder = RawEncoder;
    type Decoder = JobDecoder;
    fn encoder(&mut self) -> RawEncoder {
        RawEncoder
    }
    fn decoder(&mut self) -> JobDecoder {
        JobDecoder
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_protobuf_is_refused_and_the_server_keeps_serving() {
    let s = start_test_server(|_| {}).await;
    let channel = Channel::from_shared(s.grpc.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let path =
        tonic::codegen::http::uri::PathAndQuery::from_static("/meshdeploy.v1.Meshdeploy/SubmitJob");
    for garbage in [
        vec![0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        vec![0x0a, 0x02, 0xff, 0xfe],
        vec![0x0a, 0x7f, b'{'],
    ] {
        let mut grpc = tonic::client::Grpc::new(channel.clone());
        grpc.ready().await.unwrap();
        let status = grpc
            .unary(tonic::Request::new(garbage.clone()), path.clone(), RawCodec)
            .await
            .unwrap_err();
        // tonic maps protobuf decode failures to INTERNAL (per the gRPC status code guide).
        assert_eq!(status.code(), Code::Internal, "{garbage:?}: {status:?}");
        assert!(
            status
                .message()
                .contains("failed to decode Protobuf message"),
            "{}",
            status.message()
        );
    }
    // A well-formed message with a JSON job that is garbage is INVALID_ARGUMENT.
    let mut grpc = tonic::client::Grpc::new(channel.clone());
    grpc.ready().await.unwrap();
    let msg = pb::SubmitJobRequest {
        job_json: "\u{1}\u{2}garbage".into(),
    }
    .encode_to_vec();
    let status = grpc
        .unary(tonic::Request::new(msg), path.clone(), RawCodec)
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    // A message over the server's limit (64 KiB in the tests) is refused.
    let typed = GrpcClient::new(channel.clone());
    let big = typed.submit(&" ".repeat(70 * 1024)).await.unwrap_err();
    assert_eq!(big.grpc_code(), Some(Code::OutOfRange), "{big:?}");
    // A batch: one id each, in order, and a batch id to follow them.
    let batch = typed
        .submit_batch(vec![job("quick", 2, 1.0), job("quick", 3, 1.0)])
        .await
        .unwrap();
    assert_eq!(batch.jobs.len(), 2);
    assert!(batch.jobs.iter().all(|j| j.batch_id == batch.batch_id));
    for (j, n) in batch.jobs.iter().zip([2, 3]) {
        assert_eq!(
            s.wait_status(&j.id, JobStatus::Succeeded).await.samples,
            Some(n)
        );
    }
    let b = s.rest.batch(&batch.batch_id).await.unwrap();
    assert_eq!(b.jobs[1].id, batch.jobs[1].id);
    // The same channel still serves a good request.
    let mut grpc = tonic::client::Grpc::new(channel);
    grpc.ready().await.unwrap();
    let msg = pb::SubmitJobRequest {
        job_json: job("quick", 6, 1.0),
    }
    .encode_to_vec();
    let job = grpc
        .unary(tonic::Request::new(msg), path, RawCodec)
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        s.wait_status(&job.id, JobStatus::Succeeded).await.samples,
        Some(6)
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_reflection_v1_and_v1alpha() {
    use tonic_health::pb::health_client::HealthClient;
    use tonic_health::pb::{HealthCheckRequest, health_check_response::ServingStatus};
    let s = start_test_server(|_| {}).await;
    let channel = Channel::from_shared(s.grpc.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = HealthClient::new(channel.clone());
    for service in ["", "meshdeploy.v1.Meshdeploy"] {
        let r = health
            .check(HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.status, ServingStatus::Serving as i32, "{service:?}");
    }

    {
        use tonic_reflection::pb::v1::ServerReflectionRequest;
        use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
        let mut refl = ServerReflectionClient::new(channel.clone());
        let reqs = vec![
            ServerReflectionRequest {
                host: String::new(),
                message_request: Some(MessageRequest::ListServices(String::new())),
            },
            ServerReflectionRequest {
                host: String::new(),
                message_request: Some(MessageRequest::FileContainingSymbol(
                    "meshdeploy.v1.Meshdeploy".into(),
                )),
            },
        ];
        let mut answers = refl
            .server_reflection_info(futures::stream::iter(reqs))
            .await
            .unwrap()
            .into_inner();
        match answers
            .message()
            .await
            .unwrap()
            .unwrap()
            .message_response
            .unwrap()
        {
            MessageResponse::ListServicesResponse(l) => {
                let names: Vec<String> = l.service.into_iter().map(|s| s.name).collect();
                for want in [
                    "meshdeploy.v1.Meshdeploy",
                    "grpc.health.v1.Health",
                    "grpc.reflection.v1.ServerReflection",
                ] {
                    assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
                }
            }
            other => panic!("{other:?}"),
        }
        match answers
            .message()
            .await
            .unwrap()
            .unwrap()
            .message_response
            .unwrap()
        {
            MessageResponse::FileDescriptorResponse(f) => {
                let file =
                    prost_types::FileDescriptorProto::decode(f.file_descriptor_proto[0].as_slice())
                        .unwrap();
                assert_eq!(file.package(), "meshdeploy.v1");
                let methods: Vec<&str> = file.service[0].method.iter().map(|m| m.name()).collect();
                assert_eq!(
                    methods,
                    [
                        "SubmitJob",
                        "SubmitBatch",
                        "GetJob",
                        "ListJobs",
                        "CancelJob",
                        "StreamSeries",
                        "Analyze",
                        "SubmitStudy",
                        "GetStudy",
                        "StreamStudy",
                        "CancelStudy"
                    ]
                );
            }
            other => panic!("{other:?}"),
        }
    }
    {
        use tonic_reflection::pb::v1alpha::ServerReflectionRequest;
        use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse;
        let mut refl = ServerReflectionClient::new(channel);
        let reqs = vec![ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        }];
        let mut answers = refl
            .server_reflection_info(futures::stream::iter(reqs))
            .await
            .unwrap()
            .into_inner();
        match answers
            .message()
            .await
            .unwrap()
            .unwrap()
            .message_response
            .unwrap()
        {
            MessageResponse::ListServicesResponse(l) => {
                assert!(
                    l.service
                        .iter()
                        .any(|s| s.name == "meshdeploy.v1.Meshdeploy")
                );
            }
            other => panic!("{other:?}"),
        }
    }
    s.stop().await;
}
