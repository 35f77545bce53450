//! gRPC API against a real server with the test engine: streams deliver every sample once
//! and in order, errors carry the same text as REST, garbage protobuf is refused while the
//! server keeps serving, and health and reflection (v1, v1alpha) answer generic clients.

mod service_common;

use bytes::{Buf, BufMut};
use meshdeploy::api::grpc::pb;
use meshdeploy::api::grpc::pb::meshdeploy_client::MeshdeployClient;
use prost::Message;
use service_common::*;
use tonic::Code;
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::transport::Channel;

async fn client(s: &TestServer) -> MeshdeployClient<Channel> {
    MeshdeployClient::connect(s.grpc.clone()).await.unwrap()
}

/// Collects a stream: (statuses seen, rows of t, rows of x, rows of even, final job).
/// `running` is told when the stream delivers its first `Running` status.
async fn collect(
    mut stream: tonic::Streaming<pb::JobEvent>,
    mut running: Option<tokio::sync::oneshot::Sender<()>>,
) -> (
    Vec<i32>,
    Vec<f64>,
    Vec<f64>,
    Vec<bool>,
    Option<pb::Job>,
    Option<tonic::Status>,
) {
    let (mut statuses, mut t, mut x, mut even, mut done) = (vec![], vec![], vec![], vec![], None);
    loop {
        match stream.message().await {
            Ok(Some(ev)) => match ev.event.unwrap() {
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
            Ok(None) => return (statuses, t, x, even, done, None),
            Err(s) => return (statuses, t, x, even, done, Some(s)),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn analyze_and_stream_series_deliver_every_sample_once_in_order() {
    let s = start_test_server(|_| {}).await;
    let mut c = client(&s).await;
    let n = 2345;
    // Analyze: submit and stream in one call; the gate holds the job so progress shows.
    let stream = c
        .analyze(pb::AnalyzeRequest {
            job_json: job("gate", n, 0.5),
            chunk_rows: 300,
        })
        .await
        .unwrap()
        .into_inner();
    let (seen_running, running) = tokio::sync::oneshot::channel();
    let reader = tokio::spawn(collect(stream, Some(seen_running)));
    let id = loop {
        let page = c
            .list_jobs(pb::ListJobsRequest {
                status: pb::JobStatus::Running as i32,
                limit: 10,
                cursor: String::new(),
            })
            .await
            .unwrap()
            .into_inner();
        if let Some(j) = page.jobs.first() {
            break j.id.clone();
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    };
    // The stream reports the job's state when it is polled, not every transition: the gate
    // stays shut until the stream has shown the job running. (Opening it as soon as the job
    // list showed it running let a loaded machine's stream first look after the job had
    // finished, with no Running status in it.)
    tokio::time::timeout(std::time::Duration::from_secs(60), running)
        .await
        .expect("the stream showed the job running within 60 s")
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
    let stream = c
        .stream_series(pb::StreamSeriesRequest {
            id: id.clone(),
            chunk_rows: 0,
        })
        .await
        .unwrap()
        .into_inner();
    let (_, t2, x2, _, done2, error) = collect(stream, None).await;
    assert!(error.is_none());
    assert_eq!(t2, t);
    assert_eq!(x2, x);
    assert_eq!(done2.unwrap().hash, done.hash);

    // A second identical submission is a cache hit, over gRPC too.
    let again = c
        .submit_job(pb::SubmitJobRequest {
            job_json: job("gate", n, 0.5),
        })
        .await
        .unwrap()
        .into_inner();
    assert!(again.cached);
    assert_eq!(again.status, pb::JobStatus::Succeeded as i32);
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
    let mut c = client(&s).await;
    let bad = serde_json::json!({"mode": "quick", "samples": 0}).to_string();
    let status = c
        .submit_job(pb::SubmitJobRequest {
            job_json: bad.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    let (_, problem) = s.post("/v1/jobs", bad).await;
    assert_eq!(status.message(), problem["detail"].as_str().unwrap());
    assert_eq!(status.message(), "samples: must be in 1..=1000000, got 0");

    let status = c
        .submit_batch(pb::SubmitBatchRequest {
            jobs_json: vec![job("quick", 1, 1.0), "{".into()],
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(
        status.message().starts_with("malformed JSON: jobs[1]: "),
        "{}",
        status.message()
    );

    let status = c
        .get_job(pb::GetJobRequest { id: "nope".into() })
        .await
        .unwrap_err();
    assert_eq!(
        (status.code(), status.message()),
        (Code::NotFound, "job nope not found")
    );
    let status = c
        .stream_series(pb::StreamSeriesRequest {
            id: "nope".into(),
            chunk_rows: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::NotFound);

    // Queue full: one spinning job fills the limit of 1.
    let spin = c
        .submit_job(pb::SubmitJobRequest {
            job_json: job("spin", 1, 1.0),
        })
        .await
        .unwrap()
        .into_inner();
    let status = c
        .submit_job(pb::SubmitJobRequest {
            job_json: job("quick", 2, 1.0),
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::ResourceExhausted);
    assert_eq!(status.metadata().get("retry-after").unwrap(), "5");

    // Cancel over gRPC; the stream of a cancelled job ends with CANCELLED.
    s.wait_status(&spin.id, "running").await;
    let cancelled = c
        .cancel_job(pb::CancelJobRequest {
            id: spin.id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(cancelled.id, spin.id);
    let stream = c
        .stream_series(pb::StreamSeriesRequest {
            id: spin.id.clone(),
            chunk_rows: 0,
        })
        .await
        .unwrap()
        .into_inner();
    let (statuses, t, _, _, done, error) = collect(stream, None).await;
    assert!(t.is_empty() && done.is_none());
    assert_eq!(*statuses.last().unwrap(), pb::JobStatus::Cancelled as i32);
    assert_eq!(error.unwrap().code(), Code::Cancelled);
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
    let mut typed = MeshdeployClient::new(channel.clone());
    let big = typed
        .submit_job(pb::SubmitJobRequest {
            job_json: " ".repeat(70 * 1024),
        })
        .await
        .unwrap_err();
    assert_eq!(big.code(), Code::OutOfRange, "{big:?}");
    // A batch: one id each, in order, and a batch id to follow them.
    let batch = typed
        .submit_batch(pb::SubmitBatchRequest {
            jobs_json: vec![job("quick", 2, 1.0), job("quick", 3, 1.0)],
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(batch.jobs.len(), 2);
    assert!(batch.jobs.iter().all(|j| j.batch_id == batch.batch_id));
    for (j, n) in batch.jobs.iter().zip([2, 3]) {
        assert_eq!(s.wait_status(&j.id, "succeeded").await["samples"], n);
    }
    let (_, b) = s.get(&format!("/v1/batches/{}", batch.batch_id)).await;
    assert_eq!(b["jobs"][1]["id"].as_str(), Some(batch.jobs[1].id.as_str()));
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
    assert_eq!(s.wait_status(&job.id, "succeeded").await["samples"], 6);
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
                        "Analyze"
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
