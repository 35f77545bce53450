//! Scale-out on PostgreSQL (`MESHDEPLOY_TEST_DATABASE_URL`, default the local server at
//! 127.0.0.1:5432, database `test`; each run in a schema of its own, dropped at the end):
//!
//! - `submit_per_job`: a durable submission (synchronous commit) through the store API.
//! - `queue_overhead_per_job`: what the queue costs one job after its submission, with no
//!   computation: claim (FOR UPDATE SKIP LOCKED, lease), one lease renewal with progress,
//!   store the result and complete (fenced by the lease holder).
//! - `compute_small_job`: the engine alone on one such job, for comparison.
//! - `throughput/{1,2,3}_instances`: batches of 60 distinct small jobs (the paper's 18-bay
//!   energy-curve example, no net, 1001 samples) submitted over REST, spread over 1, 2 or 3
//!   `meshdeploy serve` processes (one worker each) sharing the database, all submitted at
//!   once and timed until all are done; criterion reports jobs per second.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use meshdeploy::engine::{self, RunContext, parse_job};
use meshdeploy::store::{EncodedSeries, JobStatus, NewJob, NewResult, PostgresStore, Store};
use serde_json::Value;

#[path = "../tests/service/common/limits.rs"]
#[allow(dead_code, reason = "the bench uses a part of the test harness")]
mod limits;
#[path = "../tests/service/common/process.rs"]
#[allow(dead_code, reason = "the bench uses a part of the test harness")]
mod process;

use process::{Serve, ServerProcess};

fn database() -> String {
    std::env::var("MESHDEPLOY_TEST_DATABASE_URL")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".to_string())
}

/// One `meshdeploy serve` with one worker and a queue limit no batch reaches.
fn serve(url: &str) -> ServerProcess {
    Serve::new(url)
        .workers(1)
        .option("--queue-limit", 100_000)
        .log(Path::new("/dev/null"), "error")
        .spawn()
}

fn paper(unique: u64) -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-18-bay.json");
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("example")).expect("json");
    // Distinct parameters, so that every job is computed (never a cache hit).
    v["damping"]["hinge"] = Value::from(1.0 + 1e-9 * unique as f64);
    v.to_string()
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let url = database();
    let schema = format!("meshdeploy_bench_{}", uuid::Uuid::new_v4().simple());
    let store = rt
        .block_on(PostgresStore::connect(&url, Some(&schema)))
        .expect("PostgreSQL (set MESHDEPLOY_TEST_DATABASE_URL)");

    let n = AtomicU64::new(0);
    let mut one_sample = meshdeploy::engine::output::Series::new();
    one_sample.push("t", meshdeploy::engine::output::Column::F64(vec![0.0]));
    let result = NewResult {
        hash: String::new(),
        summary: "{}".into(),
        series: EncodedSeries::encode(&one_sample),
    };
    let new_job = |k: u64| NewJob {
        id: format!("bench-{k}"),
        hash: format!("h-{k}"),
        name: None,
        batch_id: None,
        spec: "{}".into(),
        timeout_ms: 60_000,
        tenant: String::new(),
        key_id: None,
    };
    // Submission (durable: a synchronous commit) on its own.
    c.bench_function("submit_per_job", |b| {
        b.iter(|| {
            let k = n.fetch_add(1, Ordering::Relaxed);
            rt.block_on(store.submit(&new_job(k), 1)).expect("submit");
        })
    });
    // Take every job just submitted, so that the queue is empty again.
    while rt
        .block_on(store.claim("drain", 2, 30_000))
        .expect("claim")
        .is_some()
    {}
    // The queue's work for one job after its submission: claim with a lease, one renewal
    // with progress, store the result and complete, fenced by the lease holder. The
    // submission of the next job is outside the timing.
    c.bench_function("queue_overhead_per_job", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                let k = n.fetch_add(1, Ordering::Relaxed);
                rt.block_on(store.submit(&new_job(k), 1)).expect("submit");
                let start = Instant::now();
                rt.block_on(async {
                    let claimed = store.claim("bench", 2, 30_000).await.expect("claim");
                    let claimed = claimed.expect("a job to claim");
                    store
                        .heartbeat(&claimed.id, "bench", 40_000, Some(("time_series", 0.5)))
                        .await
                        .expect("heartbeat");
                    let r = NewResult {
                        hash: claimed.hash.clone(),
                        ..result.clone()
                    };
                    assert!(
                        store
                            .complete(&claimed.id, "bench", Some(&r), 3)
                            .await
                            .expect("complete")
                    );
                });
                total += start.elapsed();
            }
            total
        })
    });

    let job = parse_job(&paper(0)).expect("job");
    c.bench_function("compute_small_job", |b| {
        b.iter(|| engine::run(&job, &RunContext::silent()).expect("run"))
    });

    let sep = if url.contains('?') { '&' } else { '?' };
    let instance_url = format!("{url}{sep}options=-c%20search_path%3D{schema}");
    let mut g = c.benchmark_group("throughput");
    const BATCH: u64 = 60;
    g.throughput(Throughput::Elements(BATCH));
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    let unique = AtomicU64::new(1);
    for count in 1..=3 {
        let instances: Vec<ServerProcess> = (0..count).map(|_| serve(&instance_url)).collect();
        g.bench_function(format!("{count}_instances"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let start = Instant::now();
                    rt.block_on(async {
                        // All submitted at once, as a sweep script would.
                        let submissions = (0..BATCH).map(|k| {
                            let i = k as usize % instances.len();
                            let job = paper(unique.fetch_add(1, Ordering::Relaxed));
                            let client = instances[i].rest.clone();
                            async move {
                                let job = client.submit(&job).await.expect("submit");
                                (i, job.id)
                            }
                        });
                        let ids = futures::future::join_all(submissions).await;
                        for (i, id) in ids {
                            let rest = instances[i]
                                .rest
                                .clone()
                                .with_poll_interval(Duration::from_millis(2));
                            let job = rest
                                .wait_until(&id, |j| j.status.is_terminal())
                                .await
                                .expect("get");
                            assert_eq!(job.status, JobStatus::Succeeded, "{job:?}");
                        }
                    });
                    total += start.elapsed();
                }
                total
            })
        });
        drop(instances);
    }
    g.finish();
    rt.block_on(PostgresStore::drop_schema(&url, &schema))
        .expect("drop the bench schema");
}

criterion_group!(benches, bench);
criterion_main!(benches);
