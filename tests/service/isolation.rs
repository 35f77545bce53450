//! Poison jobs fail alone: with worker processes (the default of `meshdeploy serve`), a
//! job that aborts its process, one that runs out of the process's memory limit and one
//! that never returns each fail with their own cause after their own attempts, while the
//! three ordinary jobs submitted with them succeed at their first attempt with the
//! engine's numbers, and the server keeps serving; on SQLite and on PostgreSQL.

use std::path::Path;

use crate::common::postgres::TestDatabase;
use crate::common::process::Serve;
use crate::common::{paper_job, reference_series, wait_job};
use meshdeploy::store::JobStatus;

fn named(name: &str, samples: usize) -> String {
    let mut job: serde_json::Value = serde_json::from_str(&paper_job(samples)).unwrap();
    job["name"] = name.into();
    job.to_string()
}

async fn poison_jobs_fail_alone(database: &str, dir: &Path) {
    let log = dir.join("stderr.log");
    let p = Serve::new(database)
        .workers(2)
        .option("--job-timeout", 10)
        // Admitted by the budget, yet beyond the process's limit: 10^7 samples need
        // about 3 GB.
        .option("--max-job-memory", "64GiB")
        .option("--worker-memory", "256MiB")
        .faults()
        .log(&log, "warn")
        .spawn();
    let abort = p
        .rest
        .submit(&named("fault: abort", 1001))
        .await
        .unwrap()
        .id;
    let oom = p.rest.submit(&paper_job(10_000_000)).await.unwrap().id;
    let hang = p.rest.submit(&named("fault: hang", 1002)).await.unwrap().id;
    let good: Vec<(String, String)> = {
        let mut good = Vec::new();
        for samples in [1003, 1004, 1005] {
            let job = paper_job(samples);
            good.push((p.rest.submit(&job).await.unwrap().id, job));
        }
        good
    };
    let ended = |id: String| {
        let rest = p.rest.clone();
        async move { wait_job(&rest, &id, |j| j.status.is_terminal()).await }
    };
    for (id, job) in &good {
        let done = ended(id.clone()).await;
        assert_eq!(
            (done.status, done.attempts, done.error.as_deref()),
            (JobStatus::Succeeded, 1, None),
            "log:\n{}",
            p.log()
        );
        assert_eq!(p.rest.series(id).await.unwrap(), reference_series(job));
    }
    let abort = ended(abort).await;
    assert_eq!((abort.status, abort.attempts), (JobStatus::Failed, 3));
    assert_eq!(
        abort.error.as_deref(),
        Some("the worker process died of signal 6 (SIGABRT, an abort) (attempt 3 of 3)")
    );
    let oom = ended(oom).await;
    assert_eq!(
        (oom.status, oom.attempts),
        (JobStatus::Failed, 3),
        "{:?}",
        oom.error
    );
    let error = oom.error.unwrap();
    assert!(
        error.starts_with("ran out of memory: limit 256.0 MiB (memory allocation of ")
            && error.ends_with(" bytes failed) (attempt 3 of 3)"),
        "{error}"
    );
    let hang = ended(hang).await;
    assert_eq!(
        (hang.status, hang.attempts, hang.error.as_deref()),
        (
            JobStatus::Failed,
            1,
            Some("exceeded the time limit of 10.000 s")
        )
    );
    // The server survived all of it and computes the next job.
    let job = paper_job(1006);
    let next = p.rest.submit(&job).await.unwrap().id;
    let next = ended(next).await;
    assert_eq!((next.status, next.attempts), (JobStatus::Succeeded, 1));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poison_jobs_fail_alone_on_sqlite() {
    let dir = tempfile::tempdir().unwrap();
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    poison_jobs_fail_alone(&database, dir.path()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poison_jobs_fail_alone_on_postgres() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    poison_jobs_fail_alone(&db.server_url(), dir.path()).await;
    db.drop().await;
}
