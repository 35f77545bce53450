//! The physics of ring-truss deployment: pure, synchronous, no I/O.
//!
//! - [`truss`]: node positions of the ring truss for any even number of bays (Eq. 1).
//! - [`inertia`]: the generalised inertia `M(phi)` of `T = 1/2 M phidot^2` and `dM/dphi`,
//!   rigid-rod and lumped-mass models (Eqs. 7-15, corrected: `docs/model.md`, "Kinetic energy").
//! - [`gravity`]: gravity potential measured from the deployed configuration (Eq. 26).
//! - [`elastic`]: elastic energy curves of the net `E_c(phi)` (Eq. 33 form, tables).
//! - [`motion`]: predesigned motions `phi(t)` (Eq. 32 generalised, tabulated splines).
//! - [`dynamics`]: the Lagrange equation (Eq. 30), driving force (Eq. 31), and the actual
//!   motion under a cable that can only pull.
//! - [`actual`]: what really happens when the predesigned motion needs the cable to push.
//! - [`ode`]: the adaptive Dormand-Prince integrator with event location used there.
//! - [`plan`]: motion planning in the phase plane: the feasible corridor, the least latch
//!   speed and the time-optimal motion under cable, speed and acceleration limits.
//! - [`net`]: cable nets (tension-only springs), their equilibrium over the deployment.

pub mod actual;
pub mod dynamics;
pub mod elastic;
pub mod gravity;
pub mod inertia;
pub mod motion;
pub mod net;
pub mod ode;
pub mod plan;
pub mod ranges;
pub mod truss;

/// An invalid model parameter: the JSON path of the field (relative to the object that
/// was validated) and why it is rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ModelError {
    pub path: String,
    pub message: String,
}

impl ModelError {
    pub fn new(path: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            message: message.into(),
        }
    }

    /// The same error seen from an enclosing object: `prefix.path`.
    pub fn under(mut self, prefix: &str) -> Self {
        self.path = if self.path.is_empty() {
            prefix.to_string()
        } else if self.path.starts_with('[') {
            format!("{prefix}{}", self.path)
        } else {
            format!("{prefix}.{}", self.path)
        };
        self
    }
}

/// Checks that every number of a slice is finite; the error names the index.
pub(crate) fn check_finite(field: &str, values: &[f64]) -> Result<(), ModelError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(ModelError::new(
            format!("{field}[{i}]"),
            format!("must be a finite number, got {}", values[i]),
        )),
        None => Ok(()),
    }
}
