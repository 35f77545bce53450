//! The dashboard's first paint in headless Chromium (over WebDriver, chromedriver), against
//! an in-process server (SQLite, the real engine):
//!
//! - `first_paint/paper_100001_samples`: a fresh load of the page of a succeeded job with
//!   100,001 samples (the paper's 18-bay example), from the browser's navigation start to
//!   the first frame after its summary and three plots are drawn, as the page itself
//!   measures it (`performance.now()` in that frame, `window.meshdeploy.painted`). It
//!   includes loading the page's files, the job and its series (JSON, gzipped), parsing and
//!   drawing.
//!
//! The browser is `MESHDEPLOY_TEST_BROWSER` (default `/usr/bin/chromium`), chromedriver
//! `MESHDEPLOY_TEST_CHROMEDRIVER` (default `chromedriver`).

use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use fantoccini::ClientBuilder;
use meshdeploy::api::server::{ServerConfig, start};
use meshdeploy::client::RestClient;
use meshdeploy::service::ServiceConfig;
use meshdeploy::service::physics::PhysicsEngine;
use serde_json::{Value, json};

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let dir = tempfile::tempdir().expect("temp dir");
    let server = rt
        .block_on(start(
            ServerConfig {
                http: "127.0.0.1:0".parse().expect("address"),
                grpc: "127.0.0.1:0".parse().expect("address"),
                database: format!("sqlite:{}", dir.path().join("bench.db").display()),
                body_limit: 8 << 20,
                service: ServiceConfig {
                    workers: 1,
                    ..ServiceConfig::default()
                },
                auth: meshdeploy::auth::AuthMode::Off,
                quotas: meshdeploy::auth::Quotas::DEFAULT,
                tls: None,
            },
            Arc::new(PhysicsEngine::default()),
        ))
        .expect("server");
    let http = format!("http://{}", server.http_addr);
    let path = format!("{}/examples/paper-18-bay.json", env!("CARGO_MANIFEST_DIR"));
    let mut job: Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("example")).expect("json");
    job["samples"] = json!(100_001);
    let client = RestClient::new(&http).expect("client");
    let id = rt.block_on(async {
        let id = client.submit(&job.to_string()).await.expect("submit").id;
        let done = client
            .wait_until(&id, |j| j.status.is_terminal())
            .await
            .expect("job");
        assert_eq!(done.samples, Some(100_001), "{:?}", done.error);
        id
    });

    let browser = std::env::var("MESHDEPLOY_TEST_BROWSER").unwrap_or("/usr/bin/chromium".into());
    let chromedriver =
        std::env::var("MESHDEPLOY_TEST_CHROMEDRIVER").unwrap_or("chromedriver".into());
    let port = TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let mut driver = Command::new(&chromedriver)
        .arg(format!("--port={port}"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {chromedriver}: {e}"));
    let Value::Object(capabilities) = json!({"goog:chromeOptions": {"binary": browser,
        "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-dev-shm-usage", "--window-size=1280,1100"]}})
    else {
        unreachable!("an object")
    };
    let session = rt.block_on(async {
        let started = Instant::now();
        loop {
            let connector = hyper_util::client::legacy::connect::HttpConnector::new();
            match ClientBuilder::new(connector)
                .capabilities(capabilities.clone())
                .connect(&format!("http://127.0.0.1:{port}"))
                .await
            {
                Ok(session) => break session,
                Err(_) if started.elapsed() < Duration::from_secs(20) => {
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
                Err(e) => panic!("no WebDriver session: {e}"),
            }
        }
    });
    let page = format!("{http}/#/jobs/{id}");
    // One fresh load, to the page's own measure of its first paint [s].
    let load = || async {
        session.goto("about:blank").await.expect("blank");
        session.goto(&page).await.expect("page");
        let started = Instant::now();
        loop {
            let painted = session
                .execute("return window.meshdeploy?.painted ?? null;", vec![])
                .await
                .expect("script");
            if let Some(ms) = painted.as_f64() {
                let points = session
                    .execute(
                        "return window.meshdeploy.plots.force.data[0].length;",
                        vec![],
                    )
                    .await
                    .expect("script");
                assert_eq!(points.as_u64(), Some(100_001));
                return Duration::from_secs_f64(ms / 1000.0);
            }
            assert!(started.elapsed() < Duration::from_secs(60), "no paint");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    };
    let mut g = c.benchmark_group("first_paint");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    g.bench_function("paper_100001_samples", |b| {
        b.iter_custom(|iters| {
            rt.block_on(async {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    total += load().await;
                }
                total
            })
        })
    });
    g.finish();
    rt.block_on(async {
        let _ = session.close().await;
        server.shutdown().await;
    });
    let _ = driver.kill();
    let _ = driver.wait();
}

criterion_group!(benches, bench);
criterion_main!(benches);
