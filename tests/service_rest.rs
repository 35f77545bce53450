//! REST API against a real server (ephemeral ports, temporary SQLite) with the test
//! engine: caching and attachment proved by the metrics, SSE order, cancellation, queue
//! limit, time limit, bad input, listing, batches, and the operational endpoints.

mod service_common;

use std::collections::HashSet;

use serde_json::{Value, json};
use service_common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn second_identical_submission_is_a_cache_hit_without_computation() {
    let s = start_test_server(|_| {}).await;
    let first = s.submit(&job("quick", 20, 2.0)).await;
    assert_eq!(first["cached"], false);
    assert_eq!(first["attached"], false);
    let id = first["id"].as_str().unwrap();
    let done = s.wait_status(id, "succeeded").await;
    assert_eq!(done["samples"], 20);
    // peak_x = 2 * (0.1 * 19)^2 = 7.22
    assert!((done["summary"]["peak_x"].as_f64().unwrap() - 7.22).abs() < 1e-12);
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_cache_hits_total").await, 0.0);

    // Same parameters, different key order, spelling and name: same hash, a cache hit.
    let again = s
        .submit(r#"{"scale": 2e0, "samples": 20, "mode": "quick", "name": "other label"}"#)
        .await;
    assert_eq!(again["cached"], true);
    assert_eq!(again["status"], "succeeded");
    assert_eq!(again["hash"], first["hash"]);
    assert_ne!(again["id"], first["id"]);
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_cache_hits_total").await, 1.0);
    assert_eq!(s.engine.runs(), 1);

    // The result is stored by hash.
    let (code, result) = s
        .get(&format!("/v1/results/{}", first["hash"].as_str().unwrap()))
        .await;
    assert_eq!(code, 200);
    assert_eq!(result["samples"], 20);
    assert_eq!(
        result["series"]["x"][19].as_f64().unwrap(),
        2.0 * (0.1f64 * 19.0).powi(2)
    );
    // A different scale is a different job.
    let other = s.submit(&job("quick", 20, 2.5)).await;
    assert_eq!(other["cached"], false);
    assert_ne!(other["hash"], first["hash"]);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_identical_submissions_compute_once() {
    let s = start_test_server(|_| {}).await;
    let body = job("gate", 50, 1.0);
    let first = s.submit(&body).await;
    let id = first["id"].as_str().unwrap().to_string();
    s.wait_status(&id, "running").await;
    let mut handles = Vec::new();
    for _ in 0..8 {
        let client = s.client.clone();
        let url = format!("{}/v1/jobs", s.http);
        let body = body.clone();
        handles.push(tokio::spawn(async move {
            let res = client.post(url).body(body).send().await.unwrap();
            assert_eq!(res.status().as_u16(), 202);
            res.json::<Value>().await.unwrap()
        }));
    }
    for h in handles {
        let answer = h.await.unwrap();
        assert_eq!(
            answer["id"].as_str().unwrap(),
            id,
            "attached to the running job"
        );
        assert_eq!(answer["attached"], true);
        assert_eq!(answer["cached"], false);
    }
    assert_eq!(s.metric("meshdeploy_jobs_attached_total").await, 8.0);
    s.engine.open_gate();
    s.wait_status(&id, "succeeded").await;
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.engine.runs(), 1);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sse_delivers_every_sample_once_in_order() {
    let s = start_test_server(|_| {}).await;
    let n = 1234;
    let submitted = s.submit(&job("gate", n, 3.0)).await;
    let id = submitted["id"].as_str().unwrap().to_string();
    // Subscribe before the job can finish, so progress events precede the chunks: the
    // gate holds the job until the stream's first event (its status) has arrived. (Opening
    // it once the job ran, with the request still in flight, let the job finish before the
    // subscription, and the stream then held no progress event.)
    let url = format!("{}/v1/jobs/{id}/events?chunk_rows=100", s.http);
    let mut res = s.client.get(url).send().await.unwrap();
    let mut bytes = res.chunk().await.unwrap().expect("a first event").to_vec();
    s.wait_status(&id, "running").await;
    s.engine.open_gate();
    while let Some(chunk) = res.chunk().await.unwrap() {
        bytes.extend_from_slice(&chunk);
    }
    let body = String::from_utf8(bytes).unwrap();
    let events = sse_events(&body);
    let kinds: Vec<&str> = events.iter().map(|(e, _)| e.as_str()).collect();
    assert!(kinds.contains(&"progress"), "{kinds:?}");
    assert_eq!(*kinds.last().unwrap(), "done");
    let first_series = kinds.iter().position(|k| *k == "series").unwrap();
    assert!(kinds[..first_series].iter().all(|k| *k == "progress"));
    let mut t = Vec::new();
    let mut x = Vec::new();
    let mut even = Vec::new();
    for (event, data) in &events {
        if event == "series" {
            let chunk: Value = serde_json::from_str(data).unwrap();
            assert_eq!(
                chunk["offset"].as_u64().unwrap() as usize,
                t.len(),
                "contiguous chunks"
            );
            assert!(chunk["rows"].as_u64().unwrap() <= 100);
            t.extend(
                chunk["series"]["t"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap()),
            );
            x.extend(
                chunk["series"]["x"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap()),
            );
            even.extend(
                chunk["series"]["even"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_bool().unwrap()),
            );
        }
    }
    let expected = expected_series(n, 3.0);
    assert_eq!(t.len(), n);
    assert_eq!(
        t,
        expected.f64("t").unwrap(),
        "every sample exactly once, in order"
    );
    assert_eq!(x, expected.f64("x").unwrap());
    assert_eq!(even.iter().filter(|b| **b).count(), n.div_ceil(2));
    let done: Value = serde_json::from_str(&events.last().unwrap().1).unwrap();
    assert_eq!(done["status"], "succeeded");
    assert_eq!(done["summary"]["samples"], n);

    // The series endpoint in its three formats agrees with the stream.
    let (code, ct, json_text) = s.get_text(&format!("/v1/jobs/{id}/series")).await;
    assert_eq!((code, ct.as_str()), (200, "application/json"));
    let v: Value = serde_json::from_str(&json_text).unwrap();
    assert_eq!(v["t"].as_array().unwrap().len(), n);
    assert_eq!(v["x"][n - 1].as_f64().unwrap(), x[n - 1]);
    let (_, ct, csv) = s
        .get_text(&format!("/v1/jobs/{id}/series?format=csv"))
        .await;
    assert_eq!(ct, "text/csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "t,x,even");
    assert_eq!(lines.len(), n + 1);
    let row: Vec<&str> = lines[11].split(',').collect();
    assert_eq!(row[0].parse::<f64>().unwrap(), t[10]);
    assert_eq!(row[1].parse::<f64>().unwrap(), x[10]);
    assert_eq!(row[2], "true");
    let res = s
        .client
        .get(format!("{}/v1/jobs/{id}/series", s.http))
        .header("accept", "application/x-ndjson")
        .send()
        .await
        .unwrap();
    let nd = res.text().await.unwrap();
    let rows: Vec<Value> = nd
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), n);
    assert_eq!(rows[7]["x"].as_f64().unwrap(), x[7]);
    assert_eq!(rows[7]["even"], false);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn large_series_is_gzipped_when_asked() {
    let s = start_test_server(|_| {}).await;
    let id = s.submit(&job("quick", 5000, 1.0)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    s.wait_status(&id, "succeeded").await;
    let res = s
        .client
        .get(format!("{}/v1/jobs/{id}/series", s.http))
        .header("accept-encoding", "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(res.headers()["content-encoding"], "gzip");
    let compressed = res.bytes().await.unwrap().len();
    let (_, _, plain) = s.get_text(&format!("/v1/jobs/{id}/series")).await;
    assert!(
        compressed * 2 < plain.len(),
        "{compressed} vs {}",
        plain.len()
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancellation_of_running_and_queued_jobs() {
    let s = start_test_server(|c| c.service.workers = 1).await;
    let running = s.submit(&job("spin", 10, 1.0)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    // The engine's progress report reaches the store through the heartbeat.
    let progress = s
        .wait_job(&running, |j| j["progress"]["phase"] == "time_series")
        .await;
    assert_eq!(progress["status"], "running");
    assert_eq!(progress["progress"]["fraction"], 0.5);
    let queued = s.submit(&job("quick", 10, 9.0)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(
        s.get(&format!("/v1/jobs/{queued}")).await.1["status"],
        "queued"
    );

    let res = s
        .client
        .delete(format!("{}/v1/jobs/{queued}", s.http))
        .send()
        .await
        .unwrap();
    assert_eq!(res.status().as_u16(), 202);
    let body: Value = res.json().await.unwrap();
    assert_eq!(
        body["status"], "cancelled",
        "a queued job is cancelled at once"
    );

    let res = s
        .client
        .delete(format!("{}/v1/jobs/{running}", s.http))
        .send()
        .await
        .unwrap();
    assert_eq!(res.status().as_u16(), 202);
    let done = s.wait_status(&running, "cancelled").await;
    assert_eq!(done["error"], "cancelled by request");
    assert_eq!(
        s.engine
            .cancels_seen
            .load(std::sync::atomic::Ordering::SeqCst),
        1
    );
    // The cancelled queued job was never run: the only run is the spinning one.
    assert_eq!(s.engine.runs(), 1);
    assert_eq!(s.metric("meshdeploy_jobs{status=\"cancelled\"}").await, 2.0);
    // The events of a cancelled job end with a `cancelled` event.
    let (_, _, body) = s.get_text(&format!("/v1/jobs/{running}/events")).await;
    let events = sse_events(&body);
    assert_eq!(events.last().unwrap().0, "cancelled");
    // The series of a cancelled job is a 409 problem.
    let (code, ct, _) = s.get_text(&format!("/v1/jobs/{running}/series")).await;
    assert_eq!((code, ct.as_str()), (409, "application/problem+json"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_queue_is_refused_with_retry_hint() {
    let s = start_test_server(|c| {
        c.service.workers = 1;
        c.service.queue_limit = 2;
    })
    .await;
    let a = s.submit(&job("gate", 5, 1.0)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    s.wait_status(&a, "running").await;
    s.submit(&job("gate", 5, 2.0)).await;
    let res = s
        .client
        .post(format!("{}/v1/jobs", s.http))
        .body(job("gate", 5, 3.0))
        .send()
        .await
        .unwrap();
    assert_eq!(res.status().as_u16(), 429);
    assert_eq!(res.headers()["retry-after"], "5");
    assert_eq!(res.headers()["content-type"], "application/problem+json");
    let p: Value = res.json().await.unwrap();
    assert_eq!(p["status"], 429);
    assert_eq!(p["type"], "urn:meshdeploy:problem:queue-full");
    // An identical job attaches and a cached one answers even with the queue full.
    let attached = s.submit(&job("gate", 5, 1.0)).await;
    assert_eq!(attached["id"].as_str().unwrap(), a);
    // A batch of two does not fit either.
    let (code, _) = s
        .post(
            "/v1/batches",
            format!("[{}, {}]", job("quick", 1, 1.0), job("quick", 2, 1.0)),
        )
        .await;
    assert_eq!(code, 429);
    s.engine.open_gate();
    s.wait_status(&a, "succeeded").await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn per_job_time_limit_fails_the_job() {
    let s =
        start_test_server(|c| c.service.job_timeout = std::time::Duration::from_millis(300)).await;
    let id = s.submit(&job("spin", 3, 1.0)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    let done = s.wait_status(&id, "failed").await;
    assert_eq!(done["error"], "exceeded the time limit of 0.300 s");
    assert_eq!(
        s.engine
            .cancels_seen
            .load(std::sync::atomic::Ordering::SeqCst),
        1
    );
    assert_eq!(
        s.metric("meshdeploy_jobs_finished_total{outcome=\"failed\"}")
            .await,
        1.0
    );
    // An engine failure is a failed job with the engine's message.
    let id = s.submit(&job("fail", 3, 1.0)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(
        s.wait_status(&id, "failed").await["error"],
        "deliberate failure"
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_a_clear_problem_and_the_server_keeps_serving() {
    let s = start_test_server(|_| {}).await;
    let cases: Vec<(String, u16, &str, Option<&str>)> = vec![
        ("{\"mode\": \"quick\", ".into(), 400, "malformed-json", None),
        (
            "{\"mode\": NaN, \"samples\": 3}".into(),
            400,
            "malformed-json",
            None,
        ),
        (
            json!({"mode": "quick", "samples": "many"}).to_string(),
            422,
            "invalid-job",
            Some("samples"),
        ),
        (
            json!({"mode": "quick", "samples": 0}).to_string(),
            422,
            "invalid-job",
            Some("samples"),
        ),
        (
            json!({"mode": "quick", "samples": 3, "colour": 1}).to_string(),
            422,
            "invalid-job",
            None,
        ),
        (
            json!({"mode": "warp", "samples": 3}).to_string(),
            422,
            "invalid-job",
            Some("mode"),
        ),
        ("x".repeat(70 * 1024), 413, "body-too-large", None),
    ];
    for (body, status, kind, field) in cases {
        let res = s
            .client
            .post(format!("{}/v1/jobs", s.http))
            .body(body.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(
            res.status().as_u16(),
            status,
            "{}",
            &body[..body.len().min(60)]
        );
        assert_eq!(res.headers()["content-type"], "application/problem+json");
        let p: Value = res.json().await.unwrap();
        assert_eq!(p["type"], format!("urn:meshdeploy:problem:{kind}"));
        assert_eq!(p["status"], status);
        if let Some(f) = field {
            assert_eq!(p["field"], f);
            assert!(
                p["detail"].as_str().unwrap().starts_with(&format!("{f}: ")),
                "{p}"
            );
        }
    }
    // Invalid UTF-8.
    let res = s
        .client
        .post(format!("{}/v1/jobs", s.http))
        .body(vec![0xff, 0xfe, b'{'])
        .send()
        .await
        .unwrap();
    assert_eq!(res.status().as_u16(), 400);
    // A batch names the failing job and queues nothing.
    let (code, p) = s
        .post(
            "/v1/batches",
            format!(
                "[{}, {}]",
                job("quick", 1, 1.0),
                json!({"mode": "quick", "samples": -1})
            ),
        )
        .await;
    assert_eq!(code, 422);
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .starts_with("jobs[1].samples: "),
        "{p}"
    );
    assert_eq!(s.metric("meshdeploy_jobs_submitted_total").await, 0.0);
    // Unknown ids and routes.
    for path in [
        "/v1/jobs/no-such-job",
        "/v1/jobs/no-such-job/series",
        "/v1/jobs/no-such-job/events",
        "/v1/results/abc",
        "/v1/batches/none",
        "/nowhere",
    ] {
        let (code, p) = s.get(path).await;
        assert_eq!(code, 404, "{path}");
        assert_eq!(p["type"], "urn:meshdeploy:problem:not-found");
    }
    let (code, p) = s.get("/v1/jobs?status=exploded").await;
    assert_eq!((code, p["field"].as_str()), (422, Some("status")));
    for path in ["/v1/jobs?limit=-1", "/v1/jobs/x/events?chunk_rows=many"] {
        let (code, p) = s.get(path).await;
        assert_eq!(
            (code, p["type"].as_str()),
            (400, Some("urn:meshdeploy:problem:bad-query")),
            "{path}"
        );
    }
    let (code, p) = s.get("/v1/jobs?limit=0").await;
    assert_eq!((code, p["field"].as_str()), (422, Some("limit")));
    let (code, p) = s.get("/v1/jobs?cursor=xyz").await;
    assert_eq!((code, p["field"].as_str()), (422, Some("cursor")));
    // Still serving.
    let id = s.submit(&job("quick", 4, 1.0)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(s.wait_status(&id, "succeeded").await["samples"], 4);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batches_listing_and_cursor_pages() {
    let s = start_test_server(|_| {}).await;
    let jobs: Vec<Value> = (1..=5)
        .map(|k| serde_json::from_str(&job("quick", k, 1.0)).unwrap())
        .collect();
    let (code, batch) = s
        .post("/v1/batches", json!({"jobs": jobs}).to_string())
        .await;
    assert_eq!(code, 202);
    let batch_id = batch["batch_id"].as_str().unwrap().to_string();
    let ids: Vec<String> = batch["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids.len(), 5);
    for id in &ids {
        s.wait_status(id, "succeeded").await;
    }
    let (_, b) = s.get(&format!("/v1/batches/{batch_id}")).await;
    let samples: Vec<i64> = b["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["samples"].as_i64().unwrap())
        .collect();
    assert_eq!(samples, vec![1, 2, 3, 4, 5], "batch order kept");
    // Pages of 2, newest first, covering all 5 exactly once.
    let mut seen = Vec::new();
    let mut cursor = String::new();
    loop {
        let (code, page) = s
            .get(&format!(
                "/v1/jobs?limit=2&status=succeeded&cursor={cursor}"
            ))
            .await;
        assert_eq!(code, 200);
        seen.extend(
            page["jobs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|j| j["id"].as_str().unwrap().to_string()),
        );
        match page["next_cursor"].as_str() {
            Some(c) => cursor = c.to_string(),
            None => break,
        }
    }
    let mut expected = ids.clone();
    expected.reverse();
    assert_eq!(seen, expected);
    assert_eq!(seen.iter().collect::<HashSet<_>>().len(), 5);
    let (_, page) = s.get("/v1/jobs?status=queued").await;
    assert_eq!(page["jobs"].as_array().unwrap().len(), 0);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn operational_endpoints() {
    let s = start_test_server(|_| {}).await;
    assert_eq!(s.get_text("/healthz").await.0, 200);
    assert_eq!(s.get_text("/readyz").await.0, 200);
    let (code, doc) = s.get("/openapi.json").await;
    assert_eq!(code, 200);
    for path in [
        "/v1/jobs",
        "/v1/jobs/{id}",
        "/v1/jobs/{id}/series",
        "/v1/jobs/{id}/events",
        "/v1/batches",
        "/v1/results/{hash}",
        "/metrics",
    ] {
        assert!(
            doc["paths"][path].is_object(),
            "{path} missing from the OpenAPI document"
        );
    }
    assert!(doc["components"]["schemas"]["Problem"].is_object());
    // Request ids: made when absent, echoed when given.
    let res = s
        .client
        .get(format!("{}/healthz", s.http))
        .header("x-request-id", "abc-123")
        .send()
        .await
        .unwrap();
    assert_eq!(res.headers()["x-request-id"], "abc-123");
    let res = s
        .client
        .get(format!("{}/healthz", s.http))
        .send()
        .await
        .unwrap();
    assert_eq!(res.headers()["x-request-id"].to_str().unwrap().len(), 36);
    let (_, _, metrics) = s.get_text("/metrics").await;
    for name in [
        "meshdeploy_jobs_computed_total",
        "meshdeploy_cache_hits_total",
        "meshdeploy_queue_depth",
        "meshdeploy_jobs{status=\"queued\"}",
    ] {
        assert_eq!(metric_value(&metrics, name), Some(0.0), "{name}");
    }
    assert!(metrics.contains("meshdeploy_job_duration_seconds_bucket"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_on_postgresql_caches_attaches_and_cancels() {
    use meshdeploy::store::PostgresStore;
    // In CI (`CI` set) the database is required: never skip silently there.
    let Ok(url) = std::env::var("MESHDEPLOY_TEST_DATABASE_URL") else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must set MESHDEPLOY_TEST_DATABASE_URL (see .ci/run)"
        );
        eprintln!("MESHDEPLOY_TEST_DATABASE_URL not set: PostgreSQL server test skipped");
        return;
    };
    // A schema of this test's own, created and migrated, then named in the server's URL.
    let schema = format!("meshdeploy_test_{}", uuid::Uuid::new_v4().simple());
    PostgresStore::connect(&url, Some(&schema)).await.unwrap();
    let sep = if url.contains('?') { '&' } else { '?' };
    let database = format!("{url}{sep}options[search_path]={schema}");
    let s = start_test_server(|c| c.database = database.clone()).await;
    let first = s.submit(&job("gate", 30, 4.0)).await;
    let id = first["id"].as_str().unwrap().to_string();
    s.wait_status(&id, "running").await;
    let attached = s.submit(&job("gate", 30, 4.0)).await;
    assert_eq!(
        (attached["id"].as_str(), attached["attached"].as_bool()),
        (Some(id.as_str()), Some(true))
    );
    s.engine.open_gate();
    assert_eq!(s.wait_status(&id, "succeeded").await["samples"], 30);
    let hit = s.submit(&job("gate", 30, 4.0)).await;
    assert_eq!(hit["cached"], true);
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_cache_hits_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_jobs{status=\"succeeded\"}").await, 2.0);
    let spin = s.submit(&job("spin", 2, 1.0)).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    s.wait_status(&spin, "running").await;
    s.client
        .delete(format!("{}/v1/jobs/{spin}", s.http))
        .send()
        .await
        .unwrap();
    assert_eq!(
        s.wait_status(&spin, "cancelled").await["error"],
        "cancelled by request"
    );
    let (_, series) = s.get(&format!("/v1/jobs/{id}/series")).await;
    assert_eq!(
        series["x"][29].as_f64().unwrap(),
        4.0 * (0.1f64 * 29.0).powi(2)
    );
    s.stop().await;
    // The jobs were in the test's schema, not in the default one.
    let store = PostgresStore::connect(&url, Some(&schema)).await.unwrap();
    use meshdeploy::store::Store;
    assert_eq!(store.list_jobs(None, None, 100).await.unwrap().len(), 3);
    PostgresStore::drop_schema(&url, &schema).await.unwrap();
}
