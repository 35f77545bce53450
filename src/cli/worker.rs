//! `meshdeploy worker`: a worker process of `meshdeploy serve`, which starts one per
//! worker and talks to it over stdin and stdout (`meshdeploy_service::service::isolation`).
//! Not for use by hand.

use std::process::ExitCode;

use clap::Args;

use meshdeploy_engine::cost::parse_bytes;
use meshdeploy_service::service::isolation::worker_main;
use meshdeploy_service::service::physics::{Budgets, PhysicsEngine};

/// Options of `meshdeploy worker`.
#[derive(Debug, Clone, Args)]
pub struct WorkerArgs {
    /// The process's memory limit (bytes, or with K, M, G: `8GiB`); none by default.
    #[arg(long)]
    pub memory_limit: Option<String>,
}

/// Computes the jobs the server sends until it closes stdin.
pub fn run(args: &WorkerArgs) -> ExitCode {
    let limit = match args.memory_limit.as_deref().map(parse_bytes).transpose() {
        Ok(limit) => limit,
        Err(e) => {
            eprintln!("error: --memory-limit: {e}");
            return ExitCode::from(2);
        }
    };
    // The server admitted the job against its budgets before it queued it.
    let engine = PhysicsEngine::new(Budgets {
        max_job_memory: u64::MAX,
        max_result_bytes: u64::MAX,
    });
    worker_main(engine, limit)
}
