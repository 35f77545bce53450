//! The service with the real engine: REST, gRPC and `meshdeploy submit` round trips of the
//! paper's 18-bay example give the numbers of `meshdeploy run`, and physics-level bad
//! input (odd bays, non-finite numbers, net files) is refused by field.

use std::process::Command;
use std::sync::{Arc, Mutex};

use crate::common::{paper_job, test_config};
use meshdeploy::api::grpc::pb;
use meshdeploy::api::server::{RunningServer, start};
use meshdeploy::engine::{NetCounts, PreparedJob};
use meshdeploy::service::physics::PhysicsEngine;
use meshdeploy::service::{Computed, Engine, InvalidJob, Prepared, RunFailure, RunHooks};
use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_meshdeploy");

/// `meshdeploy run` of a job text, as JSON.
fn run_cli(dir: &std::path::Path, job: &str) -> Value {
    let path = dir.join("cli-job.json");
    std::fs::write(&path, job).unwrap();
    let out = Command::new(EXE)
        .args(["run", "--quiet", "--format", "json"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Largest relative difference between two series documents, over every column.
fn max_rel_diff(a: &Value, b: &Value) -> f64 {
    let (a, b) = (a.as_object().unwrap(), b.as_object().unwrap());
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "same columns"
    );
    let mut worst = 0.0f64;
    for (name, col) in a {
        let (x, y) = (col.as_array().unwrap(), b[name].as_array().unwrap());
        assert_eq!(x.len(), y.len(), "{name}");
        for (p, q) in x.iter().zip(y) {
            match (p.as_f64(), q.as_f64()) {
                (Some(p), Some(q)) => {
                    worst = worst.max((p - q).abs() / p.abs().max(q.abs()).max(1e-300))
                }
                _ => assert_eq!(p, q, "{name}"),
            }
        }
    }
    worst
}

fn without_name(mut summary: Value) -> Value {
    summary.as_object_mut().unwrap().remove("name");
    summary
}

/// The physics engine, keeping every job it prepares so that a test can count what
/// preparing and running did to their nets.
#[derive(Default)]
struct CountingEngine {
    prepared: Mutex<Vec<Arc<PreparedJob>>>,
}

impl CountingEngine {
    /// Jobs prepared, and their nets' generations and form findings in all.
    fn counts(&self) -> (usize, NetCounts) {
        let jobs = self.prepared.lock().unwrap();
        let mut all = NetCounts::default();
        for job in jobs.iter() {
            let c = job.net_counts();
            all.generations += c.generations;
            all.form_findings += c.form_findings;
        }
        (jobs.len(), all)
    }
}

impl Engine for CountingEngine {
    type Job = Arc<PreparedJob>;

    fn prepare(&self, job_json: &str) -> Result<Prepared<Arc<PreparedJob>>, InvalidJob> {
        let p = PhysicsEngine::default().prepare(job_json)?;
        let job = Arc::new(p.job);
        self.prepared.lock().unwrap().push(Arc::clone(&job));
        Ok(Prepared {
            hash: p.hash,
            name: p.name,
            job,
        })
    }

    fn run(&self, job: &Arc<PreparedJob>, hooks: &RunHooks) -> Result<Computed, RunFailure> {
        PhysicsEngine::default().run(job, hooks)
    }
}

/// The paper's 12-bay example with its generated net (one ring), fewer samples, no tension
/// histories.
fn generated_net_job() -> String {
    let path = format!(
        "{}/examples/paper-12-bay-net.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["samples"] = Value::from(101);
    v["elastic"]["cable_net"]["tensions"] = Value::from("none");
    v.to_string()
}

/// Submits a job over REST and polls it until it succeeds; returns the job document.
async fn submit_and_wait(http: &str, job: &str) -> Value {
    let client = crate::common::raw_http();
    let res = client
        .post(format!("{http}/v1/jobs"))
        .body(job.to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(res.status().as_u16(), 202);
    let id = res.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    wait_succeeded(http, &id).await
}

/// A GET answered with JSON.
async fn get_json(url: String) -> Value {
    reqwest::get(url).await.unwrap().json().await.unwrap()
}

async fn wait_succeeded(http: &str, id: &str) -> Value {
    for _ in 0..3000 {
        let j = get_json(format!("{http}/v1/jobs/{id}")).await;
        if j["status"] == "succeeded" {
            return j;
        }
        assert!(j["status"] == "queued" || j["status"] == "running", "{j}");
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    panic!("job {id} did not succeed within 60 s");
}

/// A job is parsed and prepared once from submission to result: the worker runs the job
/// its submission prepared, so the generated net is generated once and form-found once;
/// the summary is that of `meshdeploy run`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_generated_net_is_generated_and_form_found_once_per_job() {
    let dir = tempfile::tempdir().unwrap();
    let engine = Arc::new(CountingEngine::default());
    let server = start(test_config(dir.path()), Arc::clone(&engine))
        .await
        .unwrap();
    let job = generated_net_job();
    let done = submit_and_wait(&server.http_url(), &job).await;
    let (prepared, nets) = engine.counts();
    assert_eq!(prepared, 1, "jobs prepared");
    assert_eq!(
        nets,
        NetCounts {
            generations: 1,
            form_findings: 1
        }
    );
    let reference = run_cli(dir.path(), &job);
    assert_eq!(done["summary"], without_name(reference["summary"].clone()));
    assert!(done["summary"]["cable_net"]["form_finding"].is_object());
    server.shutdown().await;
}

/// A job run from the store (submitted before a restart, or by another instance) is
/// prepared once by the worker that runs it: its submission prepared it (generating the
/// net, not form-finding it), the worker of the next process prepares the stored text once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_run_from_the_store_is_prepared_once_by_its_worker() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.service.workers = 0;
    let submitter = Arc::new(CountingEngine::default());
    let server = start(config, Arc::clone(&submitter)).await.unwrap();
    let res = crate::common::raw_http()
        .post(format!("{}/v1/jobs", server.http_url()))
        .body(generated_net_job())
        .send()
        .await
        .unwrap();
    assert_eq!(res.status().as_u16(), 202);
    let id = res.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    server.shutdown().await;
    let (prepared, nets) = submitter.counts();
    assert_eq!((prepared, nets.generations, nets.form_findings), (1, 1, 0));

    let runner = Arc::new(CountingEngine::default());
    let server = start(test_config(dir.path()), Arc::clone(&runner))
        .await
        .unwrap();
    let done = wait_succeeded(&server.http_url(), &id).await;
    assert!(
        done["summary"]["cable_net"]["solved_angles"]
            .as_u64()
            .unwrap()
            > 2
    );
    let (prepared, nets) = runner.counts();
    assert_eq!((prepared, nets.generations, nets.form_findings), (1, 1, 1));
    server.shutdown().await;
}

/// Submits `job` with gRPC `Analyze` (chunks of 100 rows) and collects its series and the
/// finished job.
async fn analyze(url: &str, job: String) -> (meshdeploy::client::SeriesBuilder, pb::Job) {
    let mut c = pb::meshdeploy_client::MeshdeployClient::connect(url.to_string())
        .await
        .unwrap();
    let mut stream = c
        .analyze(pb::AnalyzeRequest {
            job_json: job,
            chunk_rows: 100,
        })
        .await
        .unwrap()
        .into_inner();
    let mut columns = meshdeploy::client::SeriesBuilder::default();
    let mut done = None;
    while let Some(ev) = stream.message().await.unwrap() {
        match ev.event.unwrap() {
            pb::job_event::Event::Chunk(chunk) => columns.append(chunk).unwrap(),
            pb::job_event::Event::Done(job) => done = Some(job),
            pb::job_event::Event::Status(_) => {}
        }
    }
    (columns, done.expect("the stream ends with the done job"))
}

async fn physics_server(dir: &std::path::Path) -> RunningServer {
    start(test_config(dir), Arc::new(PhysicsEngine::default()))
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_and_grpc_round_trips_match_meshdeploy_run() {
    let dir = tempfile::tempdir().unwrap();
    let server = physics_server(dir.path()).await;
    let http = server.http_url();
    let job = paper_job(401);
    let reference = run_cli(dir.path(), &job);
    let client = crate::common::raw_http();

    // REST.
    let res = client
        .post(format!("{http}/v1/jobs"))
        .body(job.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(res.status().as_u16(), 202);
    let id = res.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let done = loop {
        let j: Value = client
            .get(format!("{http}/v1/jobs/{id}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if j["status"] == "succeeded" {
            break j;
        }
        assert!(j["status"] == "queued" || j["status"] == "running", "{j}");
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    };
    assert_eq!(done["samples"], 401);
    assert_eq!(
        done["summary"],
        without_name(reference["summary"].clone()),
        "identical summaries"
    );
    let series = get_json(format!("{http}/v1/jobs/{id}/series")).await;
    let d = max_rel_diff(&series, &reference["series"]);
    assert!(
        d <= 1e-15,
        "REST series differs from `meshdeploy run` by {d}"
    );
    // The peak driving force of the summary is the largest sample of the series.
    let peak = done["summary"]["peak_driving_force"]["value"]
        .as_f64()
        .unwrap();
    let series_max = series["driving_force"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .fold(f64::MIN, f64::max);
    assert_eq!(peak, series_max);

    // gRPC, with a different sample count so it computes afresh.
    let job = paper_job(333);
    let reference = run_cli(dir.path(), &job);
    let (columns, done) = analyze(&server.grpc_url(), job).await;
    assert!(!done.cached);
    let summary: Value = serde_json::from_str(&done.summary_json).unwrap();
    assert_eq!(summary, without_name(reference["summary"].clone()));
    let series = columns.finish();
    assert_eq!(series.len(), 333);
    let d = max_rel_diff(
        &serde_json::to_value(&series).unwrap(),
        &reference["series"],
    );
    assert!(
        d <= 1e-15,
        "gRPC series differs from `meshdeploy run` by {d}"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_cli_writes_results_and_names_failures() {
    let dir = tempfile::tempdir().unwrap();
    let server = physics_server(dir.path()).await;
    let jobs = dir.path().join("jobs");
    std::fs::create_dir_all(&jobs).unwrap();
    std::fs::write(jobs.join("a.json"), paper_job(101)).unwrap();
    std::fs::write(jobs.join("b.json"), paper_job(151)).unwrap();
    let mut odd: Value = serde_json::from_str(&paper_job(101)).unwrap();
    odd["truss"]["bays"] = Value::from(17);
    std::fs::write(jobs.join("odd.json"), odd.to_string()).unwrap();
    let reference = run_cli(dir.path(), &paper_job(151));

    for (proto, url) in [("rest", server.http_url()), ("grpc", server.grpc_url())] {
        let out_dir = dir.path().join(format!("out-{proto}"));
        let mut cmd = Command::new(EXE);
        cmd.args(["submit", "--server", &url, "--out"])
            .arg(&out_dir);
        if proto == "grpc" {
            cmd.arg("--grpc");
        }
        let out = cmd
            .arg(jobs.join("a.json"))
            .arg(jobs.join("b.json"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{proto}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let lines: Vec<Value> = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2);
        assert!(lines.iter().all(|l| l["status"] == "succeeded"));
        let written: Value =
            serde_json::from_str(&std::fs::read_to_string(out_dir.join("b.json")).unwrap())
                .unwrap();
        assert_eq!(
            written["summary"],
            without_name(reference["summary"].clone()),
            "{proto}"
        );
        let d = max_rel_diff(&written["series"], &reference["series"]);
        assert!(d <= 1e-15, "{proto}: {d}");

        // CSV, quiet, with a job the server refuses: exit 1, the file named on stderr.
        let mut cmd = Command::new(EXE);
        cmd.args([
            "submit", "--quiet", "--format", "csv", "--server", &url, "--out",
        ])
        .arg(&out_dir);
        if proto == "grpc" {
            cmd.arg("--grpc");
        }
        let out = cmd
            .arg(jobs.join("a.json"))
            .arg(jobs.join("odd.json"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{proto}");
        assert!(out.stdout.is_empty(), "quiet");
        let err = String::from_utf8(out.stderr).unwrap();
        assert!(
            err.contains("odd.json: rejected") && err.contains("truss.bays"),
            "{proto}: {err}"
        );
        assert!(err.contains("1 of 2 jobs did not succeed"), "{err}");
        let csv = std::fs::read_to_string(out_dir.join("a.csv")).unwrap();
        assert_eq!(csv.lines().count(), 102, "header and 101 samples");
        assert!(csv.starts_with("t,phi,"));
    }
    // `jobs list|get|cancel`: machine-readable lines and exit codes.
    let out = Command::new(EXE)
        .args([
            "jobs",
            "--server",
            &server.http_url(),
            "list",
            "--status",
            "succeeded",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let listed: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // a and b over REST computed, then both cache hits over gRPC and a again twice.
    assert_eq!(listed.len(), 6);
    let id = listed[0]["id"].as_str().unwrap();
    let out = Command::new(EXE)
        .args(["jobs", "--server", &server.http_url(), "get", id])
        .output()
        .unwrap();
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["id"], id);
    let out = Command::new(EXE)
        .args(["jobs", "--server", &server.http_url(), "cancel", "nope"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("job nope not found"));
    let out = Command::new(EXE)
        .args(["jobs", "--server", "http://127.0.0.1:9", "list"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3), "unreachable server");
    assert_eq!(
        server.service.metrics.computed.get(),
        2,
        "a and b computed once each"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn physics_bad_input_is_refused_by_field() {
    let dir = tempfile::tempdir().unwrap();
    let server = physics_server(dir.path()).await;
    let client = crate::common::raw_http();
    let base: Value = serde_json::from_str(&paper_job(11)).unwrap();
    let with = |f: &dyn Fn(&mut Value)| {
        let mut v = base.clone();
        f(&mut v);
        v.to_string()
    };
    let cases = [
        (
            with(&|v| v["truss"]["bays"] = Value::from(17)),
            422,
            "truss.bays",
        ),
        (
            with(&|v| v["truss"]["bays"] = Value::from("eighteen")),
            422,
            "truss.bays",
        ),
        (
            with(&|v| v["elastic"] = serde_json::json!({"cable_net": {"file": "/tmp/net.json"}})),
            422,
            "elastic.cable_net.file",
        ),
        (with(&|v| v["samples"] = Value::from(-3)), 422, "samples"),
        (with(&|v| v["wind"] = Value::from(3)), 422, ""),
        (
            paper_job(11).replace("\"gravity\":[0,0,0]", "\"gravity\":[0,NaN,0]"),
            400,
            "",
        ),
        (
            paper_job(11).replace("\"gravity\":[0,0,0]", "\"gravity\":[0,1e999,0]"),
            422,
            "gravity[1]",
        ),
    ];
    for (body, status, field) in cases {
        let res = client
            .post(format!("{}/v1/jobs", server.http_url()))
            .body(body.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(res.status().as_u16(), status, "{body}");
        let p: Value = res.json().await.unwrap();
        if !field.is_empty() {
            assert_eq!(p["field"], field, "{p}");
            assert!(
                p["detail"]
                    .as_str()
                    .unwrap()
                    .starts_with(&format!("{field}: "))
            );
        }
        // The gRPC answer carries the same text.
        let mut c = pb::meshdeploy_client::MeshdeployClient::connect(server.grpc_url())
            .await
            .unwrap();
        let s = c
            .submit_job(pb::SubmitJobRequest { job_json: body })
            .await
            .unwrap_err();
        assert_eq!(s.code(), tonic::Code::InvalidArgument);
        assert_eq!(s.message(), p["detail"].as_str().unwrap());
    }
    assert_eq!(
        server.service.metrics.submitted.get(),
        0,
        "nothing entered the queue"
    );
    server.shutdown().await;
}

/// A planned motion through the service: a feasible plan gives the summary and series of
/// `meshdeploy run`; an infeasible one succeeds with its verdict and an empty series that
/// REST (JSON and CSV) and gRPC (`Analyze`) deliver as such.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn planned_motions_round_trip_feasible_or_not() {
    let dir = tempfile::tempdir().unwrap();
    let server = physics_server(dir.path()).await;
    let http = server.http_url();
    let with_plan = |limits: &str| {
        let mut v: Value = serde_json::from_str(&paper_job(201)).unwrap();
        v["motion"] =
            serde_json::from_str(&format!(r#"{{"plan": {{"limits": {limits}}}}}"#)).unwrap();
        v.to_string()
    };
    let feasible = with_plan(r#"{"max_force": 500, "latch_speed_deg": 0.05}"#);
    let reference = run_cli(dir.path(), &feasible);
    let done = submit_and_wait(&http, &feasible).await;
    assert_eq!(done["summary"], without_name(reference["summary"].clone()));
    assert_eq!(done["summary"]["plan"]["feasible"], true);

    // 50 N cannot hold the truss against the net beyond 81 deg.
    let infeasible = with_plan(r#"{"max_force": 50, "latch_speed_deg": 0.05}"#);
    let done = submit_and_wait(&http, &infeasible).await;
    let id = done["id"].as_str().unwrap().to_string();
    assert_eq!(done["summary"]["plan"]["feasible"], false, "{done}");
    assert!(done["summary"]["plan"]["reason"].is_string());
    assert_eq!(done["summary"]["samples"], 0);
    let series = get_json(format!("{http}/v1/jobs/{id}/series")).await;
    assert_eq!(series["driving_force"].as_array().map(Vec::len), Some(0));
    let csv = reqwest::get(format!("{http}/v1/jobs/{id}/series?format=csv"))
        .await
        .unwrap();
    assert_eq!(csv.status().as_u16(), 200);
    let text = csv.text().await.unwrap();
    assert_eq!(text.lines().count(), 1, "a header without rows: {text}");
    let (columns, done) = analyze(&server.grpc_url(), infeasible).await;
    let rows = columns.finish().len();
    let summary: Value = serde_json::from_str(&done.summary_json).unwrap();
    assert_eq!(
        (rows, summary["plan"]["feasible"].clone()),
        (0, Value::Bool(false))
    );
    server.shutdown().await;
}
