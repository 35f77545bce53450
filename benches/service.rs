//! Service latencies over loopback, against a real server (in-process, HTTP on an ephemeral
//! port, a temporary SQLite database, the real engine):
//!
//! - `submit_to_done_cold/paper_18_bay`: `POST /v1/jobs` of the paper's 18-bay example
//!   (1001 samples, Eq. 33 energy curve; no generated net yet) with parameters never seen
//!   before (the hinge damping is nudged by 1e-9 relative per iteration, so every job is
//!   computed, never a cache hit), then its SSE stream read to the `done` event.
//! - `get_job_summary`: one `GET /v1/jobs/{id}` of a finished job (summary included).
//! - `stored_series/encode_1e6`: the paper example's series at 10^6 samples (14 columns)
//!   cut into blocks and compressed as the store keeps it (the bench prints the stored
//!   bytes against the 8 bytes per number of the raw series);
//!   `stored_series/{json,csv}_1e6`: that series read back over REST, the whole body.
//!
//! Throughput with 100 concurrent clients is measured by `benches/load.sh` (wrk), the
//! latency at a fixed rate of 10,000 requests/s by `benches/rest_load.rs`.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use criterion::{Criterion, criterion_group, criterion_main};
use meshdeploy::api::server::{ServerConfig, start};
use meshdeploy::client::{Event, RestClient, SeriesFormat};
use meshdeploy::service::ServiceConfig;
use meshdeploy::service::physics::PhysicsEngine;
use meshdeploy::store::{EncodedSeries, JobStatus};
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
                auth: meshdeploy::auth::AuthMode::Off,
                quotas: meshdeploy::auth::Quotas::DEFAULT,
                tls: None,
            },
            Arc::new(PhysicsEngine::default()),
        ))
        .expect("server");
    let client = RestClient::new(&server.http_url()).expect("the server's address is a URL");
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-18-bay.json");
    let paper: Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("example")).expect("json");
    let n = AtomicU64::new(0);

    let submit_and_wait = |job: String| {
        let client = client.clone();
        async move {
            let submitted = client.submit(&job).await.expect("submit");
            assert!(!submitted.cached, "a cold job");
            let mut events = client.events(&submitted.id, None).await.expect("events");
            let mut done = false;
            while let Some(event) = events.next().await {
                done |= matches!(event.expect("an event"), Event::Done(_));
            }
            assert!(done, "the stream ends with `done`");
            submitted.id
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
                let job = client.job(&id).await.expect("get");
                assert_eq!(job.status, JobStatus::Succeeded);
            })
        })
    });

    let mut g = c.benchmark_group("stored_series");
    g.sample_size(10);
    let mut big = paper.clone();
    big["samples"] = Value::from(1_000_000);
    let job = meshdeploy::engine::parse_job(&big.to_string()).expect("job");
    let series = meshdeploy::engine::run(&job, &meshdeploy::engine::RunContext::silent())
        .expect("run")
        .series;
    let encoded = EncodedSeries::encode(&series);
    let raw: usize = series
        .columns()
        .iter()
        .map(|(_, c)| match c {
            meshdeploy::engine::output::Column::F64(v) => v.len() * 8,
            meshdeploy::engine::output::Column::Bool(v) => v.len(),
        })
        .sum();
    eprintln!(
        "stored series of 10^6 samples: {} bytes in {} blocks, {:.1} % of the raw {} bytes",
        encoded.stored_bytes(),
        encoded.blocks.len(),
        100.0 * encoded.stored_bytes() as f64 / raw as f64,
        raw
    );
    g.bench_function("encode_1e6", |b| b.iter(|| EncodedSeries::encode(&series)));
    let id = rt.block_on(submit_and_wait(big.to_string()));
    for (name, format) in [
        ("json_1e6", SeriesFormat::Json),
        ("csv_1e6", SeriesFormat::Csv),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                rt.block_on(client.series_text(&id, format))
                    .expect("series")
                    .len()
            })
        });
    }
    g.finish();
    rt.block_on(server.shutdown());
}

criterion_group!(benches, bench);
criterion_main!(benches);
