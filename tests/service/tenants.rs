//! Tenants and quotas on a server started with `--auth required`: a tenant's jobs,
//! batches, series, net states, events and results are not found by another tenant (the
//! same answer as for ids that do not exist), on REST and gRPC; the same job of two
//! tenants is computed once for each, never a cache hit across them; two keys of one
//! tenant share its jobs and its cache. A key over its queue quota or its request rate gets 429 with
//! `Retry-After` (gRPC `RESOURCE_EXHAUSTED`).

use std::time::Duration;

use meshdeploy::api::grpc::pb;
use meshdeploy::client::{ClientError, GrpcClient, RestClient};
use meshdeploy::service::Engine;
use meshdeploy::service::engine::tenant_hash;
use meshdeploy::service::physics::PhysicsEngine;
use meshdeploy::store::JobStatus;
use serde_json::Value;

use crate::auth::keys;
use crate::common::paper_job;
use crate::common::process::Serve;

/// Status and problem document (or JSON body) of a request with `token`.
async fn request(method: reqwest::Method, url: &str, token: &str) -> (u16, Value) {
    let response = crate::common::raw_http()
        .request(method, url)
        .bearer_auth(token)
        .send()
        .await
        .unwrap();
    let code = response.status().as_u16();
    let text = response.text().await.unwrap();
    (code, serde_json::from_str(&text).unwrap_or(Value::Null))
}

