//! Design studies through the service, against an in-process server (SQLite, the real
//! engine, as many workers as cores):
//!
//! - `paper_grid_1000/cold`: a 1,000-point grid (40 deployment times x 25 hinge dampings)
//!   over the paper's 18-bay example (Eq. 33 energy curve, 10,001 samples), submitted
//!   with parameters never computed before (the damping grid is shifted by 1e-9 relative
//!   per iteration) and followed until it is `done`.
//! - `paper_grid_1000/cached`: the same study again: every point answered from the cache.
//! - `net_study_100`: a 100-point study over a generated net of about 1,000 elements (the
//!   18-bay truss, 6 rings), against `net_compute_100`: the same 100 jobs run on the same
//!   number of threads without the service (the workers' compute time).
//! - `submit_10000`: `POST /v1/studies` of a 10,000-point grid (checked point by point,
//!   stored, nothing computed: the server has no workers), to the 202 answer.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use meshdeploy::api::server::{RunningServer, ServerConfig, start};
use meshdeploy::client::RestClient;
use meshdeploy::service::ServiceConfig;
use meshdeploy::service::physics::PhysicsEngine;
use serde_json::{Value, json};

fn server(rt: &tokio::runtime::Runtime, dir: &std::path::Path, workers: usize) -> RunningServer {
    rt.block_on(start(
        ServerConfig {
            http: "127.0.0.1:0".parse().expect("address"),
            grpc: "127.0.0.1:0".parse().expect("address"),
            database: format!("sqlite:{}", dir.join("bench.db").display()),
            body_limit: 8 << 20,
            service: ServiceConfig {
                workers,
                ..ServiceConfig::default()
            },
            auth: meshdeploy::auth::AuthMode::Off,
            quotas: meshdeploy::auth::Quotas::DEFAULT,
            tls: None,
        },
        Arc::new(PhysicsEngine::default()),
    ))
    .expect("server")
}

fn example(name: &str) -> Value {
    let path = format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).expect("example")).expect("json")
}

/// The paper's 18-bay example over `durations` deployment times x `dampings` hinge
/// dampings, the dampings scaled by `1 + shift`.
fn paper_grid(durations: usize, dampings: usize, shift: f64) -> String {
    let mut base = example("paper-18-bay.json");
    base["samples"] = json!(10_001);
    let d: Vec<f64> = (0..durations).map(|k| 100.0 + 10.0 * k as f64).collect();
    let x: Vec<f64> = (0..dampings)
        .map(|k| (0.001 * (k + 1) as f64) * (1.0 + shift))
        .collect();
    json!({
        "name": "paper grid",
        "base": base,
        "axes": [{"path": "motion.three_stage.duration", "values": d},
                 {"path": "damping.hinge", "values": x}],
        "metrics": ["summary.peak_driving_force.value", "summary.feasibility.feasible"],
        "rank": {"minimize": "summary.peak_driving_force.value",
                 "subject_to": ["summary.feasibility.feasible"]}
    })
    .to_string()
}

async fn run_study(client: &RestClient, study: &str) -> Value {
    let accepted = client.submit_study(study).await.expect("submit");
    let done = client
        .wait_for_study(accepted["id"].as_str().expect("id"), |_| {})
        .await
        .expect("study");
    assert_eq!(done["state"], "done");
    assert_eq!(done["counts"]["succeeded"], done["points"], "{done}");
    done
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let dir = tempfile::tempdir().expect("temporary directory");
    let s = server(&rt, dir.path(), cores);
    let client = RestClient::new(&s.http_url())
        .expect("the server's address is a URL")
        .with_poll_interval(Duration::from_millis(20));
    let n = AtomicU64::new(0);

    let mut g = c.benchmark_group("paper_grid_1000");
    // Ten runs of each: a cold study takes seconds.
    g.sample_size(10);
    g.warm_up_time(Duration::from_secs(1));
    g.measurement_time(Duration::from_secs(1));
    let last = std::sync::Mutex::new(String::new());
    g.bench_function("cold", |b| {
        b.iter(|| {
            let k = n.fetch_add(1, Ordering::Relaxed) as f64;
            let study = paper_grid(40, 25, 1e-9 * (k + 1.0));
            let done = rt.block_on(run_study(&client, &study));
            assert_eq!(done["cached"], 0, "a cold study");
            *last.lock().expect("lock") = study;
        })
    });
    let study = last.lock().expect("lock").clone();
    g.bench_function("cached", |b| {
        b.iter(|| {
            let done = rt.block_on(run_study(&client, &study));
            assert_eq!(done["cached"], 1000, "every point from the cache");
        })
    });
    g.finish();

    // A generated net of about 1,000 elements.
    let mut net_job = example("paper-18-bay-net.json");
    net_job["samples"] = json!(1001);
    net_job["elastic"] = json!({"cable_net": {"generate": {"rings": 6, "focal_length": 1.5}}});
    let net_study = |shift: f64| {
        let tensions: Vec<f64> = (0..100)
            .map(|k| (10.0 + 0.5 * k as f64) * (1.0 + shift))
            .collect();
        json!({
            "base": net_job,
            "axes": [{"path": "elastic.cable_net.generate.front_tension", "values": tensions}],
            "metrics": ["summary.peak_driving_force.value"]
        })
        .to_string()
    };
    let mut g = c.benchmark_group("net_study_100");
    g.sample_size(10);
    g.warm_up_time(Duration::from_secs(1));
    g.measurement_time(Duration::from_secs(1));
    g.bench_function("service", |b| {
        b.iter(|| {
            let k = n.fetch_add(1, Ordering::Relaxed) as f64;
            rt.block_on(run_study(&client, &net_study(1e-9 * (k + 1.0))))
        })
    });
    g.bench_function("compute_only", |b| {
        b.iter(|| {
            let k = n.fetch_add(1, Ordering::Relaxed) as f64;
            let spec =
                meshdeploy::engine::study::StudySpec::from_json(&net_study(1e-9 * (k + 1.0)))
                    .expect("study");
            let points = spec
                .points(1000, std::path::Path::new("."))
                .expect("points");
            let next = std::sync::atomic::AtomicUsize::new(0);
            std::thread::scope(|scope| {
                for _ in 0..cores {
                    scope.spawn(|| {
                        while let Some(p) = points.get(next.fetch_add(1, Ordering::Relaxed)) {
                            meshdeploy::engine::run(
                                &p.spec,
                                &meshdeploy::engine::RunContext::silent(),
                            )
                            .expect("run");
                        }
                    });
                }
            });
        })
    });
    g.finish();
    rt.block_on(s.shutdown());

    // Submission alone: a server without workers.
    let dir0 = tempfile::tempdir().expect("temporary directory");
    let idle = server(&rt, dir0.path(), 0);
    let idle_client = RestClient::new(&idle.http_url()).expect("URL");
    let mut g = c.benchmark_group("submit_10000");
    g.sample_size(10);
    g.warm_up_time(Duration::from_secs(1));
    g.measurement_time(Duration::from_secs(1));
    g.bench_function("paper_grid", |b| {
        b.iter(|| {
            let k = n.fetch_add(1, Ordering::Relaxed) as f64;
            let study = paper_grid(100, 100, 1e-9 * (k + 1.0));
            rt.block_on(idle_client.submit_study(&study))
                .expect("accepted")
        })
    });
    g.finish();
    rt.block_on(idle.shutdown());
}

criterion_group!(benches, bench);
criterion_main!(benches);
