//! The harness of the service tests: a test engine whose timing the tests control; a real
//! server started in-process through the library ([`start_test_server`]: HTTP and gRPC on
//! ephemeral ports, a temporary SQLite database) or as a `meshdeploy serve` process
//! ([`process`]); the PostgreSQL fixture ([`postgres`]); waiting for a job's state
//! ([`wait_job`], [`wait_status`]) within the one set of time limits ([`limits`]). The
//! tests talk to the servers over the network through `meshdeploy::client`, and through
//! raw HTTP or gRPC only where they send what a client would not.
#![allow(
    dead_code,
    reason = "each test crate uses a different part of this module"
)]

pub mod limits;
pub mod postgres;
pub mod process;
pub mod proxy;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use meshdeploy::api::server::{RunningServer, ServerConfig, start};
use meshdeploy::client::{GrpcClient, Job, RestClient};
use meshdeploy::engine::Phase;
use meshdeploy::engine::output::{Column, Series};
use meshdeploy::service::engine::parameter_hash;
use meshdeploy::service::{
    Computed, Engine, InvalidJob, Prepared, RunFailure, RunHooks, ServiceConfig,
};
use meshdeploy::store::JobStatus;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use limits::{POLL, WAIT_LIMIT};

/// The test engine's job: `mode` is `quick` (compute at once), `gate` (wait until the
/// test opens the gate), `spin` (run until cancelled) or `fail`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TestJob {
    #[serde(skip_serializing)]
    pub name: Option<String>,
    pub mode: String,
    pub samples: usize,
    #[serde(default = "one")]
    pub scale: f64,
}

fn one() -> f64 {
    1.0
}

/// A test engine: a series `t = 0.1 k`, `x = scale t^2`, `even = (k even)` of `samples` rows.
#[derive(Default)]
pub struct TestEngine {
    /// Calls of `run`.
    pub runs: AtomicUsize,
    /// Runs that stopped because their cancel flag was raised.
    pub cancels_seen: AtomicUsize,
    gate: Mutex<bool>,
    opened: Condvar,
}

impl TestEngine {
    pub fn open_gate(&self) {
        *self.gate.lock().unwrap() = true;
        self.opened.notify_all();
    }
    pub fn runs(&self) -> usize {
        self.runs.load(Ordering::SeqCst)
    }
}

/// The expected series of a test job.
pub fn expected_series(samples: usize, scale: f64) -> Series {
    let t: Vec<f64> = (0..samples).map(|k| 0.1 * k as f64).collect();
    let x: Vec<f64> = t.iter().map(|t| scale * t * t).collect();
    let even: Vec<bool> = (0..samples).map(|k| k % 2 == 0).collect();
    let mut s = Series::new();
    s.push("t", Column::F64(t));
    s.push("x", Column::F64(x));
    s.push("even", Column::Bool(even));
    s
}

impl Engine for TestEngine {
    type Job = TestJob;

    fn prepare(&self, job_json: &str) -> Result<Prepared<TestJob>, InvalidJob> {
        let de = &mut serde_json::Deserializer::from_str(job_json);
        let job: TestJob = serde_path_to_error::deserialize(de).map_err(|e| InvalidJob {
            path: e.path().to_string().trim_start_matches('.').to_string(),
            message: e.inner().to_string(),
        })?;
        if !(1..=1_000_000).contains(&job.samples) {
            return Err(InvalidJob {
                path: "samples".into(),
                message: format!("must be in 1..=1000000, got {}", job.samples),
            });
        }
        if !["quick", "gate", "spin", "fail"].contains(&job.mode.as_str()) {
            return Err(InvalidJob {
                path: "mode".into(),
                message: format!("unknown mode {:?}", job.mode),
            });
        }
        let normalized = serde_json::to_value(&job).map_err(|e| InvalidJob {
            path: String::new(),
            message: e.to_string(),
        })?;
        Ok(Prepared {
            hash: parameter_hash(&normalized, "test-engine-1"),
            name: job.name.clone(),
            job,
        })
    }

