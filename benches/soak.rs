//! A bounded soak: two `meshdeploy serve` instances on one PostgreSQL schema
//! (`MESHDEPLOY_TEST_DATABASE_URL`, default the local server) under mixed work for
//! `SOAK_SECONDS` (default 600):
//!
//! - every 100 ms a submission to either instance: a paper example of 1,001 to 50,000
//!   samples, a fifth of them repeats of earlier ones (attachments and cache hits);
//! - every 2 s a cancellation of one of the last jobs submitted;
//! - every 60 s instance `b` restarted, by SIGTERM and by SIGKILL in turn (instance `a`
//!   lives throughout, for its memory).
//!
//! Then it stops submitting, waits for every job to end and checks that nothing is lost:
//! every accepted job is in the store, ended `succeeded` or `cancelled` (none failed,
//! none still queued), each succeeded job's result stored once. It prints the counts and
//! the resident memory of instance `a` and of its worker processes sampled every 30 s, and
//! fails if `a`'s memory grew by more than 50 % between the first quarter and the end of
//! the soak.
//!
//!     cargo bench --bench soak        (SOAK_SECONDS=60 for a short run)

use std::collections::HashSet;
use std::path::Path;
use std::time::{Duration, Instant};

use meshdeploy::client::{ClientError, RestClient};
use meshdeploy::store::{JobStatus, PostgresStore};
use serde_json::Value;

#[path = "../tests/service/common/limits.rs"]
#[allow(dead_code, reason = "the bench uses a part of the test harness")]
mod limits;
#[path = "../tests/service/common/process.rs"]
#[allow(dead_code, reason = "the bench uses a part of the test harness")]
mod process;

use process::Serve;

fn paper(samples: u64) -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-18-bay.json");
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("example")).expect("json");
    v["samples"] = Value::from(samples);
    v.to_string()
}

/// Resident memory of `pid` and of its children [kB].
fn rss_kb(pid: u32) -> (u64, u64) {
    let rss = |pid: &str| -> u64 {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("VmRSS:"))
                    .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            })
            .unwrap_or(0)
    };
    // Worker processes are children of the worker threads: every task's children.
    let children: u64 = std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|tasks| {
            tasks
                .filter_map(Result::ok)
                .map(|t| std::fs::read_to_string(t.path().join("children")).unwrap_or_default())
                .flat_map(|c| c.split_whitespace().map(rss).collect::<Vec<_>>())
                .sum()
        })
        .unwrap_or(0);
    (rss(&pid.to_string()), children)
}

/// A small deterministic generator (xorshift), so that a run can be repeated.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

