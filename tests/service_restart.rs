//! Durability with the real binary: a server killed with SIGKILL while a job runs is
//! started again on the same SQLite database, and the running and the queued job both
//! complete with the numbers of the engine; SIGTERM checkpoints a running job back to the
//! queue and exits 0. A job is held "running" deterministically by the server's test hook
//! (`MESHDEPLOY_HOLD_FILE`: claimed jobs wait until that file exists).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use meshdeploy::engine::{self, RunContext, parse_job};
use serde_json::Value;
use service_common::paper_job;

mod service_common;

const EXE: &str = env!("CARGO_BIN_EXE_meshdeploy");
/// How long a server may take to exit after SIGKILL or SIGTERM (a checkpoint is one
/// store write; this is generous for a loaded machine).
const EXIT_LIMIT: Duration = Duration::from_secs(60);

struct Proc {
    child: Child,
    http: String,
}

/// A server left running by a failed assertion is killed, not leaked.
impl Drop for Proc {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Waits at most `limit` for the server to exit, so that a server that ignores its signal
/// fails the test instead of hanging it.
fn wait_exit(p: &mut Proc, limit: Duration) -> std::process::ExitStatus {
    let deadline = std::time::Instant::now() + limit;
    loop {
        if let Some(status) = p.child.try_wait().unwrap() {
            return status;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the server did not exit within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn serve(dir: &Path, hold: Option<&Path>) -> Proc {
    let mut cmd = Command::new(EXE);
    cmd.args([
        "serve",
        "--http",
        "127.0.0.1:0",
        "--grpc",
        "127.0.0.1:0",
        "--workers",
        "1",
        "--database",
    ])
    .arg(format!("sqlite:{}", dir.join("jobs.db").display()))
    .env("RUST_LOG", "warn")
    .stdout(Stdio::piped())
    .stderr(std::fs::File::create(dir.join(format!("stderr-{}.log", rand_suffix()))).unwrap());
    match hold {
        Some(h) => cmd.env("MESHDEPLOY_HOLD_FILE", h),
        None => cmd.env_remove("MESHDEPLOY_HOLD_FILE"),
    };
    let mut child = cmd.spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    // "listening http=ADDR grpc=ADDR"
    let http = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("http="))
        .unwrap_or_else(|| panic!("no address in {line:?}"));
    Proc {
        http: format!("http://{http}"),
        child,
    }
}

fn rand_suffix() -> String {
    uuid::Uuid::new_v4().simple().to_string()
}

async fn submit(c: &reqwest::Client, p: &Proc, job: &str) -> String {
    let r = c
        .post(format!("{}/v1/jobs", p.http))
        .body(job.to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string()
}

async fn wait_status(c: &reqwest::Client, p: &Proc, id: &str, status: &str) -> Value {
    for _ in 0..1000 {
        let j: Value = c
            .get(format!("{}/v1/jobs/{id}", p.http))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if j["status"] == status {
            return j;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("job {id} never became {status}");
}

async fn series(c: &reqwest::Client, p: &Proc, id: &str) -> Value {
    let url = format!("{}/v1/jobs/{id}/series", p.http);
    c.get(url).send().await.unwrap().json().await.unwrap()
}

fn reference(job: &str) -> Value {
    let out = engine::run(&parse_job(job).unwrap(), &RunContext::silent()).unwrap();
    serde_json::to_value(&out.series).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_while_running_then_restart_completes_every_job() {
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("go");
    let c = reqwest::Client::new();
    let mut first = serve(dir.path(), Some(&hold));
    let (job_a, job_b) = (paper_job(211), paper_job(123));
    let a = submit(&c, &first, &job_a).await;
    let b = submit(&c, &first, &job_b).await;
    let running = wait_status(&c, &first, &a, "running").await;
    assert_eq!(running["attempts"], 1);
    assert_eq!(wait_status(&c, &first, &b, "queued").await["attempts"], 0);

    first.child.kill().unwrap(); // SIGKILL
    let status = wait_exit(&mut first, EXIT_LIMIT);
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(libc::SIGKILL)
    );

    std::fs::write(&hold, b"").unwrap();
    let mut second = serve(dir.path(), None);
    let done_a = wait_status(&c, &second, &a, "succeeded").await;
    assert_eq!(
        done_a["attempts"], 2,
        "the interrupted run counts as an attempt"
    );
    let done_b = wait_status(&c, &second, &b, "succeeded").await;
    assert_eq!(done_b["attempts"], 1);
    for (id, job, n) in [(&a, &job_a, 211), (&b, &job_b, 123)] {
        let series = series(&c, &second, id).await;
        assert_eq!(series["t"].as_array().unwrap().len(), n);
        assert_eq!(series, reference(job), "the numbers of the engine");
    }
    // SIGTERM: a clean exit.
    unsafe { libc::kill(second.child.id() as i32, libc::SIGTERM) };
    assert!(wait_exit(&mut second, EXIT_LIMIT).success());

    // The results outlive the process: readable from a third start.
    let third = serve(dir.path(), None);
    let j: Value = c
        .get(format!("{}/v1/jobs/{a}", third.http))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(j["summary"], done_a["summary"]);
    drop(third);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_checkpoints_a_running_job_back_to_the_queue() {
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("go");
    let c = reqwest::Client::new();
    let mut first = serve(dir.path(), Some(&hold));
    let job = paper_job(77);
    let a = submit(&c, &first, &job).await;
    wait_status(&c, &first, &a, "running").await;
    unsafe { libc::kill(first.child.id() as i32, libc::SIGTERM) };
    assert!(
        wait_exit(&mut first, EXIT_LIMIT).success(),
        "exit 0 after SIGTERM"
    );

    let second = serve(dir.path(), Some(&hold));
    // Back in the queue with the attempt not counted; held again, so it is running now.
    let j = wait_status(&c, &second, &a, "running").await;
    assert_eq!(
        j["attempts"], 1,
        "the checkpoint did not count as an attempt"
    );
    std::fs::write(&hold, b"").unwrap();
    wait_status(&c, &second, &a, "succeeded").await;
    assert_eq!(series(&c, &second, &a).await, reference(&job));
    drop(second);
}