fn grpc_code<T: std::fmt::Debug>(r: Result<T, ClientError>) -> tonic::Code {
    match r {
        Ok(_) => tonic::Code::Ok,
        Err(ClientError::Grpc { code, .. }) => code,
        Err(e) => panic!("{e}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tenant_neither_reads_nor_detects_another_tenants_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    let a1 = keys(
        &database,
        &["create", "--tenant", "a", "--scope", "submit,read"],
    );
    let a2 = keys(&database, &["create", "--tenant", "a", "--scope", "read"]);
    let b = keys(
        &database,
        &["create", "--tenant", "b", "--scope", "submit,read"],
    );
    let p = Serve::new(&database)
        .workers(1)
        .option("--auth", "required")
        .log(&dir.path().join("stderr.log"), "warn")
        .spawn();
    let base = p.http.clone();
    let rest = |token: &str| RestClient::new(&base).unwrap().with_token(token);
    let wait = async |client: &RestClient, id: &str| {
        tokio::time::timeout(
            Duration::from_secs(60),
            client.wait_until(id, |j| j.status.is_terminal()),
        )
        .await
        .expect("the job finishes within 60 s")
        .unwrap()
    };

    // Tenant a computes the paper's job; its hash is a's hash of the job's hash.
    let job = paper_job(1001);
    let plain = PhysicsEngine::default().prepare(&job).unwrap().hash;
    let submitted = rest(&a1).submit(&job).await.unwrap();
    assert!(!submitted.cached);
    assert_eq!(submitted.hash, tenant_hash(&plain, "a"));
    assert_ne!(submitted.hash, plain);
    let id_a = submitted.id.clone();
    let done_a = wait(&rest(&a1), &id_a).await;
    assert_eq!(done_a.status, JobStatus::Succeeded, "{:?}", done_a.error);
    let batch_a = rest(&a1)
        .submit_batch(&[paper_job(1003)])
        .await
        .unwrap()
        .batch_id;

    // The other key of tenant a reads it all (and so fills the server's memos of
    // finished jobs, which must not answer tenant b).
    let a2_rest = rest(&a2);
    assert_eq!(a2_rest.job(&id_a).await.unwrap().summary, done_a.summary);
    assert_eq!(a2_rest.result(&done_a.hash).await.unwrap().samples, 1001);
    assert_eq!(a2_rest.batch(&batch_a).await.unwrap().jobs.len(), 1);
    let listed: Vec<String> = a2_rest
        .list(&Default::default())
        .await
        .unwrap()
        .jobs
        .into_iter()
        .map(|j| j.id)
        .collect();
    assert!(listed.contains(&id_a), "{listed:?}");

    // Tenant b: every path to a's job answers as for a job that does not exist.
    let missing = "00000000-0000-0000-0000-000000000000";
    let get = reqwest::Method::GET;
    for (method, path_a, path_missing) in [
        (
            get.clone(),
            format!("/v1/jobs/{id_a}"),
            format!("/v1/jobs/{missing}"),
        ),
        (
            get.clone(),
            format!("/v1/jobs/{id_a}/series?format=csv"),
            format!("/v1/jobs/{missing}/series?format=csv"),
        ),
        (
            get.clone(),
            format!("/v1/jobs/{id_a}/net?phi_deg=80"),
            format!("/v1/jobs/{missing}/net?phi_deg=80"),
        ),
        (
            get.clone(),
            format!("/v1/jobs/{id_a}/events"),
            format!("/v1/jobs/{missing}/events"),
        ),
        (
            reqwest::Method::DELETE,
            format!("/v1/jobs/{id_a}"),
            format!("/v1/jobs/{missing}"),
        ),
        (
            get.clone(),
            format!("/v1/batches/{batch_a}"),
            format!("/v1/batches/{missing}"),
        ),
        (
            get.clone(),
            format!("/v1/results/{}", done_a.hash),
            format!("/v1/results/{}", "0".repeat(64)),
        ),
    ] {
        let (code, body) = request(method.clone(), &format!("{base}{path_a}"), &b).await;
        let (code_missing, body_missing) =
            request(method.clone(), &format!("{base}{path_missing}"), &b).await;
        assert_eq!(
            (code, code_missing),
            (404, 404),
            "{method} {path_a}: {body}"
        );
        assert_eq!(body["type"], body_missing["type"], "{path_a}");
        assert_eq!(body["type"], "urn:meshdeploy:problem:not-found");
    }
    let b_rest = rest(&b);
    assert!(
        b_rest
            .list(&Default::default())
            .await
            .unwrap()
            .jobs
            .is_empty(),
        "b lists none of a's jobs"
    );
    // gRPC alike.
    let grpc = |token: &str| {
        let url = p.grpc.clone();
        let token = token.to_string();
        async move {
            GrpcClient::connect(&url)
                .await
                .unwrap()
                .with_token(&token)
                .unwrap()
        }
    };
    let b_grpc = grpc(&b).await;
    assert_eq!(grpc_code(b_grpc.job(&id_a).await), tonic::Code::NotFound);
    assert_eq!(grpc_code(b_grpc.cancel(&id_a).await), tonic::Code::NotFound);
    assert_eq!(
        grpc_code(b_grpc.stream_series(&id_a, 0).await.map(|_| ())),
        tonic::Code::NotFound
    );
    assert_eq!(grpc_code(grpc(&a2).await.job(&id_a).await), tonic::Code::Ok);
    let b_page = b_grpc.list(pb::ListJobsRequest::default()).await.unwrap();
    assert!(b_page.jobs.is_empty());

    // The same job from b is no cache hit: it is computed for b, under b's hash, to the
    // same numbers.
    let submitted_b = b_rest.submit(&job).await.unwrap();
    assert!(!submitted_b.cached && submitted_b.attached != Some(true));
    assert_eq!(submitted_b.hash, tenant_hash(&plain, "b"));
    let done_b = wait(&b_rest, &submitted_b.id).await;
    assert_eq!(done_b.status, JobStatus::Succeeded);
    assert_eq!(done_b.summary, done_a.summary, "the same physics for b");
    // Within a tenant the cache holds: a's resubmission is answered from it.
    let again = rest(&a1).submit(&job).await.unwrap();
    assert!(again.cached);
    assert_eq!(again.hash, done_a.hash);
    drop(p);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_over_their_quotas_get_429_with_a_retry_hint() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    let plain = keys(&database, &["create", "--tenant", "lab"]);
    let small = keys(&database, &["create", "--tenant", "lab", "--queue", "1"]);
    let slow = keys(&database, &["create", "--tenant", "lab", "--rate", "2"]);
    let big = keys(&database, &["create", "--tenant", "lab", "--queue", "10"]);
    // No workers: submitted jobs stay queued, so the queue quotas fill.
    let p = Serve::new(&database)
        .workers(0)
        .option("--auth", "required")
        .option("--key-queue", 2)
        .option("--queue-limit", 4)
        .option("--key-rate", 1000)
        .log(&dir.path().join("stderr.log"), "warn")
        .spawn();
    let base = p.http.clone();
    let rest = |token: &str| RestClient::new(&base).unwrap().with_token(token);
    let quota = |r: Result<meshdeploy::client::Job, ClientError>| match r {
        Err(ClientError::Problem(problem)) => problem,
        other => panic!("expected a quota problem, got {other:?}"),
    };

    // The server's default queue quota, 2: the third distinct job is refused, an
    // identical one (it attaches, adding nothing) is not.
    let c = rest(&plain);
    let first = c.submit(&paper_job(1001)).await.unwrap().id;
    c.submit(&paper_job(1002)).await.unwrap();
    let refused = quota(c.submit(&paper_job(1003)).await);
    assert_eq!(refused.status, 429);
    assert_eq!(refused.kind, "urn:meshdeploy:problem:quota-exceeded");
    assert!(refused.detail.contains("its quota is 2"), "{refused:?}");
    assert_eq!(refused.retry_after, Some(5));
    assert_eq!(
        c.submit(&paper_job(1001)).await.unwrap().attached,
        Some(true)
    );
    match c.submit_batch(&[paper_job(1004)]).await {
        Err(ClientError::Problem(problem)) => assert_eq!(problem.status, 429),
        other => panic!("a batch over the quota: {other:?}"),
    }
    // A batch larger than the whole quota never fits: 422, no retry hint.
    let three = [paper_job(1007), paper_job(1008), paper_job(1009)];
    match c.submit_batch(&three).await {
        Err(ClientError::Problem(problem)) => {
            assert_eq!((problem.status, problem.retry_after), (422, None));
            assert_eq!(problem.field.as_deref(), Some("jobs"));
            assert!(problem.detail.contains("queue quota of 2"), "{problem:?}");
        }
        other => panic!("a batch larger than the quota: {other:?}"),
    }
    // A key's own quota, 1, replaces the default.
    let s = rest(&small);
    s.submit(&paper_job(1005)).await.unwrap();
    assert!(
        quota(s.submit(&paper_job(1006)).await)
            .detail
            .contains("its quota is 1")
    );
    // Cancelling frees the quota.
    c.cancel(&first).await.unwrap();
    let after = c.submit(&paper_job(1003)).await;
    assert!(after.is_ok(), "after a cancellation: {after:?}");
    // The server's queue (4) full: a key with room gets 429 queue-full, which does not
    // tell it how many jobs (mostly other tenants') are queued.
    let b = rest(&big);
    b.submit(&paper_job(1010)).await.unwrap();
    let full = quota(b.submit(&paper_job(1011)).await);
    assert_eq!(full.kind, "urn:meshdeploy:problem:queue-full");
    assert_eq!(
        full.detail,
        "queue full: the server's limit of 4 jobs queued or running is reached; retry in 5 s"
    );

    // The rate: 2 requests per second, a burst of 2, then 429 until a token returns.
    let url = format!("{base}/v1/jobs");
    let mut codes = Vec::new();
    let mut hint = None;
    for _ in 0..4 {
        let response = crate::common::raw_http()
            .get(&url)
            .bearer_auth(&slow)
            .send()
            .await
            .unwrap();
        codes.push(response.status().as_u16());
        if response.status() == 429 {
            hint = response
                .headers()
                .get("retry-after")
                .map(|v| v.to_str().unwrap().to_string());
            let body: Value = response.json().await.unwrap();
            assert_eq!(body["type"], "urn:meshdeploy:problem:quota-exceeded");
            assert!(
                body["detail"]
                    .as_str()
                    .unwrap()
                    .contains("rate of 2 requests"),
                "{body}"
            );
        }
    }
    assert_eq!(&codes[..2], [200, 200], "{codes:?}");
    assert_eq!(codes[3], 429, "{codes:?}");
    assert_eq!(hint.as_deref(), Some("1"));
    // Another key of the same tenant has its own bucket.
    assert!(c.list(&Default::default()).await.is_ok());
    tokio::time::sleep(Duration::from_millis(1100)).await;
    assert!(rest(&slow).list(&Default::default()).await.is_ok());
    // gRPC: RESOURCE_EXHAUSTED.
    let g = GrpcClient::connect(&p.grpc)
        .await
        .unwrap()
        .with_token(&slow)
        .unwrap();
    let mut grpc_codes = Vec::new();
    for _ in 0..4 {
        grpc_codes.push(grpc_code(g.list(pb::ListJobsRequest::default()).await));
    }
    assert_eq!(
        grpc_codes[3],
        tonic::Code::ResourceExhausted,
        "{grpc_codes:?}"
    );
    drop(p);
}

/// `meshdeploy submit` over REST and over gRPC, with a key whose queue quota is one job:
/// the second job's submission is answered 429 until the first is done, and `submit`
/// waits out the retry hints, so both jobs succeed.
#[test]
fn submit_waits_out_a_full_queue_quota() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    let token = keys(&database, &["create", "--tenant", "lab", "--queue", "1"]);
    let p = Serve::new(&database)
        .workers(1)
        .option("--auth", "required")
        .log(&dir.path().join("stderr.log"), "warn")
        .spawn();
    // Distinct jobs for each front end, so that none is answered from the cache.
    for (grpc, out, samples) in [(false, "rest", [1001, 1002]), (true, "grpc", [1003, 1004])] {
        let files: Vec<_> = samples
            .iter()
            .map(|n| {
                let file = dir.path().join(format!("paper-{n}.json"));
                std::fs::write(&file, paper_job(*n)).unwrap();
                file
            })
            .collect();
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_meshdeploy"));
        cmd.arg("submit")
            .args(["--server", if grpc { &p.grpc } else { &p.http }])
            .args(["--token", &token, "--quiet", "--out"])
            .arg(dir.path().join(out))
            .args(&files)
            .env_remove("MESHDEPLOY_TOKEN")
            .env_remove("MESHDEPLOY_SERVER");
        if grpc {
            cmd.arg("--grpc");
        }
        let done = cmd.output().unwrap();
        assert!(
            done.status.success(),
            "grpc {grpc}: {}",
            String::from_utf8_lossy(&done.stderr)
        );
        for n in samples {
            let written: Value = serde_json::from_str(
                &std::fs::read_to_string(dir.path().join(out).join(format!("paper-{n}.json")))
                    .unwrap(),
            )
            .unwrap();
            assert_eq!(written["summary"]["samples"], n, "grpc {grpc}");
        }
    }
    let log = p.log();
    drop(p);
    assert!(!log.contains("panicked"), "{log}");
}