    fn run(&self, job: &TestJob, hooks: &RunHooks) -> Result<Computed, RunFailure> {
        self.runs.fetch_add(1, Ordering::SeqCst);
        let cancelled = || hooks.cancel.load(Ordering::SeqCst);
        match job.mode.as_str() {
            "gate" => {
                let mut open = self.gate.lock().unwrap();
                while !*open {
                    if cancelled() {
                        self.cancels_seen.fetch_add(1, Ordering::SeqCst);
                        return Err(RunFailure::Cancelled);
                    }
                    open = self
                        .opened
                        .wait_timeout(open, Duration::from_millis(5))
                        .unwrap()
                        .0;
                }
            }
            "spin" => loop {
                (hooks.progress)(Phase::TimeSeries, 0.5);
                if cancelled() {
                    self.cancels_seen.fetch_add(1, Ordering::SeqCst);
                    return Err(RunFailure::Cancelled);
                }
                std::thread::sleep(Duration::from_millis(2));
            },
            "fail" => return Err(RunFailure::Failed("deliberate failure".into())),
            _ => {}
        }
        (hooks.progress)(Phase::TimeSeries, 1.0);
        Ok(Computed {
            summary: json!({"samples": job.samples, "peak_x": job.scale * (0.1 * (job.samples - 1) as f64).powi(2),
                            "over_2": job.scale > 2.0}),
            series: expected_series(job.samples, job.scale),
        })
    }
}

pub fn job(mode: &str, samples: usize, scale: f64) -> String {
    json!({"mode": mode, "samples": samples, "scale": scale}).to_string()
}

/// Polls the job until `pred` holds, for at most [`WAIT_LIMIT`]; panics with its last
/// state when it never does.
pub async fn wait_job(client: &RestClient, id: &str, pred: impl Fn(&Job) -> bool) -> Job {
    match tokio::time::timeout(WAIT_LIMIT, client.wait_until(id, pred)).await {
        Ok(Ok(job)) => job,
        Ok(Err(e)) => panic!("job {id}: {e}"),
        Err(_) => panic!(
            "job {id} never reached the awaited state within {WAIT_LIMIT:?}; last: {:?}",
            client.job(id).await
        ),
    }
}

/// Polls the job until it has `status` (see [`wait_job`]).
pub async fn wait_status(client: &RestClient, id: &str, status: JobStatus) -> Job {
    wait_job(client, id, |j| j.status == status).await
}

/// A counter or gauge of the server's /metrics (`name` with its labels, as in the
/// exposition); panics when the server does not export it.
pub async fn metric(client: &RestClient, name: &str) -> f64 {
    let text = client.metrics().await.expect("GET /metrics");
    metric_value(&text, name).unwrap_or_else(|| panic!("no metric {name} in\n{text}"))
}

/// A running in-process test server.
pub struct TestServer {
    pub server: Option<RunningServer>,
    pub engine: Arc<TestEngine>,
    pub http: String,
    pub grpc: String,
    /// The REST client of the normal paths, polling every [`POLL`].
    pub rest: RestClient,
    /// Plain HTTP, for requests a client would not send (and headers it does not set).
    pub raw: reqwest::Client,
    pub dir: tempfile::TempDir,
}

pub fn test_config(dir: &std::path::Path) -> ServerConfig {
    ServerConfig {
        http: "127.0.0.1:0".parse().unwrap(),
        grpc: "127.0.0.1:0".parse().unwrap(),
        database: format!("sqlite:{}", dir.join("test.db").display()),
        body_limit: 64 * 1024,
        service: ServiceConfig {
            workers: 2,
            heartbeat: Duration::from_millis(50),
            poll: Duration::from_millis(200),
            ..ServiceConfig::default()
        },
        auth: meshdeploy::auth::AuthMode::Off,
        quotas: meshdeploy::auth::Quotas::DEFAULT,
        tls: None,
    }
}

/// The value of `var`, naming what a test needs from outside (a database, a browser, a
/// validator): `None` when it is unset, and the test skips with `{var} not set: {skipped}`;
/// under CI (`CI` set) an unset variable fails the test instead, so nothing skips there.
pub fn configured(var: &str, skipped: &str) -> Option<String> {
    let Ok(value) = std::env::var(var) else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must set {var} (see .ci/run)"
        );
        eprintln!("{var} not set: {skipped}");
        return None;
    };
    Some(value)
}

/// A plain reqwest client, for requests a [`RestClient`] would not send (its TLS takes
/// the process's crypto provider, installed here).
pub fn raw_http() -> reqwest::Client {
    meshdeploy::tls::install_crypto_provider();
    reqwest::Client::new()
}

