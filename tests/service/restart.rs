//! Durability with the real binary: a server killed with SIGKILL while a job runs is
//! started again on the same SQLite database, and the running and the queued job both
//! complete with the numbers of the engine; SIGTERM checkpoints a running job back to the
//! queue and exits 0. A job is held "running" deterministically by the server's test hook
//! (`MESHDEPLOY_HOLD_FILE`: claimed jobs wait until that file exists).

use std::path::Path;

use crate::common::process::{Serve, ServerProcess};
use crate::common::{paper_job, reference_series, wait_status};
use meshdeploy::store::JobStatus;

/// A one-worker server on the test's SQLite database, its log in a file of its own.
fn serve(dir: &Path, hold: Option<&Path>) -> ServerProcess {
    let database = format!("sqlite:{}", dir.join("jobs.db").display());
    let log = dir.join(format!("stderr-{}.log", uuid::Uuid::new_v4().simple()));
    let serve = Serve::new(&database).workers(1).log(&log, "warn");
    match hold {
        Some(hold) => serve.held(hold).spawn(),
        None => serve.spawn(),
    }
}

async fn submit(p: &ServerProcess, job: &str) -> String {
    p.rest.submit(job).await.expect("submission accepted").id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_while_running_then_restart_completes_every_job() {
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("go");
    let mut first = serve(dir.path(), Some(&hold));
    let (job_a, job_b) = (paper_job(211), paper_job(123));
    let a = submit(&first, &job_a).await;
    let b = submit(&first, &job_b).await;
    let running = wait_status(&first.rest, &a, JobStatus::Running).await;
    assert_eq!(running.attempts, 1);
    assert_eq!(
        wait_status(&first.rest, &b, JobStatus::Queued)
            .await
            .attempts,
        0
    );

    let status = first.kill();
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(libc::SIGKILL)
    );

    std::fs::write(&hold, b"").unwrap();
    let mut second = serve(dir.path(), None);
    let done_a = wait_status(&second.rest, &a, JobStatus::Succeeded).await;
    assert_eq!(
        done_a.attempts, 2,
        "the interrupted run counts as an attempt"
    );
    let done_b = wait_status(&second.rest, &b, JobStatus::Succeeded).await;
    assert_eq!(done_b.attempts, 1);
    for (id, job, n) in [(&a, &job_a, 211), (&b, &job_b, 123)] {
        let series = second.rest.series(id).await.unwrap();
        assert_eq!(series.f64("t").unwrap().len(), n);
        assert_eq!(series, reference_series(job), "the numbers of the engine");
    }
    // SIGTERM: a clean exit.
    second.signal(libc::SIGTERM);
    assert!(second.wait_exit().success());

    // The results outlive the process: readable from a third start.
    let third = serve(dir.path(), None);
    let j = third.rest.job(&a).await.unwrap();
    assert!(done_a.summary.is_some());
    assert_eq!(j.summary, done_a.summary);
    drop(third);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_checkpoints_a_running_job_back_to_the_queue() {
    let dir = tempfile::tempdir().unwrap();
    let hold = dir.path().join("go");
    let mut first = serve(dir.path(), Some(&hold));
    let job = paper_job(77);
    let a = submit(&first, &job).await;
    wait_status(&first.rest, &a, JobStatus::Running).await;
    first.signal(libc::SIGTERM);
    assert!(first.wait_exit().success(), "exit 0 after SIGTERM");

    let second = serve(dir.path(), Some(&hold));
    // Back in the queue with the attempt not counted; held again, so it is running now.
    let j = wait_status(&second.rest, &a, JobStatus::Running).await;
    assert_eq!(j.attempts, 1, "the checkpoint did not count as an attempt");
    std::fs::write(&hold, b"").unwrap();
    wait_status(&second.rest, &a, JobStatus::Succeeded).await;
    assert_eq!(
        second.rest.series(&a).await.unwrap(),
        reference_series(&job)
    );
    drop(second);
}
