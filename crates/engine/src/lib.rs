//! A job spec in, a result out, with progress and cancellation.
//!
//! A job is parsed once ([`JobSpec::from_json`]) and prepared once ([`PreparedJob::new`]:
//! every value checked, a cable net resolved or generated); [`PreparedJob::run`] then builds
//! the model of [`meshdeploy_model`], evaluates the inverse dynamics of the predesigned
//! motion on an even time grid, integrates drive work and dissipation, judges feasibility
//! and, when asked, simulates the actual motion. [`run`] does both steps for a spec in hand.
//!
//! Modules depend one way: [`spec`] (the job) on [`net`] (its cable net), [`prepared`] on
//! both, [`run`](mod@run) on all three.

use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

pub mod cost;
pub mod finite;
pub mod names;
pub mod net;
pub mod net_state;
pub mod net_table;
pub mod output;
pub mod plan;
pub mod prepared;
pub mod run;
pub mod sampling;
pub mod spec;
pub mod study;

pub use names::UnknownName;
pub use output::{RunOutput, Series, Summary};
pub use prepared::{NetCounts, PreparedJob};
pub use run::run;
pub use spec::{JobSpec, parse_job};

/// Version of the physics; part of the parameter hash, so that results computed by an
/// older model are not served as current.
pub const MODEL_VERSION: &str = "meshdeploy-model-2";

crate::named_enum! {
    /// What a job is doing. Its name (`net_curve`, `time_series`, `actual_motion`) is the
    /// one string form of the phase: in progress reports, the job store and both APIs.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
    pub enum Phase {
        /// Solving the cable net over the deployment.
        NetCurve => "net_curve",
        /// Evaluating the predesigned motion's time series.
        TimeSeries => "time_series",
        /// Integrating the actual motion.
        ActualMotion => "actual_motion",
    }
}

/// Progress of a job.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub phase: Phase,
    /// Fraction of the whole job done, 0..=1.
    pub fraction: f64,
}

fn no_progress(_: Progress) {}
static NEVER: AtomicBool = AtomicBool::new(false);

/// Progress callback and cancellation flag of a run.
#[derive(Clone, Copy)]
pub struct RunContext<'a> {
    pub progress: &'a (dyn Fn(Progress) + Send + Sync),
    pub cancel: &'a AtomicBool,
}

impl RunContext<'static> {
    /// No progress reports, never cancelled.
    pub fn silent() -> Self {
        Self {
            progress: &no_progress,
            cancel: &NEVER,
        }
    }
}

impl RunContext<'_> {
    /// `Err(Cancelled)` once the flag is set.
    pub fn check(&self) -> Result<(), EngineError> {
        if self.cancel.load(Ordering::Relaxed) {
            Err(EngineError::Cancelled)
        } else {
            Ok(())
        }
    }
    pub fn report(&self, phase: Phase, fraction: f64) {
        (self.progress)(Progress {
            phase,
            fraction: fraction.clamp(0.0, 1.0),
        });
    }
}

/// An invalid job: the JSON path of the field (`truss.bays`, `motion.table.t[3]`) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize, Deserialize)]
#[error("{path}: {message}")]
pub struct JobError {
    pub path: String,
    pub message: String,
}

impl From<meshdeploy_model::ModelError> for JobError {
    fn from(e: meshdeploy_model::ModelError) -> Self {
        Self {
            path: e.path,
            message: e.message,
        }
    }
}

/// Why a run failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// The job is invalid.
    #[error("invalid job: {0}")]
    Invalid(#[from] JobError),
    /// The cancellation flag was set.
    #[error("cancelled")]
    Cancelled,
    /// A solver failed (with why).
    #[error("numerical failure: {0}")]
    Numerical(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_phase_has_one_name_in_serde_as_str_and_from_str() {
        for phase in Phase::ALL {
            let json = serde_json::to_string(&phase).unwrap();
            assert_eq!(json, format!("\"{}\"", phase.as_str()));
            assert_eq!(phase.as_str().parse::<Phase>(), Ok(phase));
            assert_eq!(serde_json::from_str::<Phase>(&json).unwrap(), phase);
        }
        assert_eq!(Phase::NAMES, ["net_curve", "time_series", "actual_motion"]);
        assert!("net curve".parse::<Phase>().is_err());
    }
}
