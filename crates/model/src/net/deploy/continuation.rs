//! The continuation's loop: each step chooses its target angle ([`Continuation::target`]),
//! predicts the state there ([`super::predict`]), solves it or steps onto a state solved
//! earlier ([`Continuation::solve_step`]), and accepts or rejects it by the step control
//! ([`super::step_control`]), which also sets the next step's length.

use std::ops::ControlFlow;

use super::super::observe::{CurveEvent, CurveObserver, report};
use super::super::solver::{Equilibrium, EquilibriumSolver, GroupState, SolveError};
use super::predict::{self, Buffers, Step};
use super::step_control::{Piece, Verdict, judge, zero_if_slack};
use super::{CurveError, CurveOptions, CurvePoint, DeploymentCurve, ErrorEstimate};

/// A step reaching at least this fraction of the way to a pending solved state goes there
/// [-].
const SNAP: f64 = 0.7;

/// A step the solver fails on is shortened to this fraction [-].
const FAILED_STEP_SHRINK: f64 = 0.25;

/// Iterative refinement steps of the tangent for [`ErrorEstimate::Quintic`] at most.
const TANGENT_REFINEMENTS: usize = 10;

/// A state at which a step was rejected as too coarse.
struct Pending {
    phi: f64,
    x: Vec<f64>,
    state: Equilibrium,
    /// Tangent `dx/dphi` and `d^2E/dphi^2` at the state ([`PathSlope`]).
    slope: PathSlope,
    /// Kept under [`CurveOptions::inexact_tolerance`].
    inexact: bool,
    /// The angle from which a step onto this state was last rejected (NaN: none).
    rejected_from: f64,
}

/// For [`ErrorEstimate::Quintic`], the path's tangent `dx/dphi` at a solved state and the
/// energy's second derivative there [J/rad^2], computed right after its solve. `None` and
/// NaN with [`ErrorEstimate::Neighbour`] (the predictor then takes the tangent from the
/// last factorisation) or when the solve left no factorisation; `None` and 0 for a fully
/// slack state.
#[derive(Clone)]
struct PathSlope {
    tangent: Option<Vec<f64>>,
    second_derivative: f64,
}

impl PathSlope {
    /// Right after the solve of `state` at `(x, phi)`, while its factorisation is the last.
    fn of(
        solver: &mut EquilibriumSolver,
        x: &[f64],
        phi: f64,
        state: &Equilibrium,
        estimate: ErrorEstimate,
    ) -> Self {
        if estimate == ErrorEstimate::Neighbour {
            return Self {
                tangent: None,
                second_derivative: f64::NAN,
            };
        }
        if state.slack == solver.element_count() {
            return Self {
                tangent: None,
                second_derivative: 0.0,
            };
        }
        let tangent = solver.tangent_refined(x, phi, TANGENT_REFINEMENTS);
        let second_derivative = tangent
            .as_ref()
            .map_or(f64::NAN, |dx| solver.envelope_second_derivative(x, phi, dx));
        Self {
            tangent,
            second_derivative,
        }
    }
}

/// A step's solved end, before the step control's verdict.
struct Solved {
    state: Equilibrium,
    slope: PathSlope,
    /// Kept under [`CurveOptions::inexact_tolerance`].
    inexact: bool,
}

/// The state of a continuation from `options.phi_end` down to `options.phi_start`.
pub(super) struct Continuation<'a> {
    solver: &'a mut EquilibriumSolver,
    /// The free coordinates of the last accepted angle [m].
    x: &'a mut [f64],
    options: &'a CurveOptions,
    /// Element indices whose tensions are kept.
    record: &'a [usize],
    observer: &'a mut dyn CurveObserver,
    elements: usize,
    curve: DeploymentCurve,
    /// Factorisations of the solver when the curve started.
    factorisations_before: usize,
    /// Width of the angle range [rad].
    span: f64,
    /// Accepted points and their recorded tensions, in decreasing angle.
    descending: Vec<CurvePoint>,
    tension_rows: Vec<Vec<f64>>,
    group_rows: Vec<Vec<GroupState>>,
    /// The last accepted angle [rad] and the next step [rad].
    phi: f64,
    h: f64,
    /// The largest energy so far [J], at least 1e-9 J.
    e_ref: f64,
    slope: PathSlope,
    /// The prediction and solve of the step in hand [m].
    x_trial: Vec<f64>,
    buffers: Buffers,
    /// Whether the fully slack shortcut to the start angle was tried.
    checked_slack: bool,
    /// The solved state before the last one, for the secant predictors.
    older: Option<(f64, Vec<f64>)>,
    /// Third derivative and width of the last accepted Hermite piece.
    last_piece: Option<(f64, f64)>,
    /// Equilibria solved at steps that the step control rejected as too coarse, nearest
    /// last (each rejection retries closer to `phi`). They are exact states: the
    /// continuation steps onto them instead of solving there again, and interpolates
    /// between `x` and the nearest of them as its predictor for the angles in between.
    pending: Vec<Pending>,
}

