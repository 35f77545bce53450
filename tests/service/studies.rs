//! Design studies in the service: a study's points are ordinary jobs (validated at
//! submission, cached, computed by the workers of any instance), its table equals its
//! points run one by one with the engine, a resubmission computes nothing and an
//! overlapping study only its new points, the event stream resumes, a cancellation
//! spares shared jobs, and a study survives SIGKILL of its server.

use std::collections::HashSet;
use std::time::Duration;

use meshdeploy::client::RestClient;
use meshdeploy::store::JobStatus;
use serde_json::{Value, json};

use crate::common::limits::{POLL, WAIT_LIMIT};
use crate::common::postgres::TestDatabase;
use crate::common::process::Serve;
use crate::common::{TestServer, paper_job, start_test_server};

/// A study of the test engine: `scale` x `samples`.
fn test_study(scales: &[f64], samples: &[u64]) -> String {
    json!({
        "name": "scale x samples",
        "base": {"mode": "quick", "samples": 11, "scale": 1.0},
        "axes": [{"path": "scale", "values": scales}, {"path": "samples", "values": samples}],
        "metrics": ["summary.peak_x", "summary.samples"],
        "rank": {"maximize": "summary.peak_x", "subject_to": ["summary.over_2"]}
    })
    .to_string()
}

/// Polls the study until it is no longer running, for at most [`WAIT_LIMIT`].
async fn wait_study(client: &RestClient, id: &str) -> Value {
    match tokio::time::timeout(WAIT_LIMIT, client.wait_for_study(id, |_| {})).await {
        Ok(Ok(study)) => study,
        Ok(Err(e)) => panic!("study {id}: {e}"),
        Err(_) => panic!(
            "study {id} still running after {WAIT_LIMIT:?}: {:?}",
            client.study(id).await
        ),
    }
}

/// The rows of a study's JSON table.
async fn rows(client: &RestClient, id: &str) -> Vec<Value> {
    let table: Value =
        serde_json::from_slice(&client.study_table(id, "json").await.unwrap()).unwrap();
    table["rows"].as_array().unwrap().clone()
}