pub async fn start_test_server(tweak: impl FnOnce(&mut ServerConfig)) -> TestServer {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    tweak(&mut config);
    let engine = Arc::new(TestEngine::default());
    let server = start(config, engine.clone()).await.unwrap();
    let raw = raw_http();
    let http = server.http_url();
    TestServer {
        rest: RestClient::with_http(&http, raw.clone())
            .unwrap()
            .with_poll_interval(POLL),
        http,
        grpc: server.grpc_url(),
        server: Some(server),
        engine,
        raw,
        dir,
    }
}

impl TestServer {
    /// A raw POST: the status and the body as JSON (null when it is not JSON).
    pub async fn post(&self, path: &str, body: impl Into<reqwest::Body>) -> (u16, Value) {
        let res = self
            .raw
            .post(format!("{}{path}", self.http))
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap();
        let code = res.status().as_u16();
        (code, res.json().await.unwrap_or(Value::Null))
    }

    /// A raw GET: the status and the body as JSON (null when it is not JSON).
    pub async fn get(&self, path: &str) -> (u16, Value) {
        let res = self
            .raw
            .get(format!("{}{path}", self.http))
            .send()
            .await
            .unwrap();
        let code = res.status().as_u16();
        (code, res.json().await.unwrap_or(Value::Null))
    }

    /// A raw GET: the status, the content type and the body's text.
    pub async fn get_text(&self, path: &str) -> (u16, String, String) {
        let res = self
            .raw
            .get(format!("{}{path}", self.http))
            .send()
            .await
            .unwrap();
        let code = res.status().as_u16();
        let ct = res
            .headers()
            .get("content-type")
            .map(|v| v.to_str().unwrap().to_string())
            .unwrap_or_default();
        (code, ct, res.text().await.unwrap())
    }

    /// A gRPC client of this server.
    pub async fn grpc_client(&self) -> GrpcClient {
        GrpcClient::connect(&self.grpc).await.unwrap()
    }

    /// Submits a job over REST; panics when the server refuses it.
    pub async fn submit(&self, job: &str) -> Job {
        self.rest
            .submit(job)
            .await
            .unwrap_or_else(|e| panic!("submitting {job}: {e}"))
    }

    /// Polls the job until `pred` holds (see [`wait_job`]).
    pub async fn wait_job(&self, id: &str, pred: impl Fn(&Job) -> bool) -> Job {
        wait_job(&self.rest, id, pred).await
    }

    /// Polls the job until it has `status` (see [`wait_job`]).
    pub async fn wait_status(&self, id: &str, status: JobStatus) -> Job {
        wait_status(&self.rest, id, status).await
    }

    /// A counter or gauge from /metrics (see [`metric`]).
    pub async fn metric(&self, name: &str) -> f64 {
        metric(&self.rest, name).await
    }

    /// Polls the metric until it is at least `least`, for at most [`WAIT_LIMIT`].
    pub async fn wait_metric(&self, name: &str, least: f64) {
        let deadline = std::time::Instant::now() + WAIT_LIMIT;
        while self.metric(name).await < least {
            assert!(
                std::time::Instant::now() < deadline,
                "{name} never reached {least} within {WAIT_LIMIT:?}"
            );
            tokio::time::sleep(POLL).await;
        }
    }

    pub async fn stop(mut self) {
        if let Some(server) = self.server.take() {
            server.shutdown().await;
        }
    }
}

/// The value of `name` (with its labels) in a Prometheus text exposition.
pub fn metric_value(text: &str, name: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(name).and_then(|rest| rest.strip_prefix(' ')))
        .and_then(|v| v.trim().parse().ok())
}

/// The paper's 18-bay example with fewer samples (where the physics is not the point).
pub fn paper_job(samples: usize) -> String {
    let path = format!("{}/examples/paper-18-bay.json", env!("CARGO_MANIFEST_DIR"));
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["samples"] = Value::from(samples);
    v.to_string()
}

/// The series the engine computes for `job` in this process: what every server must
/// answer for it.
pub fn reference_series(job: &str) -> Series {
    let job = meshdeploy::engine::parse_job(job).expect("a valid job");
    meshdeploy::engine::run(&job, &meshdeploy::engine::RunContext::silent())
        .expect("the engine runs the job")
        .series
}
