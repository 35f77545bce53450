//! One observer for the net solver and the deployment curve: progress, cancellation and
//! the trace of what the continuation does.
//!
//! The solver and the continuation call [`CurveObserver::check`] before every solver
//! iteration (Newton or interior point, each at most one factorisation but for the
//! Levenberg retries), so a cancelled job stops within one iteration (about 0.3 s at 1e5
//! elements) rather than at the end of an angle's solve; and they hand every
//! [`CurveEvent`] (an angle kept, a step rejected, a solve failed, an interior-point run)
//! to [`CurveObserver::observe`], after logging it as a `tracing` debug event under the
//! target [`TRACE_TARGET`]. Either returning [`ControlFlow::Break`] stops: the solve ends
//! with [`SolveError::Interrupted`], the curve with [`CurveError::Cancelled`].
//!
//! The shape is that of argmin's `Observe` trait and its termination checks: the
//! algorithm owns its loop, and one object outside it sees each step and may end it.
//! [`NoObserver`] observes nothing and never stops; [`Callbacks`] adapts two closures.
//!
//! ```
//! use std::ops::ControlFlow;
//! use meshdeploy_model::net::{
//!     CurveError, CurveEvent, CurveObserver, CurveOptions, EquilibriumSolver, GenerateSpec,
//!     RestLengths, SolverOptions, deployment_curve, generate_form_found,
//! };
//! use meshdeploy_model::truss::{Truss, TrussParams};
//!
//! /// Counts the angles kept and stops after the third.
//! struct FirstThree(usize);
//! impl CurveObserver for FirstThree {
//!     fn observe(&mut self, event: &CurveEvent<'_>) -> ControlFlow<()> {
//!         if let CurveEvent::AngleSolved { .. } = event {
//!             self.0 += 1;
//!         }
//!         if self.0 >= 3 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
//!     }
//! }
//!
//! // On the 1-ring net of a 12-bay truss, the curve stops at the third angle it keeps.
//! let mut params = TrussParams::paper_18_bay();
//! params.bays = 12;
//! params.longeron_length = 4.8 * (std::f64::consts::PI / 12.0).sin();
//! let truss = Truss::new(params)?;
//! let (file, _) = generate_form_found(&truss, &GenerateSpec::paper(12))?;
//! let net = file.compile(12, RestLengths::Required)?;
//! let mut solver = EquilibriumSolver::new(&net, &truss, SolverOptions::default())?;
//! let mut x: Vec<f64> = net.free_positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
//! let mut observer = FirstThree(0);
//! let options = CurveOptions::default();
//! let result = deployment_curve(&mut solver, &mut x, &options, &[], &mut observer);
//! assert_eq!(result.unwrap_err(), CurveError::Cancelled);
//! assert_eq!(observer.0, 3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! [`SolveError::Interrupted`]: super::SolveError::Interrupted
//! [`CurveError::Cancelled`]: super::CurveError::Cancelled

use std::ops::ControlFlow;

use super::deploy::CurvePoint;
use super::solver::SolveError;

/// The `tracing` target of the net's events: `RUST_LOG=meshdeploy_model::net=debug`
/// shows each angle kept, each step rejected and each interior-point run;
/// `=trace` adds each interior-point iteration.
pub const TRACE_TARGET: &str = "meshdeploy_model::net";

/// What the continuation and the solver report as they go.
#[derive(Debug, Clone, Copy)]
pub enum CurveEvent<'a> {
    /// The continuation keeps an angle.
    AngleSolved {
        /// The equilibrium kept.
        point: &'a CurvePoint,
        /// Its free coordinates [m], node by node `x, y, z`.
        positions: &'a [f64],
        /// Fraction of the curve's angle range done, in `[0, 1]`.
        fraction: f64,
        /// Stepped onto a state solved earlier at a rejected step (no solve here).
        stored: bool,
        /// Factorisations of the curve so far.
        factorisations: usize,
    },
    /// The step control rejects a step as too coarse; the continuation retries shorter.
    StepRejected {
        /// Angles of the step [rad].
        from: f64,
        to: f64,
        /// The step went onto a state solved earlier.
        stored: bool,
        /// Interpolation error estimate over its tolerance [-].
        error_over_tolerance: f64,
        /// The step crosses a change between partly slack and fully taut.
        event: bool,
        /// The step overshoots the onset of tension.
        onset: bool,
        /// Energy at `to` [J].
        energy: f64,
        /// Factorisations of the curve so far.
        factorisations: usize,
    },
    /// A solve fails; the continuation retries with a quarter of the step.
    SolveFailed {
        /// Angles of the step [rad].
        from: f64,
        to: f64,
        /// Why the solve failed.
        error: &'a SolveError,
        /// Factorisations of the curve so far.
        factorisations: usize,
    },
    /// The solver hands a partly slack state to the interior-point iteration and back.
    InteriorRun {
        /// Angle [rad].
        phi: f64,
        /// Newton iterations before the run.
        newton_iterations: usize,
        /// Interior-point iterations of the run.
        interior_iterations: usize,
        /// Exact residual after the run [N] and the solve's tolerance [N].
        residual: f64,
        tolerance: f64,
        /// Slack elements after the run.
        slack: usize,
    },
}

