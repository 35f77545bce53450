//! Several `meshdeploy serve` processes sharing one PostgreSQL database (the queue, the job
//! store and the result cache), as on Kubernetes: exactly-once computation across
//! instances, lease expiry after SIGKILL, fencing of a stalled worker (SIGSTOP past its
//! lease), and streaming from one instance of a job computed on another.
//!
//! Runs against `MESHDEPLOY_TEST_DATABASE_URL` (`.ci/run` sets it to the local server);
//! each test works in a schema of its own, passed to the processes through the URL's
//! `options=-c search_path=...`, and dropped at the end. Without the variable the tests
//! are skipped with a message, except under CI (`CI` set), where that is an error.

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::time::{Duration, Instant};

use meshdeploy::client::Event;
use meshdeploy::store::JobStatus;
use serde_json::Value;

use crate::common::limits::WAIT_LIMIT;
use crate::common::postgres::TestDatabase;
use crate::common::process::{Serve, ServerProcess};
use crate::common::{metric, paper_job, reference_series, wait_job, wait_status};

/// One `meshdeploy serve` process on the test's schema, named `name` (its log is
/// `DIR/NAME.log`, with the service's debug lines), with `workers` worker threads and a
/// lease of `lease_s` seconds.
fn serve(db: &TestDatabase, dir: &Path, name: &str, workers: usize, lease_s: f64) -> Serve {
    Serve::new(&db.server_url())
        .workers(workers)
        .lease(lease_s)
        .log(
            &dir.join(format!("{name}.log")),
            "meshdeploy=debug,meshdeploy_service=debug,meshdeploy_engine=debug,warn",
        )
}

