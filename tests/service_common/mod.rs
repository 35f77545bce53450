//! Shared by the service integration tests: a test engine whose timing the tests control,
//! and a real server (HTTP and gRPC on ephemeral ports, a temporary SQLite database)
//! started through the library, talked to over the network.
#![allow(
    dead_code,
    reason = "each test crate uses a different part of this module"
)]

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use meshdeploy::api::server::{RunningServer, ServerConfig, start};
use meshdeploy::engine::Phase;
use meshdeploy::engine::output::{Column, Series};
use meshdeploy::service::engine::parameter_hash;
use meshdeploy::service::{
    Computed, Engine, InvalidJob, Prepared, RunFailure, RunHooks, ServiceConfig,
};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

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
            summary: json!({"samples": job.samples, "peak_x": job.scale * (0.1 * (job.samples - 1) as f64).powi(2)}),
            series: expected_series(job.samples, job.scale),
        })
    }
}

pub fn job(mode: &str, samples: usize, scale: f64) -> String {
    json!({"mode": mode, "samples": samples, "scale": scale}).to_string()
}

/// A running test server.
pub struct TestServer {
    pub server: Option<RunningServer>,
    pub engine: Arc<TestEngine>,
    pub http: String,
    pub grpc: String,
    pub client: reqwest::Client,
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
    }
}

pub async fn start_test_server(tweak: impl FnOnce(&mut ServerConfig)) -> TestServer {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    tweak(&mut config);
    let engine = Arc::new(TestEngine::default());
    let server = start(config, engine.clone()).await.unwrap();
    TestServer {
        http: server.http_url(),
        grpc: server.grpc_url(),
        server: Some(server),
        engine,
        client: reqwest::Client::new(),
        dir,
    }
}

impl TestServer {
    pub async fn post(&self, path: &str, body: impl Into<reqwest::Body>) -> (u16, Value) {
        let res = self
            .client
            .post(format!("{}{path}", self.http))
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap();
        let code = res.status().as_u16();
        (code, res.json().await.unwrap_or(Value::Null))
    }

    pub async fn get(&self, path: &str) -> (u16, Value) {
        let res = self
            .client
            .get(format!("{}{path}", self.http))
            .send()
            .await
            .unwrap();
        let code = res.status().as_u16();
        (code, res.json().await.unwrap_or(Value::Null))
    }

    pub async fn get_text(&self, path: &str) -> (u16, String, String) {
        let res = self
            .client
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

    /// Submits a job and returns the answer (asserting 202).
    pub async fn submit(&self, job: &str) -> Value {
        let (code, body) = self.post("/v1/jobs", job.to_string()).await;
        assert_eq!(code, 202, "{body}");
        body
    }

    /// Polls the job until `pred` holds (at most 20 s, then panics with the last state).
    pub async fn wait_job(&self, id: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let mut last = Value::Null;
        for _ in 0..1000 {
            let (code, body) = self.get(&format!("/v1/jobs/{id}")).await;
            assert_eq!(code, 200, "{body}");
            if pred(&body) {
                return body;
            }
            last = body;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        panic!("job {id} never reached the awaited state; last: {last}");
    }

    pub async fn wait_status(&self, id: &str, status: &str) -> Value {
        self.wait_job(id, |j| j["status"] == status).await
    }

    /// A counter or gauge from /metrics (`name` with its labels, as in the exposition).
    pub async fn metric(&self, name: &str) -> f64 {
        let (code, _, text) = self.get_text("/metrics").await;
        assert_eq!(code, 200);
        metric_value(&text, name).unwrap_or_else(|| panic!("no metric {name} in\n{text}"))
    }

    pub async fn stop(mut self) {
        if let Some(server) = self.server.take() {
            server.shutdown().await;
        }
    }
}

pub fn metric_value(text: &str, name: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(name).and_then(|rest| rest.strip_prefix(' ')))
        .and_then(|v| v.trim().parse().ok())
}

/// Splits an SSE body into (event, data) pairs.
pub fn sse_events(body: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for block in body.split("\n\n") {
        let mut event = String::from("message");
        let mut data = String::new();
        for line in block.lines() {
            if let Some(e) = line.strip_prefix("event:") {
                event = e.trim().to_string();
            } else if let Some(d) = line.strip_prefix("data:") {
                if !data.is_empty() {
                    data.push('\n');
                }
                data.push_str(d.strip_prefix(' ').unwrap_or(d));
            }
        }
        if !data.is_empty() {
            out.push((event, data));
        }
    }
    out
}

/// The paper's 18-bay example with fewer samples (where the physics is not the point).
pub fn paper_job(samples: usize) -> String {
    let path = format!("{}/examples/paper-18-bay.json", env!("CARGO_MANIFEST_DIR"));
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["samples"] = Value::from(samples);
    v.to_string()
}