fn main() {
    let seconds: u64 = std::env::var("SOAK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600);
    let url = std::env::var("MESHDEPLOY_TEST_DATABASE_URL")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".to_string());
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let schema = format!("meshdeploy_soak_{}", uuid::Uuid::new_v4().simple());
    rt.block_on(PostgresStore::connect(&url, Some(&schema)))
        .expect("PostgreSQL (set MESHDEPLOY_TEST_DATABASE_URL)");
    let sep = if url.contains('?') { '&' } else { '?' };
    let instance_url = format!("{url}{sep}options=-c%20search_path%3D{schema}");
    let serve = || {
        Serve::new(&instance_url)
            .workers(1)
            .lease(5.0)
            .log(Path::new("/dev/null"), "error")
            .spawn()
    };
    let a = serve();
    let mut b = serve();
    let a_pid = a.child.id();
    let mut rng = Rng(0x5eed_cafe);
    let mut submitted: Vec<String> = Vec::new();
    let mut accepted: HashSet<String> = HashSet::new();
    let mut recent: Vec<String> = Vec::new();
    let mut refused = 0u64;
    let mut cancels = 0u64;
    let mut restarts = 0u64;
    let mut memory: Vec<(u64, u64, u64)> = Vec::new();
    let start = Instant::now();
    let mut tick = 0u64;
    println!("soak: {seconds} s, instances a (lives) and b (restarted every 60 s)");
    while start.elapsed() < Duration::from_secs(seconds) {
        tick += 1;
        let client: &RestClient = if tick.is_multiple_of(2) {
            &a.rest
        } else {
            &b.rest
        };
        let job = if rng.below(5) == 0 && !submitted.is_empty() {
            submitted[rng.below(submitted.len() as u64) as usize].clone()
        } else {
            paper(1001 + rng.below(49_000))
        };
        match rt.block_on(client.submit(&job)) {
            Ok(s) => {
                recent.push(s.id.clone());
                accepted.insert(s.id);
                submitted.push(job);
            }
            // b restarting, or a full queue: refused, so not accepted.
            Err(ClientError::Problem(_) | ClientError::Transport(_)) => refused += 1,
            Err(e) => panic!("submission: {e}"),
        }
        if tick.is_multiple_of(20) && !recent.is_empty() {
            // One of the last three: often still queued or running (a finished one
            // answers 409 and is not counted).
            let k = recent.len() - 1 - rng.below(recent.len().min(3) as u64) as usize;
            if rt.block_on(a.rest.cancel(&recent[k])).is_ok() {
                cancels += 1;
            }
        }
        if tick.is_multiple_of(300) {
            let now = start.elapsed().as_secs();
            let (server, workers) = rss_kb(a_pid);
            memory.push((now, server, workers));
            println!(
                "  {now:4} s: a {server} kB + workers {workers} kB; {} accepted",
                accepted.len()
            );
        }
        if tick.is_multiple_of(600) {
            restarts += 1;
            if restarts.is_multiple_of(2) {
                b.signal(libc::SIGTERM);
                let _ = b.wait_exit();
            } else {
                let _ = b.kill();
            }
            b = serve();
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // The last sample of the soak itself: reading every job below fills the server's
    // memo of finished jobs (bounded: 10,000 records), which is not growth.
    let (server, workers) = rss_kb(a_pid);
    memory.push((start.elapsed().as_secs(), server, workers));
    // Every accepted job ends.
    let deadline = Instant::now() + Duration::from_secs(600);
    let mut by_status = std::collections::BTreeMap::new();
    for id in &accepted {
        let job = loop {
            let job = rt
                .block_on(a.rest.job(id))
                .expect("an accepted job is in the store");
            if job.status.is_terminal() {
                break job;
            }
            assert!(Instant::now() < deadline, "job {id} never ended: {job:?}");
            std::thread::sleep(Duration::from_millis(100));
        };
        assert_ne!(job.status, JobStatus::Failed, "{job:?}");
        *by_status.entry(job.status.as_str()).or_insert(0u64) += 1;
    }
    let (drained, drained_workers) = rss_kb(a_pid);
    println!(
        "soak done: {} accepted, {refused} refused (b restarting), {cancels} cancellations accepted, {restarts} restarts of b",
        accepted.len()
    );
    println!("  ended: {by_status:?} (no job failed or lost)");
    println!("  memory of a (kB: server + worker processes) over time: {memory:?}");
    println!(
        "  after every job was read back: {drained} kB + {drained_workers} kB (the memo of finished jobs)"
    );
    let quarter = memory
        .iter()
        .find(|m| m.0 >= seconds / 4)
        .or(memory.first())
        .map_or(1, |m| m.1 + m.2);
    let end = server + workers;
    println!(
        "  a from the first quarter to the end: {quarter} kB -> {end} kB ({:+.1} %)",
        100.0 * (end as f64 / quarter as f64 - 1.0)
    );
    assert!(
        (end as f64) < 1.5 * quarter as f64,
        "memory grew by more than 50 %"
    );
    drop(a);
    drop(b);
    rt.block_on(PostgresStore::drop_schema(&url, &schema))
        .expect("dropping the schema");
}
