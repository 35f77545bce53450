//! One worker: an OS thread that claims jobs from the store and computes them, so
//! CPU-bound work never runs on the async runtime. With [`super::isolation`] configured
//! (`meshdeploy serve` does), the worker hands each job's text to its own worker process
//! and waits for its answer; a process that dies fails or retries that job alone. Without
//! it the worker runs the engine on itself, from the prepared job its submission left in
//! this process ([`super::Handoff`]) or prepared once from its stored text (submitted by
//! another process, before a restart, or dropped from the handoff). Store calls are made through the
//! runtime handle (`block_on` from this non-runtime thread); the lease renewal, progress
//! writes, cancel checks and the time limit run in a heartbeat task on the runtime.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use tokio::runtime::Handle;
use tokio::sync::oneshot;

use super::engine::{AnyEngine, AnyJob};
use super::isolation::WorkerProcess;
use super::{RunFailure, RunHooks, Running, Service, StopReason, lock, ms, now_ms, panic_message};
use crate::store::{Claimed, EncodedSeries, Ending, Heartbeat, NewResult};
use meshdeploy_engine::Phase;

/// Runs worker `n` until the service stops, starting it again should it ever panic: a
/// defect of the service loses a moment of one worker, not the worker for good.
pub(super) fn supervise(svc: Arc<Service>, rt: Handle, n: usize) {
    let mut pause = svc.config.poll;
    loop {
        let (svc2, rt2) = (Arc::clone(&svc), rt.clone());
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(svc2, rt2, n))) {
            Ok(()) => return,
            // Stopping (or the runtime gone under a stopping service): nothing to restart.
            Err(_) if *svc.stopping.borrow() => return,
            Err(panic) => {
                tracing::error!(worker = n, panic = %panic_message(&panic), "worker panicked; restarting it");
                std::thread::sleep(pause);
                pause = (pause * 2).min(std::time::Duration::from_secs(10));
            }
        }
    }
}

fn run(svc: Arc<Service>, rt: Handle, n: usize) {
    let worker = format!("{}/{n}", svc.instance);
    let mut stop = svc.stopping.subscribe();
    let lease_ms = ms(svc.config.lease);
    let mut process = svc
        .config
        .isolation
        .clone()
        .map(|isolation| WorkerProcess::new(isolation, worker.clone()));
    if let Some(process) = &mut process {
        process.warm();
    }
    loop {
        if *stop.borrow() {
            break;
        }
        match rt.block_on(svc.store.claim(&worker, now_ms(), lease_ms)) {
            Ok(Some(job)) => run_job(&svc, &rt, &worker, process.as_mut(), job),
            Ok(None) => {
                let poll = svc.config.poll;
                rt.block_on(async {
                    tokio::select! {
                        () = svc.work.notified() => {}
                        _ = stop.changed() => {}
                        () = tokio::time::sleep(poll) => {}
                    }
                });
            }
            Err(e) => {
                tracing::error!(%worker, error = %e, "claiming a job failed; retrying");
                // The timer is made inside the runtime: this thread is not one of its own.
                let poll = svc.config.poll;
                rt.block_on(async move { tokio::time::sleep(poll).await });
            }
        }
    }
    tracing::debug!(%worker, "worker stopped");
}

