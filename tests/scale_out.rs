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
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use meshdeploy::engine::{self, RunContext, parse_job};
use meshdeploy::store::PostgresStore;
use serde_json::Value;

mod service_common;
use service_common::{metric_value, paper_job, sse_events};

const EXE: &str = env!("CARGO_BIN_EXE_meshdeploy");

/// A schema of its own on the test database.
struct Db {
    url: String,
    schema: String,
}

impl Db {
    async fn new() -> Option<Db> {
        let Ok(url) = std::env::var("MESHDEPLOY_TEST_DATABASE_URL") else {
            assert!(
                std::env::var_os("CI").is_none(),
                "MESHDEPLOY_TEST_DATABASE_URL must be set under CI"
            );
            eprintln!("MESHDEPLOY_TEST_DATABASE_URL not set: scale-out test skipped");
            return None;
        };
        let schema = format!("meshdeploy_scale_{}", uuid::Uuid::new_v4().simple());
        // Create and migrate the schema once, before the instances start.
        PostgresStore::connect(&url, Some(&schema)).await.unwrap();
        Some(Db { url, schema })
    }

    /// The URL the instances use: every connection on this schema.
    fn instance_url(&self) -> String {
        let sep = if self.url.contains('?') { '&' } else { '?' };
        format!(
            "{}{sep}options=-c%20search_path%3D{}",
            self.url, self.schema
        )
    }

    async fn drop(self) {
        PostgresStore::drop_schema(&self.url, &self.schema)
            .await
            .unwrap();
    }
}

/// One `meshdeploy serve` process; killed when dropped (also when a test fails).
struct Instance {
    child: Child,
    http: String,
    log: PathBuf,
}

impl Drop for Instance {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Options<'a> {
    workers: usize,
    lease_s: f64,
    hold: Option<&'a Path>,
}

impl<'a> Options<'a> {
    /// `workers` worker threads, a lease of `lease_s` seconds, no hold.
    fn new(workers: usize, lease_s: f64) -> Self {
        Options {
            workers,
            lease_s,
            hold: None,
        }
    }
    /// Claimed jobs wait, marked running, until `hold` exists (the server's test hook).
    fn held(self, hold: &'a Path) -> Self {
        Options {
            hold: Some(hold),
            ..self
        }
    }
}

fn serve(db: &Db, dir: &Path, name: &str, o: &Options) -> Instance {
    let log = dir.join(format!("{name}.log"));
    let mut cmd = Command::new(EXE);
    cmd.args(["serve", "--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0"])
        .arg("--workers")
        .arg(o.workers.to_string())
        .arg("--lease")
        .arg(o.lease_s.to_string())
        .arg("--database")
        .arg(db.instance_url())
        .env("RUST_LOG", "meshdeploy=debug,meshdeploy_service=debug,meshdeploy_engine=debug,warn")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).unwrap());
    match o.hold {
        Some(h) => cmd.env("MESHDEPLOY_HOLD_FILE", h),
        None => cmd.env_remove("MESHDEPLOY_HOLD_FILE"),
    };
    let mut child = cmd.spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let http = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("http="))
        .unwrap_or_else(|| {
            panic!(
                "{name}: no address in {line:?}; log: {}",
                std::fs::read_to_string(&log).unwrap_or_default()
            )
        })
        .to_string();
    Instance {
        child,
        http: format!("http://{http}"),
        log,
    }
}

async fn submit(c: &reqwest::Client, i: &Instance, job: &str) -> Value {
    let r = c
        .post(format!("{}/v1/jobs", i.http))
        .body(job.to_string())
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    let v: Value = r.json().await.unwrap();
    assert!(status == 202 || status == 200, "{status}: {v}");
    v
}