/// Sees a solve or a curve as it runs, and may stop it.
pub trait CurveObserver {
    /// The termination check, called before every solver iteration. Default: go on.
    fn check(&mut self) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }

    /// Called with every event, after it is logged. Default: go on.
    fn observe(&mut self, event: &CurveEvent<'_>) -> ControlFlow<()> {
        let _ = event;
        ControlFlow::Continue(())
    }
}

/// Observes nothing and never stops.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl CurveObserver for NoObserver {}

/// An observer of two closures: `stop` is the termination check (`true` stops), and
/// `on_angle(point, fraction)` sees every angle the curve keeps with the fraction of its
/// range done.
#[derive(Debug, Clone, Copy)]
pub struct Callbacks<S, A> {
    pub stop: S,
    pub on_angle: A,
}

impl<S, A> CurveObserver for Callbacks<S, A>
where
    S: FnMut() -> bool,
    A: FnMut(&CurvePoint, f64),
{
    fn check(&mut self) -> ControlFlow<()> {
        if (self.stop)() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }

    fn observe(&mut self, event: &CurveEvent<'_>) -> ControlFlow<()> {
        if let CurveEvent::AngleSolved {
            point, fraction, ..
        } = event
        {
            (self.on_angle)(point, *fraction);
        }
        ControlFlow::Continue(())
    }
}

/// Logs `event` as a debug event under [`TRACE_TARGET`] and hands it to `observer`.
pub(crate) fn report(observer: &mut dyn CurveObserver, event: &CurveEvent<'_>) -> ControlFlow<()> {
    trace(event);
    observer.observe(event)
}

/// The debug event of `event` (field names are those `RUST_LOG` users and the tests read).
fn trace(event: &CurveEvent<'_>) {
    match *event {
        CurveEvent::AngleSolved {
            point,
            stored,
            factorisations,
            ..
        } => {
            let state = &point.state;
            tracing::debug!(
                target: TRACE_TARGET,
                phi_deg = state.phi.to_degrees(),
                energy = state.energy,
                derivative = state.derivative,
                slack = state.slack,
                iterations = state.iterations,
                interior_iterations = state.interior_iterations,
                residual = state.max_residual,
                stored,
                factorisations,
                "net curve: angle solved"
            );
        }
        CurveEvent::StepRejected {
            from,
            to,
            stored,
            error_over_tolerance,
            event,
            onset,
            energy,
            factorisations,
        } => tracing::debug!(
            target: TRACE_TARGET,
            from_deg = from.to_degrees(),
            to_deg = to.to_degrees(),
            stored,
            error_over_tolerance,
            event,
            onset,
            energy,
            factorisations,
            "net curve: step rejected"
        ),
        CurveEvent::SolveFailed {
            from,
            to,
            error,
            factorisations,
        } => tracing::debug!(
            target: TRACE_TARGET,
            from_deg = from.to_degrees(),
            to_deg = to.to_degrees(),
            error = %error,
            factorisations,
            "net curve: solve failed, step shortened"
        ),
        CurveEvent::InteriorRun {
            phi,
            newton_iterations,
            interior_iterations,
            residual,
            tolerance,
            slack,
        } => tracing::debug!(
            target: TRACE_TARGET,
            phi_deg = phi.to_degrees(),
            newton_iterations,
            interior_iterations,
            residual,
            tolerance,
            slack,
            "equilibrium: interior-point run"
        ),
    }
}