#[tracing::instrument(name = "job", skip_all, fields(job = %job.id, attempt = job.attempts))]
fn run_job(
    svc: &Arc<Service>,
    rt: &Handle,
    worker: &str,
    process: Option<&mut WorkerProcess>,
    job: Claimed,
) {
    let changed = || {
        let _ = svc.changes.send(job.id.clone());
    };
    let finish = |ending: Ending, error: &str| {
        match rt.block_on(svc.store.finish(&job.id, worker, ending, error, now_ms())) {
            Ok(true) => svc.metrics.finished(ending_label(ending)),
            Ok(false) => tracing::warn!("lease lost before the job could be finished"),
            Err(e) => tracing::error!(error = %e, "recording the end of a job failed"),
        }
        changed();
    };
    changed();
    let prepared = lock(&svc.handoff).take(&job.id);
    if job.attempts > svc.config.max_attempts {
        finish(
            Ending::Failed,
            &format!(
                "abandoned after {} attempts: the job was interrupted (worker crash or lost lease) every time",
                svc.config.max_attempts
            ),
        );
        return;
    }
    if job.cancel_requested {
        finish(Ending::Cancelled, "cancelled by request");
        return;
    }
    // An identical job may have finished between this one's submission and its claim.
    match rt.block_on(svc.store.result_samples(&job.hash)) {
        Ok(Some(_)) => {
            match rt.block_on(svc.store.complete(&job.id, worker, None, now_ms())) {
                Ok(true) => {
                    svc.metrics.cache_hits.inc();
                    svc.metrics.finished("succeeded");
                }
                // The result found is most likely that of the worker that took this job
                // over while this one was stalled before its lookup.
                Ok(false) => tracing::warn!("lease lost before the cached result was recorded"),
                Err(e) => tracing::error!(error = %e, "recording a cached result failed"),
            }
            changed();
            return;
        }
        Ok(None) => {}
        Err(e) => tracing::error!(error = %e, "looking up the result cache failed"),
    }

    let running = Arc::new(Running::new());
    lock(&svc.running).insert(job.id.clone(), Arc::clone(&running));
    // A shutdown that began after the claim but before the insertion did not see this job
    // in `running`: checkpoint it here. Shutdown raises `stopping` before it takes the lock,
    // so one of the two always sees the other.
    if *svc.stopping.borrow() {
        running.stop(StopReason::Checkpoint);
    }
    let (done_tx, done_rx) = oneshot::channel::<()>();
    let beat = rt.spawn(heartbeat(
        Arc::clone(svc),
        worker.to_string(),
        job.id.clone(),
        Arc::clone(&running),
        Duration::from_millis(u64::try_from(job.timeout_ms).unwrap_or(0)),
        done_rx,
    ));

    let held = hold(svc, &running);
    let started = Instant::now();
    let outcome = if !held {
        Outcome::Cancelled
    } else if let Some(process) = process {
        process.run(&job.spec, &running)
    } else {
        in_this_process(svc, &job, prepared, &running)
    };
    let elapsed = started.elapsed();
    let _ = done_tx.send(());
    let _ = rt.block_on(beat);
    lock(&svc.running).remove(&job.id);

    // A cancel flag wins over a result that raced it only if the engine stopped.
    match outcome {
        Outcome::Done { summary, series } => {
            let result = NewResult {
                hash: job.hash.clone(),
                summary,
                series,
            };
            svc.metrics.computed.inc();
            svc.metrics.duration.observe(elapsed.as_secs_f64());
            match rt.block_on(svc.store.complete(&job.id, worker, Some(&result), now_ms())) {
                Ok(true) => svc.metrics.finished("succeeded"),
                Ok(false) => {
                    tracing::warn!("lease lost: result of a job taken over dropped")
                }
                // The database unreachable: the lease runs out and the job is
                // computed again once it is back.
                Err(e) if e.is_transient() => {
                    tracing::error!(error = %e, "storing a result failed; the job will be retried")
                }
                // Refused for what it is: it would be refused again, so the job fails
                // with that cause.
                Err(e) => {
                    tracing::error!(error = %e, "storing a result failed");
                    finish(
                        Ending::Failed,
                        &format!("the result could not be stored: {e}"),
                    );
                }
            }
            changed();
        }
        Outcome::Failed(message) => finish(Ending::Failed, &message),
        // Its own process died: the job fails once its attempts are spent, and the next
        // job gets a new process.
        Outcome::Died(cause) => {
            if job.attempts >= svc.config.max_attempts {
                finish(
                    Ending::Failed,
                    &format!(
                        "{cause} (attempt {} of {})",
                        job.attempts, svc.config.max_attempts
                    ),
                );
            } else {
                match rt.block_on(svc.store.retry(&job.id, worker)) {
                    Ok(true) => {
                        tracing::warn!(%cause, "attempt failed; the job goes back to the queue")
                    }
                    Ok(false) => tracing::warn!("lease lost before the retry"),
                    Err(e) => tracing::error!(error = %e, "requeueing for a retry failed"),
                }
                svc.work.notify_one();
                changed();
            }
        }
        Outcome::Cancelled => match running.reason() {
            StopReason::Timeout => finish(
                Ending::Failed,
                &format!(
                    "exceeded the time limit of {:.3} s",
                    Duration::from_millis(u64::try_from(job.timeout_ms).unwrap_or(0)).as_secs_f64()
                ),
            ),
            StopReason::Checkpoint => {
                match rt.block_on(svc.store.requeue(&job.id, worker)) {
                    Ok(true) => tracing::info!("checkpointed back to the queue"),
                    Ok(false) => tracing::warn!("lease lost before the checkpoint"),
                    Err(e) => tracing::error!(error = %e, "requeueing failed"),
                }
                changed();
            }
            StopReason::LeaseLost => tracing::warn!("stopped: the lease was lost"),
            StopReason::User | StopReason::None => {
                finish(Ending::Cancelled, "cancelled by request")
            }
        },
    }
}

