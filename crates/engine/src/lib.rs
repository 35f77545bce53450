//! A job spec in, a result out, with progress and cancellation.
//!
//! [`run`] builds the model of [`meshdeploy_model`] from a [`JobSpec`], evaluates the inverse
//! dynamics of the predesigned motion on an even time grid, integrates drive work and
//! dissipation, judges feasibility and, when asked, simulates the actual motion.

use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

pub mod net;
pub mod output;
pub mod run;
pub mod spec;

pub use output::{RunOutput, Series, Summary};
pub use run::run;
pub use spec::{JobError, JobSpec, parse_job};

/// Version of the physics; part of the parameter hash, so that results computed by an
/// older model are not served as current.
pub const MODEL_VERSION: &str = "meshdeploy-model-1";

/// What a job is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Solving the cable net over the deployment.
    NetCurve,
    /// Evaluating the predesigned motion's time series.
    TimeSeries,
    /// Integrating the actual motion.
    ActualMotion,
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
