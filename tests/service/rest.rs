//! REST API against a real server (ephemeral ports, temporary SQLite) with the test
//! engine: caching and attachment proved by the metrics, SSE order, cancellation, queue
//! limit, time limit, bad input, listing, batches, and the operational endpoints.

use std::collections::HashSet;

use crate::common::*;
use meshdeploy::client::{Event, ListQuery, SeriesFormat};
use meshdeploy::store::JobStatus;
use serde_json::{Value, json};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn second_identical_submission_is_a_cache_hit_without_computation() {
    let s = start_test_server(|_| {}).await;
    let first = s.submit(&job("quick", 20, 2.0)).await;
    assert!(!first.cached);
    assert_eq!(first.attached, Some(false));
    let id = &first.id;
    let done = s.wait_status(id, JobStatus::Succeeded).await;
    assert_eq!(done.samples, Some(20));
    // peak_x = 2 * (0.1 * 19)^2 = 7.22
    assert!((done.summary.unwrap()["peak_x"].as_f64().unwrap() - 7.22).abs() < 1e-12);
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_cache_hits_total").await, 0.0);

    // Same parameters, different key order, spelling and name: same hash, a cache hit.
    let again = s
        .submit(r#"{"scale": 2e0, "samples": 20, "mode": "quick", "name": "other label"}"#)
        .await;
    assert!(again.cached);
    assert_eq!(again.status, JobStatus::Succeeded);
    assert_eq!(again.hash, first.hash);
    assert_ne!(again.id, first.id);
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_cache_hits_total").await, 1.0);
    assert_eq!(s.engine.runs(), 1);

    // The result is stored by hash.
    let result = s.rest.result(&first.hash).await.unwrap();
    assert_eq!(result.hash, first.hash);
    assert_eq!(result.samples, 20);
    assert_eq!(
        result.series.f64("x").unwrap()[19],
        2.0 * (0.1f64 * 19.0).powi(2)
    );
    // A different scale is a different job.
    let other = s.submit(&job("quick", 20, 2.5)).await;
    assert!(!other.cached);
    assert_ne!(other.hash, first.hash);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_identical_submissions_compute_once() {
    let s = start_test_server(|_| {}).await;
    let body = job("gate", 50, 1.0);
    let id = s.submit(&body).await.id;
    s.wait_status(&id, JobStatus::Running).await;
    let mut handles = Vec::new();
    for _ in 0..8 {
        let client = s.rest.clone();
        let body = body.clone();
        handles.push(tokio::spawn(
            async move { client.submit(&body).await.unwrap() },
        ));
    }
    for h in handles {
        let answer = h.await.unwrap();
        assert_eq!(answer.id, id, "attached to the running job");
        assert_eq!(answer.attached, Some(true));
        assert!(!answer.cached);
    }
    assert_eq!(s.metric("meshdeploy_jobs_attached_total").await, 8.0);
    s.engine.open_gate();
    s.wait_status(&id, JobStatus::Succeeded).await;
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.engine.runs(), 1);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sse_delivers_every_sample_once_in_order() {
    let s = start_test_server(|_| {}).await;
    let n = 1234;
    let id = s.submit(&job("gate", n, 3.0)).await.id;
    // Subscribe before the job can finish, so progress events precede the chunks: the
    // gate holds the job until the stream's first event (its status) has arrived, so the
    // job cannot finish before the subscription.
    let mut events = s.rest.events(&id, Some(100)).await.unwrap();
    let first = events.next().await.expect("a first event").unwrap();
    s.wait_status(&id, JobStatus::Running).await;
    s.engine.open_gate();
    let mut kinds = vec![first.name()];
    let mut t = Vec::new();
    let mut x = Vec::new();
    let mut even = Vec::new();
    let mut done = None;
    while let Some(event) = events.next().await {
        let event = event.unwrap();
        kinds.push(event.name());
        match event {
            Event::Series(chunk) => {
                assert_eq!(chunk.offset, t.len(), "contiguous chunks");
                assert!(chunk.rows <= 100);
                assert_eq!(chunk.series.len(), chunk.rows);
                t.extend_from_slice(chunk.series.f64("t").unwrap());
                x.extend_from_slice(chunk.series.f64("x").unwrap());
                match chunk.series.column("even") {
                    Some(meshdeploy::engine::output::Column::Bool(v)) => even.extend_from_slice(v),
                    other => panic!("even: {other:?}"),
                }
            }
            Event::Done(job) => done = Some(job),
            _ => {}
        }
    }
    assert!(kinds.contains(&"progress"), "{kinds:?}");
    assert_eq!(*kinds.last().unwrap(), "done");
    let first_series = kinds.iter().position(|k| *k == "series").unwrap();
    assert!(kinds[..first_series].iter().all(|k| *k == "progress"));
    let expected = expected_series(n, 3.0);
    assert_eq!(t.len(), n);
    assert_eq!(
        t,
        expected.f64("t").unwrap(),
        "every sample exactly once, in order"
    );
    assert_eq!(x, expected.f64("x").unwrap());
    assert_eq!(even.iter().filter(|b| **b).count(), n.div_ceil(2));
    let done = done.unwrap();
    assert_eq!(done.status, JobStatus::Succeeded);
    assert_eq!(done.summary.unwrap()["samples"], n);

    // The series endpoint in its three formats agrees with the stream.
    let (code, ct, _) = s.get_text(&format!("/v1/jobs/{id}/series")).await;
    assert_eq!((code, ct.as_str()), (200, "application/json"));
    let series = s.rest.series(&id).await.unwrap();
    assert_eq!(series.len(), n);
    assert_eq!(series.f64("t").unwrap(), t);
    assert_eq!(series.f64("x").unwrap()[n - 1], x[n - 1]);
    let (_, ct, _) = s
        .get_text(&format!("/v1/jobs/{id}/series?format=csv"))
        .await;
    assert_eq!(ct, "text/csv");
    let csv = s.rest.series_text(&id, SeriesFormat::Csv).await.unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "t,x,even");
    assert_eq!(lines.len(), n + 1);
    let row: Vec<&str> = lines[11].split(',').collect();
    assert_eq!(row[0].parse::<f64>().unwrap(), t[10]);
    assert_eq!(row[1].parse::<f64>().unwrap(), x[10]);
    assert_eq!(row[2], "true");
    // NDJSON, asked for by the query and by the Accept header alike.
    let res = s
        .raw
        .get(format!("{}/v1/jobs/{id}/series", s.http))
        .header("accept", "application/x-ndjson")
        .send()
        .await
        .unwrap();
    let by_accept = res.text().await.unwrap();
    let nd = s.rest.series_text(&id, SeriesFormat::Ndjson).await.unwrap();
    assert_eq!(nd, by_accept);
    let rows: Vec<Value> = nd
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), n);
    assert_eq!(rows[7]["x"].as_f64().unwrap(), x[7]);
    assert_eq!(rows[7]["even"], false);

    // Every event has an id, the rows sent up to it; a stream resumed with the last id it
    // saw (`Last-Event-ID`) sends the rest of the series only.
    let sse = |last: Option<&str>| {
        let mut request = s
            .raw
            .get(format!("{}/v1/jobs/{id}/events?chunk_rows=100", s.http));
        if let Some(last) = last {
            request = request.header("last-event-id", last);
        }
        async move {
            let res = request.send().await.unwrap();
            (res.status().as_u16(), res.text().await.unwrap())
        }
    };
    let ids = |text: &str| -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut name = String::new();
        for line in text.lines() {
            if let Some(v) = line.strip_prefix("event: ") {
                name = v.to_string();
            } else if let Some(v) = line.strip_prefix("id: ") {
                out.push((name.clone(), v.to_string()));
            }
        }
        out
    };
    let (code, full) = sse(None).await;
    assert_eq!(code, 200);
    let full = ids(&full);
    assert_eq!(full.first().map(|e| e.1.as_str()), Some("100"));
    assert_eq!(full.last(), Some(&("done".to_string(), n.to_string())));
    let (code, resumed) = sse(Some("1000")).await;
    assert_eq!(code, 200);
    let offsets: Vec<u64> = resumed
        .lines()
        .filter_map(|l| l.strip_prefix("data: "))
        .filter_map(|d| serde_json::from_str::<Value>(d).ok())
        .filter_map(|v| v["offset"].as_u64())
        .collect();
    assert_eq!(offsets, [1000, 1100, 1200], "the rest of the series, once");
    let resumed = ids(&resumed);
    assert_eq!(resumed.first().map(|e| e.1.as_str()), Some("1100"));
    assert_eq!(resumed.last(), Some(&("done".to_string(), n.to_string())));
    let (code, problem) = sse(Some("later")).await;
    let problem: Value = serde_json::from_str(&problem).unwrap();
    assert_eq!(
        (code, problem["type"].as_str(), problem["field"].as_str()),
        (
            400,
            Some("urn:meshdeploy:problem:bad-query"),
            Some("Last-Event-ID")
        )
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn large_series_is_gzipped_when_asked() {
    let s = start_test_server(|_| {}).await;
    let id = s.submit(&job("quick", 5000, 1.0)).await.id;
    s.wait_status(&id, JobStatus::Succeeded).await;
    let res = s
        .raw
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
    let running = s.submit(&job("spin", 10, 1.0)).await.id;
    // The engine's progress report reaches the store through the heartbeat.
    let progress = s
        .wait_job(&running, |j| {
            j.progress.phase.as_deref() == Some("time_series")
        })
        .await;
    assert_eq!(progress.status, JobStatus::Running);
    assert_eq!(progress.progress.fraction, 0.5);
    let queued = s.submit(&job("quick", 10, 9.0)).await.id;
    assert_eq!(s.rest.job(&queued).await.unwrap().status, JobStatus::Queued);

    // DELETE answers 202 (a success) with the job.
    let body = s.rest.cancel(&queued).await.unwrap();
    assert_eq!(
        body.status,
        JobStatus::Cancelled,
        "a queued job is cancelled at once"
    );

    let requested = s.rest.cancel(&running).await.unwrap();
    assert_eq!(requested.id, running);
    let done = s.wait_status(&running, JobStatus::Cancelled).await;
    assert_eq!(done.error.as_deref(), Some("cancelled by request"));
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
    let mut events = s.rest.events(&running, None).await.unwrap();
    let mut last = None;
    while let Some(event) = events.next().await {
        last = Some(event.unwrap());
    }
    match last {
        Some(Event::Ended(job)) => assert_eq!(job.status, JobStatus::Cancelled),
        other => panic!("the events ended with {other:?}"),
    }
    // The series of a cancelled job is a 409 problem.
    let (code, ct, _) = s.get_text(&format!("/v1/jobs/{running}/series")).await;
    assert_eq!((code, ct.as_str()), (409, "application/problem+json"));
    let e = s.rest.series(&running).await.unwrap_err();
    let p = e.problem().expect("a problem");
    assert_eq!((p.status, p.code()), (409, Some("no-result")));
    // Cancelling a finished job is a conflict, not a silent success.
    let e = s.rest.cancel(&running).await.unwrap_err();
    let p = e.problem().expect("a problem");
    assert_eq!((p.status, p.code()), (409, Some("conflict")));
    assert!(p.detail.contains("already cancelled"), "{}", p.detail);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_queue_is_refused_with_retry_hint() {
    let s = start_test_server(|c| {
        c.service.workers = 1;
        c.service.queue_limit = 2;
    })
    .await;
    let a = s.submit(&job("gate", 5, 1.0)).await.id;
    s.wait_status(&a, JobStatus::Running).await;
    s.submit(&job("gate", 5, 2.0)).await;
    // The client's view of the refusal: the problem and the retry hint.
    let e = s.rest.submit(&job("gate", 5, 3.0)).await.unwrap_err();
    let p = e.problem().expect("a problem");
    assert_eq!(
        (p.status, p.code(), p.retry_after),
        (429, Some("queue-full"), Some(5))
    );
    // The wire: status, headers and body.
    let res = s
        .raw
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
    assert_eq!(attached.id, a);
    // A batch of two does not fit either.
    let e = s
        .rest
        .submit_batch(&[job("quick", 1, 1.0), job("quick", 2, 1.0)])
        .await
        .unwrap_err();
    assert_eq!(e.problem().map(|p| p.status), Some(429));
    s.engine.open_gate();
    s.wait_status(&a, JobStatus::Succeeded).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn per_job_time_limit_fails_the_job() {
    let s =
        start_test_server(|c| c.service.job_timeout = std::time::Duration::from_millis(300)).await;
    let id = s.submit(&job("spin", 3, 1.0)).await.id;
    let done = s.wait_status(&id, JobStatus::Failed).await;
    assert_eq!(
        done.error.as_deref(),
        Some("exceeded the time limit of 0.300 s")
    );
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
    let id = s.submit(&job("fail", 3, 1.0)).await.id;
    assert_eq!(
        s.wait_status(&id, JobStatus::Failed).await.error.as_deref(),
        Some("deliberate failure")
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
            .raw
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
        // The client's error carries the same problem.
        if status != 413 {
            let e = s.rest.submit(&body).await.unwrap_err();
            let problem = e.problem().expect("a problem");
            assert_eq!((problem.status, problem.code()), (status, Some(kind)));
            assert_eq!(problem.detail, p["detail"].as_str().unwrap());
            assert_eq!(problem.field.as_deref(), p["field"].as_str());
        }
    }
    // Invalid UTF-8.
    let res = s
        .raw
        .post(format!("{}/v1/jobs", s.http))
        .body(vec![0xff, 0xfe, b'{'])
        .send()
        .await
        .unwrap();
    assert_eq!(res.status().as_u16(), 400);
    // A batch names the failing job and queues nothing.
    let e = s
        .rest
        .submit_batch(&[
            job("quick", 1, 1.0),
            json!({"mode": "quick", "samples": -1}).to_string(),
        ])
        .await
        .unwrap_err();
    let p = e.problem().expect("a problem");
    assert_eq!(p.status, 422);
    assert!(p.detail.starts_with("jobs[1].samples: "), "{p:?}");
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
    let e = s.rest.job("no-such-job").await.unwrap_err();
    assert_eq!(
        e.problem().map(|p| (p.status, p.detail.as_str())),
        Some((404, "job no-such-job not found"))
    );
    // Every bad query parameter is a 400 `bad-query` naming the parameter.
    for (path, field) in [
        ("/v1/jobs?status=exploded", "status"),
        ("/v1/jobs?limit=0", "limit"),
        ("/v1/jobs?cursor=xyz", "cursor"),
    ] {
        let (code, p) = s.get(path).await;
        assert_eq!(
            (code, p["type"].as_str(), p["field"].as_str()),
            (400, Some("urn:meshdeploy:problem:bad-query"), Some(field)),
            "{path}"
        );
    }
    for path in ["/v1/jobs?limit=-1", "/v1/jobs/x/events?chunk_rows=many"] {
        let (code, p) = s.get(path).await;
        assert_eq!(
            (code, p["type"].as_str()),
            (400, Some("urn:meshdeploy:problem:bad-query")),
            "{path}"
        );
    }
    // Still serving.
    let id = s.submit(&job("quick", 4, 1.0)).await.id;
    assert_eq!(
        s.wait_status(&id, JobStatus::Succeeded).await.samples,
        Some(4)
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batches_listing_and_cursor_pages() {
    let s = start_test_server(|_| {}).await;
    let jobs: Vec<Value> = (1..=5)
        .map(|k| serde_json::from_str(&job("quick", k, 1.0)).unwrap())
        .collect();
    // The object form `{"jobs": [...]}` on the wire (the client sends the array form).
    let (code, batch) = s
        .post("/v1/batches", json!({"jobs": jobs}).to_string())
        .await;
    assert_eq!(code, 202);
    // An empty batch is refused: it would get an id that names nothing.
    let (empty, problem) = s.post("/v1/batches", json!({"jobs": []}).to_string()).await;
    assert_eq!(
        (empty, problem["field"].as_str()),
        (422, Some("jobs")),
        "{problem}"
    );
    let batch_id = batch["batch_id"].as_str().unwrap().to_string();
    let ids: Vec<String> = batch["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids.len(), 5);
    for id in &ids {
        s.wait_status(id, JobStatus::Succeeded).await;
    }
    let b = s.rest.batch(&batch_id).await.unwrap();
    assert_eq!(b.batch_id, batch_id);
    let samples: Vec<Option<i64>> = b.jobs.iter().map(|j| j.samples).collect();
    assert_eq!(samples, [1, 2, 3, 4, 5].map(Some), "batch order kept");
    // Pages of 2, newest first, covering all 5 exactly once.
    let mut seen = Vec::new();
    let mut query = ListQuery {
        status: Some(JobStatus::Succeeded),
        limit: Some(2),
        cursor: None,
    };
    loop {
        let page = s.rest.list(&query).await.unwrap();
        assert!(page.jobs.len() <= 2);
        seen.extend(page.jobs.into_iter().map(|j| j.id));
        match page.next_cursor {
            Some(c) => query.cursor = Some(c),
            None => break,
        }
    }
    let mut expected = ids.clone();
    expected.reverse();
    assert_eq!(seen, expected);
    assert_eq!(seen.iter().collect::<HashSet<_>>().len(), 5);
    let queued = ListQuery {
        status: Some(JobStatus::Queued),
        ..ListQuery::default()
    };
    assert_eq!(s.rest.list(&queued).await.unwrap().jobs.len(), 0);
    // The array form through the client: one job each, in order, under one batch id.
    let batch = s
        .rest
        .submit_batch(&[job("quick", 6, 1.0), job("quick", 7, 1.0)])
        .await
        .unwrap();
    assert_eq!(batch.jobs.len(), 2);
    assert!(
        batch
            .jobs
            .iter()
            .all(|j| j.batch_id.as_deref() == Some(batch.batch_id.as_str()))
    );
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
    // Query parameters are declared in the query, every response has a description.
    let query = &doc["paths"]["/v1/jobs"]["get"]["parameters"];
    assert!(
        query.as_array().unwrap().iter().all(|p| p["in"] == "query"),
        "{query}"
    );
    let formats = &doc["paths"]["/v1/jobs/{id}/series"]["get"]["responses"]["200"]["content"];
    for format in ["application/json", "text/csv", "application/x-ndjson"] {
        assert!(
            formats[format].is_object(),
            "{format} undeclared: {formats}"
        );
    }
    // API keys: a bearer scheme required everywhere but on health and readiness.
    assert_eq!(
        doc["components"]["securitySchemes"]["api_key"]["scheme"],
        "bearer"
    );
    assert_eq!(doc["security"], json!([{"api_key": []}]));
    assert_eq!(doc["paths"]["/healthz"]["get"]["security"], json!([{}]));
    assert_eq!(doc["paths"]["/readyz"]["get"]["security"], json!([{}]));
    validate_openapi(&doc);
    // Request ids: made when absent, echoed when given.
    let res = s
        .raw
        .get(format!("{}/healthz", s.http))
        .header("x-request-id", "abc-123")
        .send()
        .await
        .unwrap();
    assert_eq!(res.headers()["x-request-id"], "abc-123");
    let res = s
        .raw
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
    use meshdeploy::store::Store;
    // A schema of this test's own, created and migrated, then named in the server's URL.
    let Some(db) = postgres::TestDatabase::create().await else {
        return;
    };
    let database = db.server_url();
    let s = start_test_server(|c| c.database = database.clone()).await;
    let id = s.submit(&job("gate", 30, 4.0)).await.id;
    s.wait_status(&id, JobStatus::Running).await;
    let attached = s.submit(&job("gate", 30, 4.0)).await;
    assert_eq!(
        (attached.id.as_str(), attached.attached),
        (id.as_str(), Some(true))
    );
    s.engine.open_gate();
    assert_eq!(
        s.wait_status(&id, JobStatus::Succeeded).await.samples,
        Some(30)
    );
    let hit = s.submit(&job("gate", 30, 4.0)).await;
    assert!(hit.cached);
    assert_eq!(s.metric("meshdeploy_jobs_computed_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_cache_hits_total").await, 1.0);
    assert_eq!(s.metric("meshdeploy_jobs{status=\"succeeded\"}").await, 2.0);
    let spin = s.submit(&job("spin", 2, 1.0)).await.id;
    s.wait_status(&spin, JobStatus::Running).await;
    s.rest.cancel(&spin).await.unwrap();
    assert_eq!(
        s.wait_status(&spin, JobStatus::Cancelled)
            .await
            .error
            .as_deref(),
        Some("cancelled by request")
    );
    let series = s.rest.series(&id).await.unwrap();
    assert_eq!(series.f64("x").unwrap()[29], 4.0 * (0.1f64 * 29.0).powi(2));
    s.stop().await;
    // The jobs were in the test's schema, not in the default one.
    let store = db.store().await;
    assert_eq!(
        store.list_jobs(None, None, None, 100).await.unwrap().len(),
        3
    );
    drop(store);
    db.drop().await;
}

/// Validates an OpenAPI document with openapi-spec-validator, by the Python interpreter
/// that `MESHDEPLOY_TEST_OPENAPI_VALIDATOR` names (`.ci/run` installs it in a virtual
/// environment and sets the variable, so in CI this never skips).
fn validate_openapi(doc: &Value) {
    let Some(python) = std::env::var_os("MESHDEPLOY_TEST_OPENAPI_VALIDATOR") else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must set MESHDEPLOY_TEST_OPENAPI_VALIDATOR (see .ci/run)"
        );
        eprintln!("MESHDEPLOY_TEST_OPENAPI_VALIDATOR not set: the OpenAPI validation skipped");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("openapi.json");
    std::fs::write(&file, doc.to_string()).unwrap();
    let out = std::process::Command::new(python)
        .args([
            "-c",
            "import json, sys\n\
             from openapi_spec_validator import validate\n\
             validate(json.load(open(sys.argv[1])))",
        ])
        .arg(&file)
        .output()
        .expect("the validator's Python runs");
    assert!(
        out.status.success(),
        "openapi-spec-validator: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A result cache limited to nothing, with no pin time: a finished job's result is evicted
/// at the next clean-up, its series answers 409 saying so, the store's sizes are in the
/// metrics, and submitting the job again computes it again. With a retention of zero the
/// finished job records go too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn results_beyond_the_cache_size_are_evicted_and_records_expire() {
    let s = start_test_server(|c| {
        c.service.cache_limit = Some(0);
        c.service.result_pin = std::time::Duration::ZERO;
        c.service.maintenance = std::time::Duration::from_millis(50);
    })
    .await;
    let first = s.submit(&job("quick", 20, 3.0)).await;
    s.wait_status(&first.id, JobStatus::Succeeded).await;
    s.wait_metric("meshdeploy_results_evicted_total", 1.0).await;
    let (status, body) = s.get(&format!("/v1/jobs/{}/series", first.id)).await;
    assert_eq!(status, 409, "{body}");
    assert!(
        body["detail"]
            .as_str()
            .unwrap()
            .contains("evicted from the result cache"),
        "{body}"
    );
    assert_eq!(s.metric("meshdeploy_result_cache_bytes").await, 0.0);
    assert!(s.metric("meshdeploy_store_bytes").await > 0.0);
    let again = s.submit(&job("quick", 20, 3.0)).await;
    assert!(!again.cached, "computed again");
    s.wait_status(&again.id, JobStatus::Succeeded).await;
    assert_eq!(s.engine.runs(), 2);
    s.stop().await;

    let s = start_test_server(|c| {
        c.service.retention = Some(std::time::Duration::ZERO);
        c.service.maintenance = std::time::Duration::from_millis(50);
    })
    .await;
    let first = s.submit(&job("quick", 20, 3.5)).await;
    s.wait_status(&first.id, JobStatus::Succeeded).await;
    s.wait_metric("meshdeploy_jobs_expired_total", 1.0).await;
    let (status, body) = s.get(&format!("/v1/jobs/{}", first.id)).await;
    assert_eq!(status, 404, "{body}");
    // The result outlives the record: the same job is a cache hit.
    assert!(s.submit(&job("quick", 20, 3.5)).await.cached);
    s.stop().await;
}

/// `GET /v1/jobs/events` sends the first page of jobs at once and again as they change: a
/// job submitted after it opened shows up, runs and ends `succeeded` on it without another
/// request; a bad filter is a 400 naming the parameter before any stream starts.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_jobs_list_stream_follows_submissions_to_their_end() {
    use futures::StreamExt;
    let s = start_test_server(|_| {}).await;
    let res = s
        .raw
        .get(format!("{}/v1/jobs/events?limit=10", s.http))
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 200);
    assert_eq!(res.headers()["content-type"], "text/event-stream");
    let mut body = res.bytes_stream();
    let mut buffer = String::new();
    // The next `jobs` event's page.
    let mut next_page = async || -> Value {
        loop {
            if let Some(end) = buffer.find("\n\n") {
                let block: String = buffer.drain(..end + 2).collect();
                if block.lines().any(|l| l == "event: jobs") {
                    let data: String = block
                        .lines()
                        .filter_map(|l| l.strip_prefix("data: "))
                        .collect();
                    return serde_json::from_str(&data).unwrap();
                }
                continue;
            }
            let chunk = tokio::time::timeout(std::time::Duration::from_secs(20), body.next())
                .await
                .expect("an event within 20 s")
                .expect("the stream goes on")
                .unwrap();
            buffer.push_str(std::str::from_utf8(&chunk).unwrap());
        }
    };
    assert_eq!(next_page().await["jobs"], json!([]), "no jobs yet");
    let id = s.submit(&job("quick", 50, 1.0)).await.id;
    let mut seen = Vec::new();
    loop {
        let page = next_page().await;
        let jobs = page["jobs"].as_array().unwrap();
        assert_eq!(jobs.len(), 1, "{page}");
        assert_eq!(jobs[0]["id"], id.as_str());
        let status = jobs[0]["status"].as_str().unwrap().to_string();
        if seen.last() != Some(&status) {
            seen.push(status.clone());
        }
        if status == "succeeded" {
            break;
        }
    }
    assert_eq!(
        seen.last().map(String::as_str),
        Some("succeeded"),
        "{seen:?}"
    );
    for (path, field) in [
        ("/v1/jobs/events?status=nope", "status"),
        ("/v1/jobs/events?limit=0", "limit"),
    ] {
        let (code, p) = s.get(path).await;
        assert_eq!(
            (code, p["type"].as_str(), p["field"].as_str()),
            (400, Some("urn:meshdeploy:problem:bad-query"), Some(field)),
            "{path}"
        );
    }
    s.stop().await;
}
