//! A database outage survived: three `meshdeploy serve` instances reach PostgreSQL through
//! a TCP proxy the test cuts for 15 s while their jobs run. During the cut every instance
//! reports not ready and refuses submissions as unavailable (503, nothing accepted and then
//! lost); once the proxy is restored they reconnect by themselves, turn ready again, and
//! every job accepted before the cut succeeds, exactly once, with the engine's numbers.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use meshdeploy::client::ClientError;
use meshdeploy::store::JobStatus;

use crate::common::postgres::TestDatabase;
use crate::common::process::{Serve, ServerProcess};
use crate::common::proxy::Proxy;
use crate::common::{paper_job, reference_series, wait_status};

/// `url` with its host and port replaced by `addr`.
fn through(url: &str, addr: SocketAddr) -> String {
    let mut u = reqwest::Url::parse(url).expect("a database URL");
    u.set_host(Some(&addr.ip().to_string())).expect("a host");
    u.set_port(Some(addr.port())).expect("a port");
    u.to_string()
}

async fn upstream(url: &str) -> SocketAddr {
    let u = reqwest::Url::parse(url).expect("a database URL");
    let host = u.host_str().unwrap_or("127.0.0.1").to_string();
    tokio::net::lookup_host((host, u.port().unwrap_or(5432)))
        .await
        .expect("the database's address")
        .next()
        .expect("an address")
}

/// Polls `/readyz` of `p` until its status is `status`, for at most `limit`.
async fn wait_ready(p: &ServerProcess, status: u16, limit: Duration) {
    meshdeploy::tls::install_crypto_provider();
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(5))
        .build()
        .unwrap();
    let deadline = Instant::now() + limit;
    loop {
        let got = client
            .get(format!("{}/readyz", p.http))
            .send()
            .await
            .map(|r| r.status().as_u16());
        if got.as_ref().ok() == Some(&status) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "/readyz of {} did not answer {status} within {limit:?} (last: {got:?}); log:\n{}",
            p.http,
            p.log()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_instances_survive_a_database_outage() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let proxy = Proxy::start(upstream(&db.url).await).await;
    let url = through(&db.server_url(), proxy.addr);
    let instances: Vec<ServerProcess> = ["a", "b", "c"]
        .iter()
        .map(|name| {
            Serve::new(&url)
                .workers(1)
                .lease(3.0)
                .log(&dir.path().join(format!("{name}.log")), "warn")
                .spawn()
        })
        .collect();
    let jobs: Vec<String> = (0..24).map(|k| paper_job(100_001 + k)).collect();
    let mut ids = Vec::new();
    for (k, job) in jobs.iter().enumerate() {
        ids.push(instances[k % 3].rest.submit(job).await.unwrap().id);
    }
    // Cut while the queue is still being worked.
    let first = &instances[0].rest;
    wait_status(first, &ids[0], JobStatus::Succeeded).await;
    proxy.cut();
    let cut_at = Instant::now();
    for p in &instances {
        wait_ready(p, 503, Duration::from_secs(10)).await;
    }
    match first.submit(&paper_job(99)).await {
        Err(ClientError::Problem(problem)) => {
            assert_eq!(problem.status, 503, "{problem:?}");
            assert_eq!(problem.retry_after, Some(5), "{problem:?}");
        }
        other => panic!("a submission during the outage: {other:?}"),
    }
    tokio::time::sleep(Duration::from_secs(15).saturating_sub(cut_at.elapsed())).await;
    proxy.restore();
    for p in &instances {
        wait_ready(p, 200, Duration::from_secs(30)).await;
    }
    for (k, id) in ids.iter().enumerate() {
        let done = wait_status(&instances[k % 3].rest, id, JobStatus::Succeeded).await;
        assert!(done.error.is_none(), "{done:?}");
    }
    // Exactly once: one record per submission, one result per job, nothing else.
    let pool = sqlx::PgPool::connect(&db.server_url()).await.unwrap();
    let counts: (i64, i64, i64) = sqlx::query_as(
        "SELECT (SELECT count(*) FROM jobs), \
                (SELECT count(*) FROM jobs WHERE status = 'succeeded'), \
                (SELECT count(*) FROM results)",
    )
    .fetch_one(&pool)
    .await
    .unwrap();
    assert_eq!(counts, (24, 24, 24));
    pool.close().await;
    for k in [0, 11, 23] {
        let series = instances[(k + 1) % 3].rest.series(&ids[k]).await.unwrap();
        assert_eq!(series, reference_series(&jobs[k]), "job {k}");
    }
    drop(instances);
    db.drop().await;
}