async fn submit(i: &ServerProcess, job: &str) -> String {
    i.rest.submit(job).await.expect("submission accepted").id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_instances_compute_every_distinct_job_exactly_once() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let instances: Vec<ServerProcess> = ["a", "b", "c"]
        .iter()
        .map(|n| serve(&db, dir.path(), n, 1, 10.0).spawn())
        .collect();
    // 50 distinct jobs, each submitted 4 times, all 200 at once and spread over the three
    // instances so that identical ones race each other on different instances.
    let distinct: Vec<String> = (0..50).map(|k| paper_job(2001 + k)).collect();
    let mut tasks = Vec::new();
    for copy in 0..4 {
        for (k, job) in distinct.iter().enumerate() {
            let client = instances[(k + copy) % 3].rest.clone();
            let job = job.clone();
            tasks.push(tokio::spawn(async move {
                let submitted = client
                    .submit(&job)
                    .await
                    .unwrap_or_else(|e| panic!("job {k}: {e}"));
                (k, submitted)
            }));
        }
    }
    let mut submissions = Vec::new();
    for t in tasks {
        submissions.push(t.await.unwrap());
    }
    assert_eq!(submissions.len(), 200);
    // Every submission gets its result; identical jobs get identical ones.
    let mut by_job: HashMap<usize, HashSet<String>> = HashMap::new();
    let mut summaries: HashMap<usize, Option<Value>> = HashMap::new();
    for (n, (k, submitted)) in submissions.iter().enumerate() {
        let done = wait_status(&instances[n % 3].rest, &submitted.id, JobStatus::Succeeded).await;
        by_job.entry(*k).or_default().insert(done.hash.clone());
        let s = summaries.entry(*k).or_insert_with(|| done.summary.clone());
        assert!(s.is_some(), "job {k} has a summary");
        assert_eq!(*s, done.summary, "job {k}: same parameters, same result");
    }
    assert!(by_job.values().all(|h| h.len() == 1), "one hash per job");
    let hashes: HashSet<_> = by_job.values().flatten().collect();
    assert_eq!(hashes.len(), 50, "distinct jobs have distinct hashes");
    // Computed exactly once each, across the three instances.
    let mut computed = 0.0;
    for i in &instances {
        computed += metric(&i.rest, "meshdeploy_jobs_computed_total").await;
    }
    assert_eq!(computed, 50.0, "each distinct job computed once");
    // The numbers are the engine's.
    for k in [0, 17, 49] {
        let id = &submissions.iter().find(|(j, _)| *j == k).unwrap().1.id;
        assert_eq!(
            instances[k % 3].rest.series(id).await.unwrap(),
            reference_series(&distinct[k])
        );
    }
    drop(instances);
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_instances_job_finishes_on_another_after_its_lease() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("go");
    // A claims the job and holds it "running" (test hook) until it is killed.
    let mut a = serve(&db, dir.path(), "a", 1, 1.0).held(&hold).spawn();
    let text = paper_job(3001);
    let id = submit(&a, &text).await;
    let running = wait_status(&a.rest, &id, JobStatus::Running).await;
    assert_eq!(running.attempts, 1);
    let b = serve(&db, dir.path(), "b", 1, 1.0).spawn();
    let cc = serve(&db, dir.path(), "c", 1, 1.0).spawn();
    // Still A's while A renews its lease.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(b.rest.job(&id).await.unwrap().status, JobStatus::Running);
    a.kill(); // SIGKILL
    let killed = Instant::now();
    let done = wait_status(&b.rest, &id, JobStatus::Succeeded).await;
    assert!(killed.elapsed() < Duration::from_secs(15));
    assert_eq!(done.attempts, 2, "the killed run counts as an attempt");
    let computed = metric(&b.rest, "meshdeploy_jobs_computed_total").await
        + metric(&cc.rest, "meshdeploy_jobs_computed_total").await;
    assert_eq!(computed, 1.0);
    assert_eq!(cc.rest.series(&id).await.unwrap(), reference_series(&text));
    drop((b, cc));
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_worker_cannot_overwrite_the_new_owners_result() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("go");
    let a = serve(&db, dir.path(), "a", 1, 1.0).held(&hold).spawn();
    let text = paper_job(4001);
    let id = submit(&a, &text).await;
    wait_status(&a.rest, &id, JobStatus::Running).await;
    // Pause A (its worker holds the job) past its lease.
    a.signal(libc::SIGSTOP);
    let b = serve(&db, dir.path(), "b", 1, 1.0).spawn();
    let taken = wait_status(&b.rest, &id, JobStatus::Succeeded).await;
    assert_eq!(taken.attempts, 2);
    let result_b = b.rest.series(&id).await.unwrap();
    // Resume A with its hold released: its worker goes on computing the job it lost.
    std::fs::write(&hold, b"").unwrap();
    a.signal(libc::SIGCONT);
    // Give A time to finish its stale run and try to record it.
    let start = Instant::now();
    loop {
        let log = a.log();
        if log.contains("lease lost") || log.contains("lease was lost") {
            break;
        }
        assert!(
            start.elapsed() < WAIT_LIMIT,
            "A never noticed it lost the lease; log:\n{log}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The record is B's, to the letter: status, attempts, times, result.
    let after = b.rest.job(&id).await.unwrap();
    assert_eq!(after, taken, "the stalled worker changed the job record");
    assert_eq!(a.rest.series(&id).await.unwrap(), result_b);
    assert_eq!(result_b, reference_series(&text));
    drop((a, b));
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_of_one_instance_streams_a_job_computed_on_another() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // A computes nothing (no workers); B computes.
    let a = serve(&db, dir.path(), "a", 0, 10.0).spawn();
    let b = serve(&db, dir.path(), "b", 1, 10.0).spawn();
    let text = paper_job(5001);
    let id = submit(&a, &text).await;
    let mut events = a.rest.events(&id, Some(700)).await.unwrap();
    let mut names = Vec::new();
    let mut t = Vec::new();
    while let Some(event) = events.next().await {
        let event = event.unwrap();
        names.push(event.name());
        if let Event::Series(chunk) = event {
            assert_eq!(chunk.offset, t.len(), "in order");
            assert!(chunk.rows <= 700);
            t.extend_from_slice(chunk.series.f64("t").unwrap());
        }
    }
    assert_eq!(names.last(), Some(&"done"), "{names:?}");
    let want = reference_series(&text);
    assert_eq!(
        t,
        want.f64("t").unwrap(),
        "every sample exactly once, in order"
    );
    assert_eq!(metric(&a.rest, "meshdeploy_jobs_computed_total").await, 0.0);
    assert_eq!(metric(&b.rest, "meshdeploy_jobs_computed_total").await, 1.0);
    drop((a, b));
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_database_announces_new_work_and_job_changes() {
    use meshdeploy::store::{NewJob, Store};
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let store = db.store().await;
    let pool = store.notify_pool().expect("PostgreSQL listens");
    let tag: String = sqlx::query_scalar("SELECT left(md5($1), 16)")
        .bind(&db.schema)
        .fetch_one(&pool)
        .await
        .unwrap();
    let mut listener = sqlx::postgres::PgListener::connect_with(&pool)
        .await
        .unwrap();
    let (work, changes) = (
        format!("meshdeploy_work_{tag}"),
        format!("meshdeploy_changes_{tag}"),
    );
    listener
        .listen_all([work.as_str(), changes.as_str()])
        .await
        .unwrap();
    let id = uuid::Uuid::new_v4().to_string();
    let job = NewJob {
        id: id.clone(),
        hash: "h1".into(),
        name: None,
        batch_id: None,
        spec: "{}".into(),
        timeout_ms: 60_000,
        tenant: String::new(),
        key_id: None,
    };
    store.submit(&job, 1).await.unwrap();
    let mut next = async || {
        tokio::time::timeout(Duration::from_secs(10), listener.recv())
            .await
            .expect("a notification")
            .unwrap()
    };
    // Submission: new work, and a change of that job.
    let mut got: Vec<(String, String)> = Vec::new();
    for _ in 0..2 {
        let n = next().await;
        got.push((n.channel().to_string(), n.payload().to_string()));
    }
    got.sort();
    assert_eq!(
        got,
        [(changes.clone(), id.clone()), (work.clone(), String::new())]
    );
    // A claim changes its status (no new work); a heartbeat that only renews the lease
    // announces nothing, one with progress does.
    let claimed = store.claim("w", 2, 60_000).await.unwrap().unwrap();
    assert_eq!(claimed.id, id);
    let n = next().await;
    assert_eq!((n.channel(), n.payload()), (changes.as_str(), id.as_str()));
    store.heartbeat(&id, "w", 70_000, None).await.unwrap();
    store
        .heartbeat(&id, "w", 80_000, Some(("time_series", 0.5)))
        .await
        .unwrap();
    let n = next().await;
    assert_eq!((n.channel(), n.payload()), (changes.as_str(), id.as_str()));
    assert!(
        tokio::time::timeout(Duration::from_millis(300), listener.recv())
            .await
            .is_err(),
        "nothing else was announced"
    );
    drop(listener);
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_that_kills_its_worker_every_time_fails_instead_of_looping() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("never");
    let mut id = String::new();
    // Three instances in turn take the job and die with it (SIGKILL while it runs).
    for attempt in 1..=3 {
        let name = format!("a{attempt}");
        let mut a = serve(&db, dir.path(), &name, 1, 1.0).held(&hold).spawn();
        if attempt == 1 {
            id = submit(&a, &paper_job(6001)).await;
        }
        wait_job(&a.rest, &id, |j| {
            j.status == JobStatus::Running && j.attempts == attempt
        })
        .await;
        a.kill();
    }
    // The fourth claim gives up with the reason.
    let b = serve(&db, dir.path(), "b", 1, 1.0).spawn();
    let failed = wait_status(&b.rest, &id, JobStatus::Failed).await;
    assert_eq!(failed.attempts, 4);
    let error = failed.error.unwrap();
    assert!(error.contains("abandoned after 3 attempts"), "{error}");
    assert_eq!(metric(&b.rest, "meshdeploy_jobs_computed_total").await, 0.0);
    drop(b);
    db.drop().await;
}