/// What one computation came to, on a worker thread or in a worker process.
#[derive(Debug)]
pub(crate) enum Outcome {
    /// The summary (JSON text) and the series, encoded as the store keeps it.
    Done {
        summary: String,
        series: EncodedSeries,
    },
    Failed(String),
    /// The job stopped when asked (or its worker process was killed after
    /// [`super::isolation::KILL_GRACE`]).
    Cancelled,
    /// The worker process died on its own: why, in words.
    Died(String),
}

/// Runs the engine on this thread, from the job's prepared form if the handoff kept it.
fn in_this_process(
    svc: &Service,
    job: &Claimed,
    prepared: Option<AnyJob>,
    running: &Running,
) -> Outcome {
    let progress = |phase: Phase, fraction: f64| {
        *lock(&running.progress) = Some((phase, fraction.clamp(0.0, 1.0)));
    };
    let hooks = RunHooks {
        progress: &progress,
        cancel: &running.cancel,
    };
    compute(svc.engine.as_ref(), &job.spec, prepared, &hooks)
}

/// One computation: the job (prepared from `spec` unless `prepared` is given) run by
/// `engine`, a panic caught as a failure, the result encoded for the store. The worker
/// threads and the worker processes both compute through it.
pub(crate) fn compute(
    engine: &dyn AnyEngine,
    spec: &str,
    prepared: Option<AnyJob>,
    hooks: &RunHooks,
) -> Outcome {
    let computed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let prepared = match prepared {
            Some(prepared) => prepared,
            None => {
                engine
                    .prepare(spec)
                    .map_err(|e| RunFailure::Failed(e.to_string()))?
                    .job
            }
        };
        engine.run(&prepared, hooks)
    }))
    .unwrap_or_else(|panic| {
        Err(RunFailure::Failed(format!(
            "the engine panicked: {}",
            panic_message(&panic)
        )))
    });
    match computed {
        Ok(computed) => match serde_json::to_string(&computed.summary) {
            Ok(summary) => Outcome::Done {
                summary,
                series: EncodedSeries::encode(&computed.series),
            },
            Err(e) => Outcome::Failed(format!("the result could not be encoded: {e}")),
        },
        Err(RunFailure::Failed(message)) => Outcome::Failed(message),
        Err(RunFailure::Cancelled) => Outcome::Cancelled,
    }
}

fn ending_label(ending: Ending) -> &'static str {
    match ending {
        Ending::Failed => "failed",
        Ending::Cancelled => "cancelled",
    }
}

/// The fault-injection hold of [`super::ServiceConfig::hold_file`]: waits until the file
/// exists or the job is stopped. True when the job may run.
fn hold(svc: &Service, running: &Running) -> bool {
    let Some(path) = &svc.config.hold_file else {
        return true;
    };
    while !path.exists() {
        if running.cancel.load(Ordering::SeqCst) {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    true
}

/// Renews the lease and writes progress every heartbeat period, turns a stored cancel
/// request or a lost lease into the cancel flag, and enforces the time limit.
async fn heartbeat(
    svc: Arc<Service>,
    worker: String,
    id: String,
    running: Arc<Running>,
    timeout: Duration,
    mut done: oneshot::Receiver<()>,
) {
    let deadline = tokio::time::Instant::now() + timeout;
    let mut tick = tokio::time::interval(svc.config.heartbeat);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut last: Option<(Phase, f64)> = None;
    loop {
        tokio::select! {
            _ = &mut done => return,
            () = tokio::time::sleep_until(deadline) => {
                running.stop(StopReason::Timeout);
                // Wait for the engine to stop; keep the lease meanwhile.
                let _ = (&mut done).await;
                return;
            }
            _ = tick.tick() => {
                let progress = *lock(&running.progress);
                let fresh = progress != last;
                let beat = svc
                    .store
                    .heartbeat(
                        &id,
                        &worker,
                        now_ms() + ms(svc.config.lease),
                        progress.as_ref().filter(|_| fresh).map(|(p, f)| (p.as_str(), *f)),
                    )
                    .await;
                match beat {
                    Ok(Heartbeat::Held { cancel_requested }) => {
                        if cancel_requested {
                            running.stop(StopReason::User);
                        }
                        if fresh {
                            last = progress;
                            let _ = svc.changes.send(id.clone());
                        }
                    }
                    Ok(Heartbeat::Lost) => running.stop(StopReason::LeaseLost),
                    Err(e) => tracing::warn!(error = %e, "heartbeat failed"),
                }
            }
        }
    }
}