/// What a step's solve gave.
enum StepOutcome {
    /// A state to judge.
    Solved(Solved),
    /// The solve failed and the step was shortened; try again.
    Retry,
}

impl<'a> Continuation<'a> {
    /// Solves the first angle, `options.phi_end`, from `x`, and sets the tension scale.
    pub(super) fn start(
        solver: &'a mut EquilibriumSolver,
        x: &'a mut [f64],
        options: &'a CurveOptions,
        record: &'a [usize],
        observer: &'a mut dyn CurveObserver,
    ) -> Result<Self, CurveError> {
        let elements = solver.element_count();
        let factorisations_before = solver.factorisations();
        let phi = options.phi_end;
        let first = solver.solve(phi, x, observer)?;
        solver.set_tension_scale(match options.tension_scale {
            Some(scale) if scale.is_finite() && scale > 0.0 => scale,
            _ => first.max_tension,
        });
        let mut curve = DeploymentCurve::new(elements, record.len(), solver.group_names().to_vec());
        curve.newton_iterations += first.iterations;
        curve.interior_iterations += first.interior_iterations;
        let slope = PathSlope::of(solver, x, phi, &first, options.error_estimate);
        let buffers = Buffers {
            candidate: x.to_vec(),
            far: x.to_vec(),
        };
        let mut continuation = Self {
            x_trial: x.to_vec(),
            solver,
            x,
            options,
            record,
            observer,
            elements,
            curve,
            factorisations_before,
            span: (options.phi_end - options.phi_start).max(f64::MIN_POSITIVE),
            descending: Vec::new(),
            tension_rows: Vec::new(),
            group_rows: Vec::new(),
            phi,
            h: options.initial_step.min(options.max_step),
            e_ref: first.energy.max(1e-9),
            slope,
            buffers,
            checked_slack: false,
            older: None,
            last_piece: None,
            pending: Vec::new(),
        };
        continuation.keep_point(first, false, 0.0)?;
        Ok(continuation)
    }

    /// Runs the steps down to the start angle, and returns the curve in increasing angle.
    pub(super) fn run(mut self) -> Result<DeploymentCurve, CurveError> {
        while self.phi > self.options.phi_start {
            let (phi_new, stored) = self.target();
            let prev = self.descending[self.descending.len() - 1].state;
            if !stored {
                self.predict(phi_new, &prev);
            }
            let solved = match self.solve_step(phi_new, stored)? {
                StepOutcome::Solved(solved) => solved,
                StepOutcome::Retry => continue,
            };
            self.e_ref = self.e_ref.max(solved.state.energy);
            let piece = Piece {
                prev: &prev,
                state: &solved.state,
                h: self.h,
                prev_second_derivative: self.slope.second_derivative,
                state_second_derivative: solved.slope.second_derivative,
            };
            let verdict = judge(
                &piece,
                self.last_piece,
                self.e_ref,
                self.options.energy_tolerance,
                self.options.event_resolution,
                self.elements,
            );
            if verdict.too_coarse && self.h > self.options.min_step {
                self.reject(phi_new, stored, solved, &verdict, &prev)?;
                continue;
            }
            if verdict.too_coarse {
                return Err(CurveError::StepTooSmall {
                    phi: self.phi,
                    min_step: self.options.min_step,
                });
            }
            let state = solved.state;
            self.accept(phi_new, stored, solved, verdict.c3)?;
            if self.slack_to_the_start(&state)? {
                break;
            }
            self.h = (self.h * verdict.grow()).clamp(self.options.min_step, self.options.max_step);
        }
        Ok(self.finish())
    }

    /// The next step's target angle, and whether it is a pending state stepped onto: the
    /// rest of the range when the step reaches it or nearly so, the nearest pending state
    /// when the step reaches most of the way there ([`SNAP`]).
    fn target(&mut self) -> (f64, bool) {
        let phi = self.phi;
        self.pending.retain(|p| p.phi < phi);
        let remaining = phi - self.options.phi_start;
        if self.h >= remaining || remaining - self.h < 0.1 * self.h {
            self.h = remaining;
        }
        let stored = match self.pending.last() {
            Some(p) if self.h >= SNAP * (phi - p.phi) && p.rejected_from != phi => {
                self.h = phi - p.phi;
                true
            }
            _ => false,
        };
        let phi_new = if stored {
            self.pending[self.pending.len() - 1].phi
        } else if self.h == remaining {
            self.options.phi_start
        } else {
            phi - self.h
        };
        (phi_new, stored)
    }

