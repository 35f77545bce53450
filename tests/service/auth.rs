//! API keys on a server started with `--auth required`, the keys made by `meshdeploy keys`
//! on its SQLite store: a missing, unknown or revoked token gets 401 (REST, with
//! `WWW-Authenticate: Bearer`) or `UNAUTHENTICATED` (gRPC); a key without the request's
//! scope 403 or `PERMISSION_DENIED`; the right key gets through on both; health,
//! readiness and the OpenAPI document stay open; a revocation takes effect within the
//! key cache's 2 s.

use std::process::Command;
use std::time::Duration;

use meshdeploy::api::grpc::pb;
use meshdeploy::client::{GrpcClient, RestClient};
use meshdeploy::store::JobStatus;

use crate::common::paper_job;
use crate::common::process::Serve;

/// Runs `meshdeploy keys ARGS` on `database`; its stdout.
pub fn keys(database: &str, args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_meshdeploy"))
        .arg("keys")
        .args(["--database", database])
        .args(args)
        .env_remove("MESHDEPLOY_DATABASE")
        .output()
        .expect("meshdeploy keys");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

fn key_id(token: &str) -> &str {
    token[4..].split('_').next().unwrap()
}

async fn status(url: String, token: Option<&str>) -> (u16, Option<String>, serde_json::Value) {
    let mut request = crate::common::raw_http().get(url);
    if let Some(token) = token {
        request = request.bearer_auth(token);
    }
    let response = request.send().await.unwrap();
    let code = response.status().as_u16();
    let challenge = response
        .headers()
        .get("www-authenticate")
        .map(|v| v.to_str().unwrap().to_string());
    let body = response.json().await.unwrap_or(serde_json::Value::Null);
    (code, challenge, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_are_required_checked_and_scoped() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    let submitter = keys(
        &database,
        &["create", "--tenant", "lab", "--scope", "submit,read"],
    );
    let reader = keys(&database, &["create", "--tenant", "lab", "--scope", "read"]);
    let admin = keys(
        &database,
        &["create", "--tenant", "ops", "--scope", "admin"],
    );
    let revoked = keys(
        &database,
        &["create", "--tenant", "lab", "--scope", "submit,read"],
    );
    keys(&database, &["revoke", key_id(&revoked)]);
    let p = Serve::new(&database)
        .workers(1)
        .option("--auth", "required")
        .log(&dir.path().join("stderr.log"), "warn")
        .spawn();
    let base = p.http.clone();

    // Open endpoints.
    for path in ["/healthz", "/readyz", "/openapi.json", "/", "/ui/app.js"] {
        assert_eq!(status(format!("{base}{path}"), None).await.0, 200, "{path}");
    }
    // No token, an unknown one, a revoked one: 401 with a challenge.
    for (token, says) in [
        (None, "needs an API key"),
        (Some("mdk_000000000000_nope"), "unknown API key"),
        (Some(revoked.as_str()), "has been revoked"),
    ] {
        let (code, challenge, body) = status(format!("{base}/v1/jobs"), token).await;
        assert_eq!(
            (code, challenge.as_deref()),
            (401, Some("Bearer")),
            "{body}"
        );
        assert_eq!(body["type"], "urn:meshdeploy:problem:unauthenticated");
        assert!(body["detail"].as_str().unwrap().contains(says), "{body}");
    }
    // The reader may read but not submit; only the admin key reads the metrics.
    let as_reader = RestClient::new(&base).unwrap().with_token(&reader);
    assert!(as_reader.list(&Default::default()).await.is_ok());
    match as_reader.submit(&paper_job(1001)).await {
        Err(meshdeploy::client::ClientError::Problem(problem)) => {
            assert_eq!(problem.status, 403, "{problem:?}");
            assert!(problem.detail.contains("needs submit"), "{problem:?}");
        }
        other => panic!("a reader's submission: {other:?}"),
    }
    assert_eq!(
        status(format!("{base}/metrics"), Some(&reader)).await.0,
        403
    );
    assert_eq!(status(format!("{base}/metrics"), Some(&admin)).await.0, 200);
    // The submitter's job runs; the reader follows it.
    let as_submitter = RestClient::new(&base).unwrap().with_token(&submitter);
    let id = as_submitter.submit(&paper_job(1001)).await.unwrap().id;
    let done = tokio::time::timeout(
        Duration::from_secs(60),
        as_reader.wait_until(&id, |j| j.status == JobStatus::Succeeded),
    )
    .await
    .unwrap()
    .unwrap();
    assert_eq!(done.samples, Some(1001));

    // `meshdeploy submit` with and without `--token`.
    let job_file = dir.path().join("paper.json");
    std::fs::write(&job_file, paper_job(1003)).unwrap();
    let submit = |token: Option<&str>, grpc: bool| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_meshdeploy"));
        cmd.arg("submit")
            .args(["--server", if grpc { &p.grpc } else { &base }])
            .arg("--quiet")
            .arg("--out")
            .arg(dir.path().join("results"))
            .arg(&job_file)
            .env_remove("MESHDEPLOY_TOKEN")
            .env_remove("MESHDEPLOY_SERVER");
        if grpc {
            cmd.arg("--grpc");
        }
        if let Some(token) = token {
            cmd.args(["--token", token]);
        }
        cmd.output().expect("meshdeploy submit")
    };
    for grpc in [false, true] {
        let refused = submit(None, grpc);
        assert_eq!(refused.status.code(), Some(1), "grpc {grpc}");
        assert!(
            String::from_utf8_lossy(&refused.stderr).contains("API key"),
            "grpc {grpc}"
        );
        let done = submit(Some(&submitter), grpc);
        assert!(
            done.status.success(),
            "grpc {grpc}: {}",
            String::from_utf8_lossy(&done.stderr)
        );
    }

    // gRPC: health open; the same keys and the same answers.
    let channel = tonic::transport::Endpoint::from_shared(p.grpc.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
    let served = health
        .check(tonic_health::pb::HealthCheckRequest::default())
        .await
        .unwrap();
    assert_eq!(served.into_inner().status, 1, "SERVING");
    let get = |client: GrpcClient| {
        let id = id.clone();
        async move { client.job(&id).await }
    };
    let code = |r: Result<pb::Job, meshdeploy::client::ClientError>| match r {
        Ok(_) => tonic::Code::Ok,
        Err(meshdeploy::client::ClientError::Grpc { code, .. }) => code,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(
        code(get(GrpcClient::new(channel.clone())).await),
        tonic::Code::Unauthenticated
    );
    let with = |token: &str| GrpcClient::new(channel.clone()).with_token(token).unwrap();
    assert_eq!(
        code(get(with(&revoked)).await),
        tonic::Code::Unauthenticated
    );
    assert_eq!(code(get(with(&admin)).await), tonic::Code::PermissionDenied);
    assert_eq!(code(get(with(&reader)).await), tonic::Code::Ok);
    let submitted = with(&reader).submit(&paper_job(1002)).await;
    assert_eq!(code(submitted), tonic::Code::PermissionDenied);
    assert_eq!(
        code(with(&submitter).submit(&paper_job(1002)).await),
        tonic::Code::Ok
    );

    // Revoking the reader's key: refused within the key cache's time.
    keys(&database, &["revoke", key_id(&reader)]);
    tokio::time::sleep(meshdeploy::auth::KEY_CACHE + Duration::from_millis(200)).await;
    assert_eq!(
        status(format!("{base}/v1/jobs/{id}"), Some(&reader))
            .await
            .0,
        401
    );
    assert_eq!(code(get(with(&reader)).await), tonic::Code::Unauthenticated);
    drop(p);
}