async fn job(c: &reqwest::Client, i: &Instance, id: &str) -> Value {
    c.get(format!("{}/v1/jobs/{id}", i.http))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

async fn wait_status(c: &reqwest::Client, i: &Instance, id: &str, status: &str) -> Value {
    let start = Instant::now();
    loop {
        let j = job(c, i, id).await;
        if j["status"] == status {
            return j;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "job {id} never became {status}: {j}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn metric(c: &reqwest::Client, i: &Instance, name: &str) -> f64 {
    let text = c
        .get(format!("{}/metrics", i.http))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    metric_value(&text, name).unwrap_or(0.0)
}

fn reference_series(job: &str) -> Value {
    let out = engine::run(&parse_job(job).unwrap(), &RunContext::silent()).unwrap();
    serde_json::to_value(&out.series).unwrap()
}

async fn series(c: &reqwest::Client, i: &Instance, id: &str) -> Value {
    c.get(format!("{}/v1/jobs/{id}/series", i.http))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_instances_compute_every_distinct_job_exactly_once() {
    let Some(db) = Db::new().await else { return };
    let dir = tempfile::tempdir().unwrap();
    let o = Options::new(1, 10.0);
    let instances: Vec<Instance> = ["a", "b", "c"]
        .iter()
        .map(|n| serve(&db, dir.path(), n, &o))
        .collect();
    let c = reqwest::Client::new();
    // 50 distinct jobs, each submitted 4 times, all 200 at once and spread over the three
    // instances so that identical ones race each other on different instances.
    let distinct: Vec<String> = (0..50).map(|k| paper_job(2001 + k)).collect();
    let mut tasks = Vec::new();
    for copy in 0..4 {
        for (k, job) in distinct.iter().enumerate() {
            let c = c.clone();
            let url = instances[(k + copy) % 3].http.clone();
            let job = job.clone();
            tasks.push(tokio::spawn(async move {
                let r = c
                    .post(format!("{url}/v1/jobs"))
                    .body(job)
                    .send()
                    .await
                    .unwrap();
                let status = r.status().as_u16();
                let v: Value = r.json().await.unwrap();
                assert!(status == 202 || status == 200, "{status}: {v}");
                (k, v)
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
    let mut summaries: HashMap<usize, Value> = HashMap::new();
    for (n, (k, v)) in submissions.iter().enumerate() {
        let id = v["id"].as_str().unwrap();
        let done = wait_status(&c, &instances[n % 3], id, "succeeded").await;
        by_job
            .entry(*k)
            .or_default()
            .insert(done["hash"].as_str().unwrap().to_string());
        let s = summaries
            .entry(*k)
            .or_insert_with(|| done["summary"].clone());
        assert_eq!(*s, done["summary"], "job {k}: same parameters, same result");
    }
    assert!(by_job.values().all(|h| h.len() == 1), "one hash per job");
    let hashes: HashSet<_> = by_job.values().flatten().collect();
    assert_eq!(hashes.len(), 50, "distinct jobs have distinct hashes");
    // Computed exactly once each, across the three instances.
    let mut computed = 0.0;
    for i in &instances {
        computed += metric(&c, i, "meshdeploy_jobs_computed_total").await;
    }
    assert_eq!(computed, 50.0, "each distinct job computed once");
    // The numbers are the engine's.
    for k in [0, 17, 49] {
        let id = submissions.iter().find(|(j, _)| *j == k).unwrap().1["id"]
            .as_str()
            .unwrap()
            .to_string();
        assert_eq!(
            series(&c, &instances[k % 3], &id).await,
            reference_series(&distinct[k])
        );
    }
    drop(instances);
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_instances_job_finishes_on_another_after_its_lease() {
    let Some(db) = Db::new().await else { return };
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("go");
    let c = reqwest::Client::new();
    // A claims the job and holds it "running" (test hook) until it is killed.
    let mut a = serve(&db, dir.path(), "a", &Options::new(1, 1.0).held(&hold));
    let text = paper_job(3001);
    let id = submit(&c, &a, &text).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    let running = wait_status(&c, &a, &id, "running").await;
    assert_eq!(running["attempts"], 1);
    let o = Options::new(1, 1.0);
    let b = serve(&db, dir.path(), "b", &o);
    let cc = serve(&db, dir.path(), "c", &o);
    // Still A's while A renews its lease.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(job(&c, &b, &id).await["status"], "running");
    a.child.kill().unwrap(); // SIGKILL
    a.child.wait().unwrap();
    let killed = Instant::now();
    let done = wait_status(&c, &b, &id, "succeeded").await;
    assert!(killed.elapsed() < Duration::from_secs(15));
    assert_eq!(done["attempts"], 2, "the killed run counts as an attempt");
    let computed = metric(&c, &b, "meshdeploy_jobs_computed_total").await
        + metric(&c, &cc, "meshdeploy_jobs_computed_total").await;
    assert_eq!(computed, 1.0);
    assert_eq!(series(&c, &cc, &id).await, reference_series(&text));
    drop((b, cc));
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_worker_cannot_overwrite_the_new_owners_result() {
    let Some(db) = Db::new().await else { return };
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("go");
    let c = reqwest::Client::new();
    let a = serve(&db, dir.path(), "a", &Options::new(1, 1.0).held(&hold));
    let text = paper_job(4001);
    let id = submit(&c, &a, &text).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    wait_status(&c, &a, &id, "running").await;
    // Pause A (its worker holds the job) past its lease.
    let pid = a.child.id() as i32;
    // SAFETY: plain signal to our own child process.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
    let b = serve(&db, dir.path(), "b", &Options::new(1, 1.0));
    let taken = wait_status(&c, &b, &id, "succeeded").await;
    assert_eq!(taken["attempts"], 2);
    let result_b = series(&c, &b, &id).await;
    // Resume A with its hold released: its worker goes on computing the job it lost.
    std::fs::write(&hold, b"").unwrap();
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGCONT) }, 0);
    // Give A time to finish its stale run and try to record it.
    let start = Instant::now();
    loop {
        let log = std::fs::read_to_string(&a.log).unwrap_or_default();
        if log.contains("lease lost") || log.contains("lease was lost") {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "A never noticed it lost the lease; log:\n{log}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The record is B's, to the letter: status, attempts, times, result.
    let after = job(&c, &b, &id).await;
    assert_eq!(after, taken, "the stalled worker changed the job record");
    assert_eq!(series(&c, &a, &id).await, result_b);
    assert_eq!(result_b, reference_series(&text));
    drop((a, b));
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_of_one_instance_streams_a_job_computed_on_another() {
    let Some(db) = Db::new().await else { return };
    let dir = tempfile::tempdir().unwrap();
    let c = reqwest::Client::new();
    // A computes nothing (no workers); B computes.
    let a = serve(&db, dir.path(), "a", &Options::new(0, 10.0));
    let b = serve(&db, dir.path(), "b", &Options::new(1, 10.0));
    let text = paper_job(5001);
    let id = submit(&c, &a, &text).await["id"]
        .as_str()
        .unwrap()
        .to_string();
    let body = c
        .get(format!("{}/v1/jobs/{id}/events?chunk_rows=700", a.http))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let events = sse_events(&body);
    assert_eq!(events.last().unwrap().0, "done", "{body}");
    let mut t = Vec::new();
    let mut next = 0usize;
    for (event, data) in &events {
        if event == "series" {
            let chunk: Value = serde_json::from_str(data).unwrap();
            assert_eq!(chunk["offset"].as_u64().unwrap() as usize, next, "in order");
            let rows = chunk["series"]["t"].as_array().unwrap();
            next += rows.len();
            t.extend(rows.iter().map(|v| v.as_f64().unwrap()));
        }
    }
    let want = reference_series(&text);
    let want_t: Vec<f64> = want["t"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(t, want_t, "every sample exactly once, in order");
    assert_eq!(metric(&c, &a, "meshdeploy_jobs_computed_total").await, 0.0);
    assert_eq!(metric(&c, &b, "meshdeploy_jobs_computed_total").await, 1.0);
    drop((a, b));
    db.drop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_database_announces_new_work_and_job_changes() {
    use meshdeploy::store::{NewJob, Store};
    let Some(db) = Db::new().await else { return };
    let store = PostgresStore::connect(&db.url, Some(&db.schema))
        .await
        .unwrap();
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
    let Some(db) = Db::new().await else { return };
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("never");
    let c = reqwest::Client::new();
    let held = Options::new(1, 1.0).held(&hold);
    let mut id = String::new();
    // Three instances in turn take the job and die with it (SIGKILL while it runs).
    for attempt in 1..=3 {
        let mut a = serve(&db, dir.path(), &format!("a{attempt}"), &held);
        if attempt == 1 {
            id = submit(&c, &a, &paper_job(6001)).await["id"]
                .as_str()
                .unwrap()
                .to_string();
        }
        let start = Instant::now();
        loop {
            let j = job(&c, &a, &id).await;
            if j["status"] == "running" && j["attempts"] == attempt {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "attempt {attempt}: {j}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        a.child.kill().unwrap();
        a.child.wait().unwrap();
    }
    // The fourth claim gives up with the reason.
    let b = serve(&db, dir.path(), "b", &Options::new(1, 1.0));
    let failed = wait_status(&c, &b, &id, "failed").await;
    assert_eq!(failed["attempts"], 4);
    let error = failed["error"].as_str().unwrap();
    assert!(error.contains("abandoned after 3 attempts"), "{error}");
    assert_eq!(metric(&c, &b, "meshdeploy_jobs_computed_total").await, 0.0);
    drop(b);
    db.drop().await;
}