    /// Predicts the state at `phi_new` into `x_trial` ([`predict::predict`]); `prev` is
    /// the last accepted state.
    fn predict(&mut self, phi_new: f64, prev: &Equilibrium) {
        let taut = prev.slack < self.elements;
        let fresh;
        let tangent = if taut {
            match self.slope.tangent.as_deref() {
                Some(dx) => Some(dx),
                None => {
                    fresh = self.solver.tangent(self.x, self.phi);
                    fresh.as_deref()
                }
            }
        } else {
            None
        };
        let step = Step {
            phi: self.phi,
            x: self.x,
            phi_new,
            h: self.h,
            taut,
            tangent,
            older: self.older.as_ref().map(|(phi, x)| (*phi, x.as_slice())),
            pending: self
                .pending
                .last()
                .filter(|p| p.state.slack < self.elements)
                .map(|p| (p.phi, p.x.as_slice())),
        };
        predict::predict(self.solver, &step, &mut self.buffers, &mut self.x_trial);
    }

    /// Solves the state at `phi_new` from `x_trial`, or takes the pending state there when
    /// `stored`. A solve stalled at kinks close to the solution is kept, and counted, when
    /// its residual is within [`CurveOptions::inexact_tolerance`] of the tension scale; a
    /// solve that fails otherwise shortens the step ([`StepOutcome::Retry`]), and the curve
    /// fails below [`CurveOptions::min_step`].
    fn solve_step(&mut self, phi_new: f64, stored: bool) -> Result<StepOutcome, CurveError> {
        if stored {
            let p = &self.pending[self.pending.len() - 1];
            self.x_trial.copy_from_slice(&p.x);
            return Ok(StepOutcome::Solved(Solved {
                state: p.state,
                slope: p.slope.clone(),
                inexact: p.inexact,
            }));
        }
        let mut inexact = false;
        let state = match self.solver.solve(phi_new, &mut self.x_trial, self.observer) {
            Ok(s) => zero_if_slack(s, self.elements),
            Err(SolveError::NoConvergence {
                iterations,
                residual,
                ..
            }) if residual
                <= self.options.inexact_tolerance * self.solver.options().tension_scale =>
            {
                inexact = true;
                zero_if_slack(
                    self.solver.state(&self.x_trial, phi_new, iterations),
                    self.elements,
                )
            }
            Err(SolveError::Interrupted { .. }) => return Err(CurveError::Cancelled),
            Err(e) => {
                let event = CurveEvent::SolveFailed {
                    from: self.phi,
                    to: phi_new,
                    error: &e,
                    factorisations: self.factorisations(),
                };
                if report(self.observer, &event).is_break() {
                    return Err(CurveError::Cancelled);
                }
                self.curve.rejected_steps += 1;
                self.h *= FAILED_STEP_SHRINK;
                if self.h < self.options.min_step {
                    return Err(e.into());
                }
                return Ok(StepOutcome::Retry);
            }
        };
        self.curve.newton_iterations += state.iterations;
        self.curve.interior_iterations += state.interior_iterations;
        let slope = PathSlope::of(
            self.solver,
            &self.x_trial,
            phi_new,
            &state,
            self.options.error_estimate,
        );
        Ok(StepOutcome::Solved(Solved {
            state,
            slope,
            inexact,
        }))
    }

    /// Rejects the step to `phi_new` as too coarse: its solved state is kept as pending
    /// (or, stepped onto, marked as rejected from here) and the step shortened.
    fn reject(
        &mut self,
        phi_new: f64,
        stored: bool,
        solved: Solved,
        verdict: &Verdict,
        prev: &Equilibrium,
    ) -> Result<(), CurveError> {
        let event = CurveEvent::StepRejected {
            from: self.phi,
            to: phi_new,
            stored,
            error_over_tolerance: verdict.error / verdict.tolerance,
            event: verdict.event,
            onset: verdict.onset_too_coarse,
            energy: solved.state.energy,
            factorisations: self.factorisations(),
        };
        if report(self.observer, &event).is_break() {
            return Err(CurveError::Cancelled);
        }
        self.curve.rejected_steps += 1;
        if stored {
            // Not again from this angle: the next try solves closer.
            if let Some(p) = self.pending.last_mut() {
                p.rejected_from = self.phi;
            }
        } else {
            self.pending.push(Pending {
                phi: phi_new,
                x: self.x_trial.clone(),
                state: solved.state,
                slope: solved.slope,
                inexact: solved.inexact,
                // The step from here onto it was just rejected.
                rejected_from: self.phi,
            });
        }
        self.h = (self.h * verdict.shrink(prev, self.h)).max(self.options.min_step);
        Ok(())
    }

