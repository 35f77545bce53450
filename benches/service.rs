//! Service latencies over loopback, against a real server (in-process, HTTP on an ephemeral
//! port, a temporary SQLite database, the real engine):
//!
//! - `submit_to_done_cold/paper_18_bay`: `POST /v1/jobs` of the paper's 18-bay example
//!   (1001 samples, Eq. 33 energy curve; no generated net yet) with parameters never seen
//!   before (the hinge damping is nudged by 1e-9 relative per iteration, so every job is
//!   computed, never a cache hit), then its SSE stream read to the `done` event.
//! - `get_job_summary`: one `GET /v1/jobs/{id}` of a finished job (summary included).
//!
//! Throughput with 100 concurrent clients is measured by `benches/load.sh` (wrk), the
//! latency at a fixed rate of 10,000 requests/s by `benches/rest_load.rs`.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use criterion::{Criterion, criterion_group, criterion_main};
use meshdeploy::api::server::{ServerConfig, start};
use meshdeploy::service::ServiceConfig;
use meshdeploy::service::physics::PhysicsEngine;
use serde_json::Value;

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let dir = tempfile::tempdir().expect("temporary directory");
    let server = rt
        .block_on(start(
            ServerConfig {
                http: "127.0.0.1:0".parse().expect("address"),
                grpc: "127.0.0.1:0".parse().expect("address"),
                database: format!("sqlite:{}", dir.path().join("bench.db").display()),
                body_limit: 8 << 20,
                service: ServiceConfig::default(),
            },
            Arc::new(PhysicsEngine),
        ))
        .expect("server");
    let base = server.http_url();
    let client = reqwest::Client::new();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-18-bay.json");
    let paper: Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("example")).expect("json");
    let n = AtomicU64::new(0);

    let submit_and_wait = |job: String| {
        let (client, base) = (client.clone(), base.clone());
        async move {
            let res = client
                .post(format!("{base}/v1/jobs"))
                .body(job)
                .send()
                .await
                .expect("submit");
            let v: Value = res.json().await.expect("answer");
            assert_eq!(v["cached"], false, "a cold job");
            let id = v["id"].as_str().expect("id").to_string();
            let body = client
                .get(format!("{base}/v1/jobs/{id}/events"))
                .send()
                .await
                .expect("events")
                .text()
                .await
                .expect("stream");
            assert!(body.contains("event: done"), "{body}");
            id
        }
    };

    let mut g = c.benchmark_group("submit_to_done_cold");
    g.sample_size(30);
    g.bench_function("paper_18_bay", |b| {
        b.iter(|| {
            let k = n.fetch_add(1, Ordering::Relaxed) as f64;
            let mut job = paper.clone();
            job["damping"]["hinge"] = Value::from(1.0 + 1e-9 * (k + 1.0));
            rt.block_on(submit_and_wait(job.to_string()))
        })
    });
    g.finish();

    let id = rt.block_on(submit_and_wait(paper.to_string()));
    c.bench_function("get_job_summary", |b| {
        b.iter(|| {
            rt.block_on(async {
                let v: Value = client
                    .get(format!("{base}/v1/jobs/{id}"))
                    .send()
                    .await
                    .expect("get")
                    .json()
                    .await
                    .expect("json");
                assert_eq!(v["status"], "succeeded");
            })
        })
    });
    rt.block_on(server.shutdown());
}

criterion_group!(benches, bench);
criterion_main!(benches);
