//! The event stream of one job, shared by SSE (`GET /v1/jobs/{id}/events`) and gRPC
//! (`StreamSeries`, `Analyze`): a `Status` event whenever the job's status or progress
//! changes, then, for a succeeded job, the series in chunks of `chunk_rows` rows
//! (`offset` counts rows from 0, chunks are contiguous, so every sample comes exactly once
//! and in order), then `Done`. A failed or cancelled job ends with `Ended` instead.
//!
//! A stream may start at a later row (`from_row`): a client that lost its connection
//! resumes where it was, the rows it has are not sent again.
//!
//! The stream reads the job from the store, so it follows a job computed by any instance;
//! it wakes on this process's change notifications and otherwise re-reads every
//! `poll` interval. The engine returns its series at the end of a run, so the chunks
//! follow the last progress event; they are read from the store a stored chunk at a time.

use std::sync::Arc;
use std::time::Duration;

use futures::Stream;
use tokio::sync::broadcast::error::RecvError;

use super::{Service, ServiceError};
use crate::auth::Principal;
use crate::store::{JobRecord, JobStatus};
use meshdeploy_engine::output::Series;

/// Default rows per chunk.
pub const DEFAULT_CHUNK_ROWS: usize = 500;
/// Largest accepted rows per chunk.
pub const MAX_CHUNK_ROWS: usize = 100_000;

/// One event of a job's stream.
#[derive(Debug, Clone)]
pub enum JobEvent {
    Status(JobRecord),
    Chunk { offset: usize, series: Series },
    Done(JobRecord),
    Ended(JobRecord),
}

/// Waits until `id` (any id for `None`) is announced on `changes` (or notifications were
/// lost), the service starts stopping, or `poll` has passed: the wake-up of a stream that
/// follows one job or study, or a list of them.
pub(crate) async fn wait_for_change(
    changes: &mut tokio::sync::broadcast::Receiver<String>,
    stopping: &mut tokio::sync::watch::Receiver<bool>,
    id: Option<&str>,
    poll: Duration,
) {
    let _ = tokio::time::timeout(poll, async {
        loop {
            tokio::select! {
                changed = changes.recv() => match changed {
                    Ok(changed) if id.is_none_or(|id| changed == id) => return,
                    Ok(_) => {}
                    Err(RecvError::Lagged(_)) => return,
                    Err(RecvError::Closed) => {
                        let _ = stopping.changed().await;
                        return;
                    }
                },
                _ = stopping.changed() => return,
            }
        }
    })
    .await;
}

impl Service {
    /// The event stream of job `id` for `who` (see the module documentation), its series
    /// from row `from_row` on.
    pub fn events(
        self: &Arc<Self>,
        id: String,
        who: Option<Principal>,
        chunk_rows: usize,
        from_row: usize,
    ) -> impl Stream<Item = Result<JobEvent, ServiceError>> + Send + 'static {
        let svc = Arc::clone(self);
        let rows = chunk_rows.clamp(1, MAX_CHUNK_ROWS);
        let poll = Duration::from_millis(500);
        async_stream::try_stream! {
            let mut changes = svc.changes.subscribe();
            let mut stopping = svc.stopping.subscribe();
            let mut last: Option<(JobStatus, Option<String>, u64)> = None;
            let job = loop {
                let job = svc.job(&id, who.as_ref()).await?;
                let key = (job.status(), job.phase.clone(), job.progress.to_bits());
                if last.as_ref() != Some(&key) {
                    last = Some(key);
                    if !job.status().is_terminal() {
                        yield JobEvent::Status(job.clone());
                    }
                }
                if job.status().is_terminal() {
                    break job;
                }
                if !svc.accepting() {
                    Err(ServiceError::ShuttingDown)?;
                }
                wait_for_change(&mut changes, &mut stopping, Some(&id), poll).await;
            };
            if job.status() == JobStatus::Succeeded {
                let (job, result) = svc.job_result(&job.id, who.as_ref()).await?;
                let pieces = svc.series(&result).rows(from_row, rows);
                futures::pin_mut!(pieces);
                while let Some((offset, series)) = futures::StreamExt::next(&mut pieces).await.transpose()? {
                    yield JobEvent::Chunk { offset, series };
                }
                yield JobEvent::Done(job);
            } else {
                yield JobEvent::Ended(job);
            }
        }
    }
}

/// How often a list stream may query the store [ms]: bursts of changes (a worker's progress,
/// a batch's submission) cost one query per interval.
const LIST_INTERVAL_MS: u64 = 250;

/// What a list stream compares of each job to tell a change: id, status, phase, progress.
type JobKey = (String, JobStatus, Option<String>, u64);

impl Service {
    /// The first page of `who`'s jobs (`status` and `limit` as for [`Service::list`]), at
    /// once and again whenever it changes: after a change of any job this process sees, or
    /// within a second for another instance's, at most every [`LIST_INTERVAL_MS`]. It ends
    /// when the service stops.
    pub fn list_events(
        self: &Arc<Self>,
        who: Option<Principal>,
        status: Option<JobStatus>,
        limit: Option<u32>,
    ) -> impl Stream<Item = Result<(Vec<JobRecord>, Option<String>), ServiceError>> + Send + 'static
    {
        let svc = Arc::clone(self);
        async_stream::try_stream! {
            let mut changes = svc.changes.subscribe();
            let mut stopping = svc.stopping.subscribe();
            let mut last: Option<Vec<JobKey>> = None;
            loop {
                let (jobs, next) = svc.list(who.as_ref(), status, None, limit).await?;
                let key: Vec<_> = jobs
                    .iter()
                    .map(|j| (j.id.clone(), j.status(), j.phase.clone(), j.progress.to_bits()))
                    .collect();
                if last.as_ref() != Some(&key) {
                    last = Some(key);
                    yield (jobs, next);
                }
                if !svc.accepting() {
                    break;
                }
                wait_for_change(&mut changes, &mut stopping, None, Duration::from_secs(1)).await;
                tokio::time::sleep(Duration::from_millis(LIST_INTERVAL_MS)).await;
            }
        }
    }
}