    /// Accepts the step to `phi_new`: its state becomes the last one, and is kept.
    fn accept(
        &mut self,
        phi_new: f64,
        stored: bool,
        solved: Solved,
        c3: f64,
    ) -> Result<(), CurveError> {
        if solved.inexact {
            self.curve.inexact_angles += 1;
        }
        match self.older.as_mut() {
            Some((phi_older, x_older)) => {
                *phi_older = self.phi;
                x_older.copy_from_slice(self.x);
            }
            None => self.older = Some((self.phi, self.x.to_vec())),
        }
        self.x.copy_from_slice(&self.x_trial);
        self.phi = phi_new;
        self.slope = solved.slope;
        self.last_piece = Some((c3, self.h));
        let fraction = (self.options.phi_end - self.phi) / self.span;
        self.keep_point(solved.state, stored, fraction)
    }

    /// Once the net has gone fully slack, the rest of the curve is zero: one solve at the
    /// start angle checks it, and `true` ends the curve there. Not while a state solved
    /// below is taut (the net tightens again there, and the curve must not be set to zero
    /// across it); and if the net is taut at the start angle after all, the continuation
    /// goes on. The check starts from the free nodes carried along by the boundary's
    /// motion when that has the lower energy: the fully slack state's own positions, with
    /// the boundary at the start angle, stretch the rim elements by far more.
    fn slack_to_the_start(&mut self, state: &Equilibrium) -> Result<bool, CurveError> {
        let m = self.elements;
        let phi_start = self.options.phi_start;
        if !(state.slack == m
            && !self.checked_slack
            && self.phi > phi_start
            && self.pending.iter().all(|p| p.state.slack == m))
        {
            return Ok(false);
        }
        self.checked_slack = true;
        let Buffers { candidate, .. } = &mut self.buffers;
        candidate.copy_from_slice(self.x);
        predict::carried_with_boundary(self.solver, self.x, self.phi, phi_start, &mut self.x_trial);
        if self.solver.energy(&self.x_trial, phi_start) < self.solver.energy(candidate, phi_start) {
            candidate.copy_from_slice(&self.x_trial);
        }
        let end = match self.solver.solve(phi_start, candidate, self.observer) {
            Err(SolveError::Interrupted { .. }) => return Err(CurveError::Cancelled),
            Err(_) => return Ok(false),
            Ok(end) => end,
        };
        self.curve.newton_iterations += end.iterations;
        self.curve.interior_iterations += end.interior_iterations;
        if !(end.slack == m || end.energy <= 1e-12 * self.e_ref) {
            return Ok(false);
        }
        self.x.copy_from_slice(&self.buffers.candidate);
        self.phi = phi_start;
        self.keep_point(zero_if_slack(end, m), false, 1.0)?;
        Ok(true)
    }

    /// Keeps `state` at the last angle: its point, its recorded tensions, and the event.
    fn keep_point(
        &mut self,
        state: Equilibrium,
        stored: bool,
        fraction: f64,
    ) -> Result<(), CurveError> {
        let point = CurvePoint { state };
        self.descending.push(point);
        let row = if self.record.is_empty() {
            Vec::new()
        } else {
            let t = self.solver.tensions(self.x, self.phi);
            self.record.iter().map(|&i| t[i]).collect()
        };
        self.tension_rows.push(row);
        self.group_rows
            .push(self.solver.group_states(self.x, self.phi));
        let event = CurveEvent::AngleSolved {
            point: &point,
            positions: self.x,
            fraction,
            stored,
            factorisations: self.factorisations(),
        };
        match report(self.observer, &event) {
            ControlFlow::Continue(()) => Ok(()),
            ControlFlow::Break(()) => Err(CurveError::Cancelled),
        }
    }

    /// Factorisations of the curve so far.
    fn factorisations(&self) -> usize {
        self.solver.factorisations() - self.factorisations_before
    }

    /// The curve in increasing angle.
    fn finish(mut self) -> DeploymentCurve {
        self.descending.reverse();
        self.tension_rows.reverse();
        self.group_rows.reverse();
        self.curve.points = std::mem::take(&mut self.descending);
        self.curve.group_states = std::mem::take(&mut self.group_rows);
        for row in std::mem::take(&mut self.tension_rows) {
            for (r, t) in row.into_iter().enumerate() {
                self.curve.tensions[r].push(t);
            }
        }
        self.curve.factorisations = self.factorisations();
        self.curve
    }
}