async fn submit(s: &TestServer, study: &str) -> Value {
    s.rest
        .submit_study(study)
        .await
        .unwrap_or_else(|e| panic!("submitting {study}: {e}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resubmission_computes_nothing_and_an_overlap_only_its_new_points() {
    let s = start_test_server(|_| {}).await;
    let first = submit(&s, &test_study(&[1.0, 2.0, 3.0], &[11, 21])).await;
    assert_eq!(
        (first["points"].as_i64(), first["cached"].as_u64()),
        (Some(6), Some(0))
    );
    let id = first["id"].as_str().unwrap();
    let done = wait_study(&s.rest, id).await;
    assert_eq!(done["state"], "done");
    assert_eq!(
        (done["points"].as_u64(), done["done"].as_u64()),
        (Some(6), Some(6))
    );
    assert_eq!(done["counts"]["succeeded"], 6);
    assert_eq!(s.engine.runs(), 6);
    // The table: peak_x = scale (0.1 (samples - 1))^2, each row its job's.
    let table = rows(&s.rest, id).await;
    assert_eq!(table.len(), 6);
    for (k, row) in table.iter().enumerate() {
        let scale = [1.0, 2.0, 3.0][k / 2];
        let samples: f64 = [11.0, 21.0][k % 2];
        assert_eq!(row["index"], k);
        assert_eq!(row["scale"].as_f64(), Some(scale));
        let want = scale * (0.1 * (samples - 1.0)).powi(2);
        let got = row["summary.peak_x"].as_f64().unwrap();
        assert!(
            (got - want).abs() <= 1e-12 * want,
            "row {k}: {got} vs {want}"
        );
        assert_eq!(row["status"], "succeeded");
        let job = s.rest.job(row["job_id"].as_str().unwrap()).await.unwrap();
        assert_eq!(job.summary.unwrap()["peak_x"], row["summary.peak_x"]);
    }
    // The ranking: the points with over_2 (scale 3) by peak_x, best first.
    let ranked: Vec<u64> = done["ranking"]["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["index"].as_u64().unwrap())
        .collect();
    assert_eq!(ranked, [5, 4]);

    // The same study again: every point from the cache, nothing computed.
    let again = submit(&s, &test_study(&[1.0, 2.0, 3.0], &[11, 21])).await;
    assert_eq!(again["cached"], 6);
    assert_eq!(again["to_compute"], 0);
    let done = wait_study(&s.rest, again["id"].as_str().unwrap()).await;
    assert_eq!(
        (done["done"].as_u64(), done["cached"].as_u64()),
        (Some(6), Some(6))
    );
    assert_eq!(s.engine.runs(), 6, "a resubmitted study computes nothing");
    let again_rows = rows(&s.rest, again["id"].as_str().unwrap()).await;
    assert_eq!(
        again_rows
            .iter()
            .map(|r| r["summary.peak_x"].clone())
            .collect::<Vec<_>>(),
        table
            .iter()
            .map(|r| r["summary.peak_x"].clone())
            .collect::<Vec<_>>()
    );
    // Each cached point is a job of its own: succeeded, cached, named after the study,
    // with the first run's hash and summary.
    for (k, (row, first_row)) in again_rows.iter().zip(&table).enumerate() {
        let job = s.rest.job(row["job_id"].as_str().unwrap()).await.unwrap();
        let first_job = s
            .rest
            .job(first_row["job_id"].as_str().unwrap())
            .await
            .unwrap();
        assert_ne!(job.id, first_job.id);
        assert_eq!(job.status, JobStatus::Succeeded, "point {k}");
        assert!(job.cached && !first_job.cached, "point {k}");
        assert_eq!(
            job.name.as_deref(),
            Some(format!("scale x samples [{k}]").as_str())
        );
        assert_eq!(job.hash, first_job.hash);
        assert_eq!(job.summary, first_job.summary);
    }

    // An overlapping study: scale 2 and 3 are stored, scale 4 is new.
    let overlap = submit(&s, &test_study(&[2.0, 3.0, 4.0], &[11, 21])).await;
    assert_eq!(
        (overlap["cached"].as_u64(), overlap["to_compute"].as_u64()),
        (Some(4), Some(2))
    );
    let done = wait_study(&s.rest, overlap["id"].as_str().unwrap()).await;
    assert_eq!(done["counts"]["succeeded"], 6);
    assert_eq!(done["cached"], 4);
    assert_eq!(s.engine.runs(), 8, "only the two new points are computed");
    assert_eq!(s.metric("meshdeploy_studies_done_total").await, 3.0);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_invalid_study_is_refused_naming_the_point_and_field() {
    let s = start_test_server(|c| c.service.study_limit = 100).await;
    // An invalid point: samples 0 is out of range.
    let (code, problem) = s.post("/v1/studies", test_study(&[1.0], &[11, 0])).await;
    assert_eq!(code, 422, "{problem}");
    assert_eq!(problem["field"], "points[1] (scale=1.0, samples=0)");
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains("samples: must be in 1..=1000000"),
        "{problem}"
    );
    // Over the study limit.
    let scales: Vec<f64> = (0..11).map(f64::from).collect();
    let samples: Vec<u64> = (1..=10).collect();
    let (code, problem) = s.post("/v1/studies", test_study(&scales, &samples)).await;
    assert_eq!(code, 422);
    assert_eq!(problem["field"], "axes");
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains("110 points, more than the limit of 100")
    );
    // Not JSON; a field of the study.
    assert_eq!(s.post("/v1/studies", "{").await.0, 400);
    let (code, problem) = s
        .post(
            "/v1/studies",
            json!({"base": {}, "axes": [{"path": "scale", "values": [1], "steps": 3}]}).to_string(),
        )
        .await;
    assert_eq!(
        (code, problem["field"].as_str()),
        (422, Some("axes[0].steps"))
    );
    // Nothing was stored or computed.
    let (_, list) = s.get("/v1/studies").await;
    assert_eq!(list["studies"].as_array().map(Vec::len), Some(0));
    assert_eq!(s.engine.runs(), 0);
    // A metric that names an object fails the study, naming the metric.
    let study = json!({
        "base": {"mode": "quick", "samples": 11, "scale": 1.0},
        "axes": [{"path": "scale", "values": [1, 2]}],
        "metrics": ["summary"]
    });
    let accepted = submit(&s, &study.to_string()).await;
    let done = wait_study(&s.rest, accepted["id"].as_str().unwrap()).await;
    assert_eq!(done["state"], "failed");
    assert!(
        done["error"]
            .as_str()
            .unwrap()
            .starts_with("metrics[0]: summary is an object"),
        "{done}"
    );
    assert_eq!(s.get("/v1/studies/no-such-study").await.0, 404);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_event_stream_sends_each_row_once_and_resumes_after_last_event_id() {
    let s = start_test_server(|_| {}).await;
    let accepted = submit(&s, &test_study(&[1.0, 2.0, 3.0, 4.0], &[11, 21])).await;
    let id = accepted["id"].as_str().unwrap();
    wait_study(&s.rest, id).await;
    let events = |last: Option<&str>| {
        let mut request = s.raw.get(format!("{}/v1/studies/{id}/events", s.http));
        if let Some(last) = last {
            request = request.header("last-event-id", last);
        }
        async move {
            let text = request.send().await.unwrap().text().await.unwrap();
            parse_sse(&text)
        }
    };
    let all = events(None).await;
    let rows: Vec<&(String, String, Value)> = all.iter().filter(|e| e.0 == "row").collect();
    assert_eq!(rows.len(), 8);
    let indices: HashSet<u64> = rows
        .iter()
        .map(|e| e.2["index"].as_u64().unwrap())
        .collect();
    assert_eq!(indices.len(), 8, "each point once");
    let ids: Vec<i64> = rows.iter().map(|e| e.1.parse().unwrap()).collect();
    assert_eq!(
        ids,
        (1..=8).collect::<Vec<i64>>(),
        "ids number the rows from 1"
    );
    let last = all.last().unwrap();
    assert_eq!(last.0, "done");
    assert_eq!(last.2["done"], 8);
    // Resumed after the fifth: the last three rows, then done.
    let rest = events(Some("5")).await;
    let resumed: Vec<Value> = rest
        .iter()
        .filter(|e| e.0 == "row")
        .map(|e| e.2["index"].clone())
        .collect();
    let expected: Vec<Value> = rows[5..].iter().map(|e| e.2["index"].clone()).collect();
    assert_eq!(resumed, expected);
    assert_eq!(rest.last().unwrap().0, "done");
    let (code, _, _) = s.get_text("/v1/studies/no-such-study/events").await;
    assert_eq!(code, 404);
    // CSV and NDJSON tables.
    let (code, ct, csv) = s
        .get_text(&format!("/v1/studies/{id}/table?format=csv"))
        .await;
    assert_eq!((code, ct.as_str()), (200, "text/csv"));
    assert_eq!(csv.lines().count(), 9, "a header and eight rows");
    let (_, ct, nd) = s
        .get_text(&format!("/v1/studies/{id}/table?format=ndjson"))
        .await;
    assert_eq!(ct, "application/x-ndjson");
    assert_eq!(nd.lines().count(), 8);
    assert_eq!(
        s.get(&format!("/v1/studies/{id}/table?format=xml")).await.0,
        400
    );
    s.stop().await;
}

/// The events of an SSE body: (event, id, data as JSON).
fn parse_sse(text: &str) -> Vec<(String, String, Value)> {
    let mut out = Vec::new();
    for block in text.split("\n\n") {
        let (mut event, mut id, mut data) = (String::new(), String::new(), String::new());
        for line in block.lines() {
            if let Some(v) = line.strip_prefix("event:") {
                event = v.trim().to_string();
            } else if let Some(v) = line.strip_prefix("id:") {
                id = v.trim().to_string();
            } else if let Some(v) = line.strip_prefix("data:") {
                data.push_str(v.trim());
            }
        }
        if !event.is_empty() {
            out.push((
                event,
                id,
                serde_json::from_str(&data).unwrap_or(Value::Null),
            ));
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancelling_a_study_cancels_its_own_jobs_and_spares_shared_ones() {
    let s = start_test_server(|_| {}).await;
    // Gated jobs stay queued or running until the test opens the gate.
    let study = json!({
        "base": {"mode": "gate", "samples": 11, "scale": 1.0},
        "axes": [{"path": "scale", "values": [1, 2, 3, 4]}],
        "metrics": ["summary.peak_x"]
    });
    // A plain job identical to the point scale=2, submitted first: the study attaches.
    let shared = s.submit(&crate::common::job("gate", 11, 2.0)).await;
    let accepted = submit(&s, &study.to_string()).await;
    let id = accepted["id"].as_str().unwrap().to_string();
    // Every point enters the queue (the window is larger than the study).
    let deadline = std::time::Instant::now() + WAIT_LIMIT;
    loop {
        let st = s.rest.study(&id).await.unwrap();
        if st["counts"]["pending"] == 0 {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "{st}");
        tokio::time::sleep(POLL).await;
    }
    let (code, cancelled) = s
        .raw
        .delete(format!("{}/v1/studies/{id}", s.http))
        .send()
        .await
        .map(|r| (r.status().as_u16(), r))
        .unwrap();
    assert_eq!(code, 202);
    let cancelled: Value = cancelled.json().await.unwrap();
    assert_eq!(cancelled["state"], "cancelled");
    // The study's own jobs are cancelled; the shared one is not.
    for row in rows(&s.rest, &id).await {
        let job = row["job_id"].as_str().unwrap();
        let status = s
            .wait_job(job, |j| j.status.is_terminal() || j.id == shared.id)
            .await
            .status;
        if job == shared.id {
            assert!(!status.is_terminal(), "the shared job keeps computing");
        } else {
            assert_eq!(status.as_str(), "cancelled", "row {row}");
        }
    }
    s.engine.open_gate();
    s.wait_status(&shared.id, meshdeploy::store::JobStatus::Succeeded)
        .await;
    // A cancelled study is not cancelled twice.
    let again = s
        .raw
        .delete(format!("{}/v1/studies/{id}", s.http))
        .send()
        .await
        .unwrap();
    assert_eq!(again.status().as_u16(), 409);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_over_grpc_streams_every_row_then_the_study() {
    use meshdeploy::api::grpc::pb;
    let s = start_test_server(|_| {}).await;
    let mut client = pb::meshdeploy_client::MeshdeployClient::connect(s.grpc.clone())
        .await
        .unwrap();
    let study = client
        .submit_study(pb::SubmitStudyRequest {
            study_json: test_study(&[1.0, 3.0], &[11, 21, 31]),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!((study.points, study.state.as_str()), (6, "running"));
    let mut stream = client
        .stream_study(pb::StreamStudyRequest {
            id: study.id.clone(),
            after_seq: 0,
        })
        .await
        .unwrap()
        .into_inner();
    let mut seen = Vec::new();
    let mut done = None;
    while let Some(event) = stream.message().await.unwrap() {
        match event.event.unwrap() {
            pb::study_event::Event::Row(row) => {
                let json: Value = serde_json::from_str(&row.row_json).unwrap();
                assert_eq!(json["index"], row.index);
                assert_eq!(row.status, "succeeded");
                seen.push(row.seq);
            }
            pb::study_event::Event::Done(study) => done = Some(study),
        }
    }
    assert_eq!(seen, (1..=6).collect::<Vec<i64>>());
    let done = done.expect("the stream ends with the study");
    assert_eq!((done.state.as_str(), done.done), ("done", 6));
    let ranking: Value = serde_json::from_str(&done.ranking_json).unwrap();
    assert_eq!(
        ranking["points"].as_array().unwrap().len(),
        3,
        "scale 3 only"
    );
    let got = client
        .get_study(pb::GetStudyRequest {
            id: study.id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got.counts["succeeded"], 6);
    let e = client
        .submit_study(pb::SubmitStudyRequest {
            study_json: test_study(&[1.0], &[0]),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().contains("points[0] (scale=1.0, samples=0)"),
        "{e:?}"
    );
    s.stop().await;
}

/// A study of the paper's 18-bay job over the deployment time and the hinge damping.
fn paper_study() -> String {
    let base: Value = serde_json::from_str(&paper_job(101)).unwrap();
    json!({
        "name": "paper: duration x damping",
        "base": base,
        "axes": [{"path": "motion.three_stage.duration", "values": [60, 100, 180]},
                 {"path": "damping.hinge", "values": [0.0, 0.05]}],
        "metrics": ["summary.peak_driving_force.value", "summary.feasibility.feasible",
                    "summary.evaluation.peak_kinetic_energy.value"]
    })
    .to_string()
}

/// The metrics of each point of `study` run locally with the engine, in point order.
fn local_metrics(study: &str) -> Vec<Vec<Value>> {
    let spec = meshdeploy::engine::study::StudySpec::from_json(study).unwrap();
    spec.points(100, std::path::Path::new("."))
        .unwrap()
        .into_iter()
        .map(|p| {
            let out = meshdeploy::engine::run(&p.spec, &meshdeploy::engine::RunContext::silent())
                .unwrap();
            let summary = serde_json::to_value(&out.summary).unwrap();
            spec.row_values(&summary).unwrap()
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_servers_study_completes_after_restart_with_the_engines_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    let hold = dir.path().join("go");
    let serve = |held: bool| {
        let s = Serve::new(&database)
            .workers(1)
            .log(&dir.path().join(format!("stderr-{held}.log")), "warn");
        if held {
            s.held(&hold).spawn()
        } else {
            s.spawn()
        }
    };
    let mut first = serve(true);
    let study = paper_study();
    let accepted = first.rest.submit_study(&study).await.unwrap();
    let id = accepted["id"].as_str().unwrap().to_string();
    // Killed while a point is running.
    let deadline = std::time::Instant::now() + WAIT_LIMIT;
    loop {
        let st = first.rest.study(&id).await.unwrap();
        if st["counts"]["running"].as_u64() >= Some(1) {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "{st}");
        tokio::time::sleep(POLL).await;
    }
    first.kill();
    std::fs::write(&hold, b"").unwrap();
    let second = serve(false);
    let done = wait_study(&second.rest, &id).await;
    assert_eq!(
        (done["state"].as_str(), done["done"].as_u64()),
        (Some("done"), Some(6))
    );
    assert_eq!(done["counts"]["succeeded"], 6, "{done}");
    // Bit for bit the engine's numbers.
    let table = rows(&second.rest, &id).await;
    let spec = meshdeploy::engine::study::StudySpec::from_json(&study).unwrap();
    let columns = spec.columns();
    for (row, want) in table.iter().zip(local_metrics(&study)) {
        let got: Vec<Value> = columns.iter().map(|c| row[c].clone()).collect();
        assert_eq!(got, want, "row {}", row["index"]);
    }
    drop(second);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_instances_share_a_studys_points_and_its_cache() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let instances: Vec<_> = ["a", "b", "c"]
        .iter()
        .map(|n| {
            Serve::new(&db.server_url())
                .workers(1)
                .log(&dir.path().join(format!("{n}.log")), "warn")
                .spawn()
        })
        .collect();
    let study = paper_study();
    let accepted = instances[0].rest.submit_study(&study).await.unwrap();
    let id = accepted["id"].as_str().unwrap().to_string();
    let done = wait_study(&instances[1].rest, &id).await;
    assert_eq!(done["counts"]["succeeded"], 6, "{done}");
    let mut total = 0.0;
    for i in &instances {
        total += crate::common::metric(&i.rest, "meshdeploy_jobs_computed_total").await;
    }
    assert_eq!(total, 6.0, "each point computed once across the instances");
    // The same study through another instance: all cached; an overlap: only its new
    // points.
    let again = instances[2].rest.submit_study(&study).await.unwrap();
    assert_eq!(again["cached"], 6);
    wait_study(&instances[0].rest, again["id"].as_str().unwrap()).await;
    let mut overlap: Value = serde_json::from_str(&study).unwrap();
    overlap["axes"][0]["values"] = json!([100, 180, 240]);
    let o = instances[1]
        .rest
        .submit_study(&overlap.to_string())
        .await
        .unwrap();
    assert_eq!(
        (o["cached"].as_u64(), o["to_compute"].as_u64()),
        (Some(4), Some(2))
    );
    let done = wait_study(&instances[2].rest, o["id"].as_str().unwrap()).await;
    assert_eq!(done["counts"]["succeeded"], 6);
    let mut total = 0.0;
    for i in &instances {
        total += crate::common::metric(&i.rest, "meshdeploy_jobs_computed_total").await;
    }
    assert_eq!(
        total, 8.0,
        "the resubmission computes nothing, the overlap two points"
    );
    // Every row equals the engine's numbers.
    let spec = meshdeploy::engine::study::StudySpec::from_json(&study).unwrap();
    let columns = spec.columns();
    let table = rows(&instances[0].rest, &id).await;
    for (row, want) in table.iter().zip(local_metrics(&study)) {
        let got: Vec<Value> = columns.iter().map(|c| row[c].clone()).collect();
        assert_eq!(got, want, "row {}", row["index"]);
    }
    drop(instances);
    tokio::time::sleep(Duration::from_millis(100)).await;
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn study_through_a_server_writes_the_table_of_a_local_run() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    let server = Serve::new(&database)
        .workers(2)
        .log(&dir.path().join("stderr.log"), "warn")
        .spawn();
    let file = dir.path().join("study.json");
    std::fs::write(&file, paper_study()).unwrap();
    let exe = env!("CARGO_BIN_EXE_meshdeploy");
    let run = |extra: &[&str], out: &str| {
        let output = std::process::Command::new(exe)
            .arg("study")
            .arg(&file)
            .args(extra)
            .args(["--quiet", "--out"])
            .arg(dir.path().join(out))
            .output()
            .unwrap();
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        let mut reader = csv::Reader::from_path(dir.path().join(out)).unwrap();
        let header = reader.headers().unwrap().clone();
        let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        (
            header,
            rows,
            String::from_utf8_lossy(&output.stderr).into_owned(),
        )
    };
    let url = server.rest.base().to_string();
    let (h_remote, remote, stderr) = run(&["--server", url.trim_end_matches('/')], "remote.csv");
    let (h_local, local, _) = run(&[], "local.csv");
    assert_eq!(h_remote, h_local);
    let job_id = h_local.iter().position(|h| h == "job_id").unwrap();
    assert_eq!(remote.len(), 6);
    for (r, l) in remote.iter().zip(&local) {
        for (k, (a, b)) in r.iter().zip(l.iter()).enumerate() {
            if k == job_id {
                assert!(
                    !a.is_empty() && b.is_empty(),
                    "a server's row names its job"
                );
            } else {
                assert_eq!(a, b, "column {}", &h_local[k]);
            }
        }
    }
    assert!(stderr.contains("6 points"), "{stderr}");
    drop(server);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_frontier_agrees_with_a_dense_grid_to_its_tolerance() {
    let s = start_test_server(|_| {}).await;
    let study = |scale: Value, frontier: bool| {
        let mut v = json!({
            "base": {"mode": "quick", "samples": 11, "scale": 1.0},
            "axes": [{"path": "scale", "range": [0.5, 4.5], "steps": 5},
                     {"path": "samples", "values": [11, 21]}],
            "metrics": ["summary.over_2"]
        });
        v["axes"][0] = scale;
        if frontier {
            v["frontier"] = json!({"axis": "scale", "metric": "summary.over_2", "tolerance": 0.1});
        }
        v.to_string()
    };
    // over_2 = (scale > 2): the flip lies between 1.5 and 2.5 on the grid, so four rounds
    // of bisection (1 / 2^4 < 0.1) on each of the two lines.
    let accepted = submit(
        &s,
        &study(
            json!({"path": "scale", "range": [0.5, 4.5], "steps": 5}),
            true,
        ),
    )
    .await;
    let done = wait_study(&s.rest, accepted["id"].as_str().unwrap()).await;
    assert_eq!(done["state"], "done", "{done}");
    assert_eq!(done["points"], 10 + 2 * 4, "{done}");
    let table = rows(&s.rest, accepted["id"].as_str().unwrap()).await;
    assert_eq!(table.iter().filter(|r| r["kind"] == "frontier").count(), 8);
    // The dense grid: 0.5 to 4.5 in steps of 0.05 (81 values) on the same lines.
    let dense = submit(
        &s,
        &study(
            json!({"path": "scale", "range": [0.5, 4.5], "steps": 81}),
            false,
        ),
    )
    .await;
    wait_study(&s.rest, dense["id"].as_str().unwrap()).await;
    let dense_rows = rows(&s.rest, dense["id"].as_str().unwrap()).await;
    let lines = done["frontier"]["lines"].as_array().unwrap();
    assert_eq!(lines.len(), 2);
    for line in lines {
        let crossings = line["crossings"].as_array().unwrap();
        assert_eq!(crossings.len(), 1, "{line}");
        let c = &crossings[0];
        assert_eq!(
            (
                c["from"].as_bool(),
                c["to"].as_bool(),
                c["converged"].as_bool()
            ),
            (Some(false), Some(true), Some(true))
        );
        let (below, above, estimate) = (
            c["below"].as_f64().unwrap(),
            c["above"].as_f64().unwrap(),
            c["estimate"].as_f64().unwrap(),
        );
        assert!(above - below <= 0.1, "{c}");
        // The dense grid's last false and first true value on this line.
        let samples = line["fixed"][1].clone();
        let on_line: Vec<&Value> = dense_rows
            .iter()
            .filter(|r| r["samples"] == samples)
            .collect();
        let last_false = on_line
            .iter()
            .filter(|r| r["summary.over_2"] == false)
            .map(|r| r["scale"].as_f64().unwrap())
            .fold(f64::MIN, f64::max);
        let first_true = on_line
            .iter()
            .filter(|r| r["summary.over_2"] == true)
            .map(|r| r["scale"].as_f64().unwrap())
            .fold(f64::MAX, f64::min);
        assert!(
            (first_true - last_false - 0.05).abs() < 1e-9,
            "one dense step: {last_false}..{first_true}"
        );
        // Both brackets hold the flip at 2: the estimate within the tolerance of the
        // dense grid's bracket.
        assert!(
            estimate >= last_false - 0.1 && estimate <= first_true + 0.1,
            "{estimate} vs {last_false}..{first_true}"
        );
        assert!(below <= 2.0 && above > 2.0, "{c}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tenants_study_is_its_own_and_uses_its_own_cache() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    let key = |tenant: &str| {
        crate::auth::keys(
            &database,
            &["create", "--tenant", tenant, "--scope", "submit,read"],
        )
    };
    let (a, b) = (key("a"), key("b"));
    let server = Serve::new(&database)
        .workers(2)
        .option("--auth", "required")
        .log(&dir.path().join("stderr.log"), "warn")
        .spawn();
    let rest = |token: &str| {
        RestClient::new(&server.http)
            .unwrap()
            .with_token(token)
            .with_poll_interval(POLL)
    };
    let study = paper_study();
    let accepted = rest(&a).submit_study(&study).await.unwrap();
    let id = accepted["id"].as_str().unwrap().to_string();
    assert_eq!(wait_study(&rest(&a), &id).await["counts"]["succeeded"], 6);
    // Tenant b: a's study is not found, on every path, like one that does not exist.
    for path in ["", "/table", "/events"] {
        let code = |study: String| {
            let url = format!("{}/v1/studies/{study}{path}", server.http);
            let token = b.clone();
            async move {
                crate::common::raw_http()
                    .get(url)
                    .bearer_auth(token)
                    .send()
                    .await
                    .unwrap()
                    .status()
                    .as_u16()
            }
        };
        assert_eq!(code(id.clone()).await, 404, "{path}");
        assert_eq!(code("no-such-study".into()).await, 404, "{path}");
    }
    let listed = crate::common::raw_http()
        .get(format!("{}/v1/studies", server.http))
        .bearer_auth(&b)
        .send()
        .await
        .unwrap()
        .json::<Value>()
        .await
        .unwrap();
    assert_eq!(listed["studies"].as_array().map(Vec::len), Some(0));
    // The same study of tenant b is computed for b: none of a's results is b's cache hit.
    let theirs = rest(&b).submit_study(&study).await.unwrap();
    assert_eq!(theirs["cached"], 0);
    let done = wait_study(&rest(&b), theirs["id"].as_str().unwrap()).await;
    assert_eq!(
        (
            done["counts"]["succeeded"].as_u64(),
            done["cached"].as_u64()
        ),
        (Some(6), Some(0))
    );
    // And tenant a's own resubmission is all cached.
    assert_eq!(rest(&a).submit_study(&study).await.unwrap()["cached"], 6);
    drop(server);
}
