//! The state of a succeeded job's cable net at one deployment angle
//! ([`Service::net_state`], `GET /v1/jobs/{id}/net`).
//!
//! Nothing is cached: each request prepares the job's stored text again and solves its net
//! with the engine ([`Engine::net_state`](super::Engine::net_state)) on a blocking thread,
//! off the async runtime. The engine checks the angle against the job's range before it
//! solves anything, so a bad angle costs a parse; a request whose client goes away raises
//! the computation's cancel flag.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use meshdeploy_engine::net_state::NetState;

use super::engine::NetStateFailure;
use super::{Service, ServiceError};
use crate::auth::Principal;
use crate::store::JobStatus;

/// Raises the flag when dropped: when the request's future is dropped (its client gone),
/// the computation on the blocking thread stops.
struct CancelOnDrop(Arc<AtomicBool>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

impl Service {
    /// The state of job `id`'s cable net at `phi_deg` [deg], if `who` may see the job
    /// (another tenant's job is not found). The job must have succeeded (409 `no-result`
    /// otherwise); a job without a cable net is a conflict (409), an angle outside the
    /// job's range invalid (422, field `phi_deg`).
    pub async fn net_state(
        &self,
        id: &str,
        who: Option<&Principal>,
        phi_deg: f64,
    ) -> Result<NetState, ServiceError> {
        let job = self.job(id, who).await?;
        if job.status() != JobStatus::Succeeded {
            return Err(ServiceError::NoResult(format!(
                "job {id} is {}: its net state is given once it has succeeded",
                job.status().as_str()
            )));
        }
        let spec = self
            .store
            .job_spec(id)
            .await?
            .ok_or_else(|| ServiceError::NotFound(format!("job {id}")))?;
        let engine = Arc::clone(&self.engine);
        let cancel = Arc::new(AtomicBool::new(false));
        let _cancel_on_drop = CancelOnDrop(Arc::clone(&cancel));
        let answer = tokio::task::spawn_blocking(move || {
            let prepared = engine
                .prepare(&spec)
                .map_err(|e| NetStateFailure::Failed(format!("the job no longer prepares: {e}")))?;
            engine.net_state(&prepared.job, phi_deg, &cancel)
        })
        .await
        .map_err(|e| ServiceError::Internal(format!("computing a net state: {e}")))?;
        answer.map_err(|e| match e {
            NetStateFailure::Angle(invalid) => ServiceError::Invalid(invalid),
            NetStateFailure::NoNet(why) => {
                ServiceError::Conflict(format!("job {id} has no net state: {why}"))
            }
            NetStateFailure::NotSupported => ServiceError::Conflict(format!(
                "job {id} has no net state: {}",
                NetStateFailure::NotSupported
            )),
            NetStateFailure::Cancelled => {
                ServiceError::Internal("the net state was cancelled".into())
            }
            NetStateFailure::Failed(why) => {
                ServiceError::Internal(format!("job {id}'s net state: {why}"))
            }
        })
    }
}
