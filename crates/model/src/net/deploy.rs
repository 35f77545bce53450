//! The net's elastic energy over the deployment, `E_c(phi)`, by continuation.
//!
//! Starting from the deployed (design) state at `phi_end` (90 deg) with the free nodes at
//! their design positions, the equilibrium of [`super::solver`] is followed downward to the
//! motion's start angle (the paper's inverse process), each angle warm-started by a tangent
//! predictor `x(phi - h) ~ x(phi) - h dx/dphi` (or the previous state, whichever has the
//! lower energy), or by the quadratic through that tangent and the state before, or by the
//! secant through the last two states, or by the last state carried by the affine map that
//! best fits the boundary's motion, or by the secant through the last two states carried
//! that way, when these have the lower residual. A step that the
//! step control below rejects has solved an equilibrium all the same: it is kept, the
//! shorter retry is predicted by interpolating between the last accepted state and it, and
//! a later step that reaches most of the way there ([`SNAP`]) steps onto it without solving
//! again. At each solved angle the exact slope
//! `dE_c/dphi` comes from the envelope result, so the table `(phi_k, E_k, E'_k)` defines a
//! C1 cubic Hermite curve ([`crate::elastic::HermiteCurve`]) with no fitted
//! polynomial.
//!
//! Step control: on each interval the cubic Hermite piece has a constant third derivative
//! `c3 = 6 (E'_0 + E'_1)/h^2 + 12 (E_0 - E_1)/h^3`. The interpolation error of the piece is
//! `h^4 |E''''| / 384` at its middle, and `E''''` is estimated by the change of `c3` from the
//! previous accepted interval: `err = h^4 |c3 - c3_prev| / (384 (h + h_prev)/2)`. On the
//! first interval (no previous one) the estimate is the trapezoid defect `|E_0 - E_1 + h
//! (E'_0 + E'_1)/2| = h^3 |c3| / 12`, a bound that does not assume smoothness. The step is
//! accepted when `err <= energy_tolerance * E_ref` (`E_ref` the largest energy seen, at
//! least 1e-9 J); the next step is scaled by `0.9 (tol/err)^(1/4)` within `[h/5, 2h]` and
//! `[min_step, max_step]`. A step across which the net changes between partly slack and
//! fully taut is halved until it is at most `event_resolution`, so the fully taut angle is
//! located to that resolution. The onset of tension is not bisected: the states just above
//! it are the solver's hardest (nearly slack, many elements at their kink). Instead, the
//! piece from the last fully slack angle up to the first taut one must stay non-negative,
//! `h E'_1 <= 3 E_1`, and a step that breaks this is cut to `2.8 E_1 / E'_1`, just below
//! the onset that `E ~ c (phi - phi_on)^2` predicts; the onset angle is then bracketed to
//! within 1.4 times its distance to the first taut angle. Once the net is fully slack (every tension below
//! [`super::solver::SLACK_FRACTION`] of the design's largest), `E_c = 0` for the rest of the
//! way down: one solve at the start angle checks that (if the net is taut there after all,
//! the continuation goes on), and the curve is zero in between. That solve starts from the
//! free nodes carried by the affine map that best fits the boundary's motion (when their
//! energy is lower than that of the slack state's own positions).
//!
//! ## Reference
//! `docs/model.md`, "Cable net"; `docs/net-solver.md`; the reference paper, Sect. 3.2.

use serde::{Deserialize, Serialize};

use super::solver::{Equilibrium, EquilibriumSolver, SolveError};

/// How the step control estimates the interpolation error of a cubic Hermite piece.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorEstimate {
    /// From the change of the piece's third derivative since the previous piece (the
    /// default): no work beyond the solves, but it assumes a smooth fourth derivative, and
    /// where elements change state inside the intervals the curve's error was measured at
    /// 1.1-5 times the tolerance.
    #[default]
    Neighbour,
    /// From the piece's own ends: the difference between the quintic Hermite interpolant of
    /// `(E, E', E'')` and the cubic of `(E, E')`, with the exact `E''` of every solved angle
    /// (the path's tangent, one triangular solve or a few). Its curves come closer to the
    /// tolerance (measured 0.7-1.8 times it; the excess where `E''` itself jumps inside an
    /// interval) and it takes more angles on some nets, fewer on others; see the README.
    Quintic,
}

impl ErrorEstimate {
    /// Whether this is the default (the job spec leaves it out then).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// Options of the continuation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveOptions {
    /// Lowest angle of the curve [rad], the motion's start angle; in `(0, phi_end)`.
    pub phi_start: f64,
    /// Design (deployed) angle where the free nodes start at their positions [rad].
    /// Default pi/2.
    pub phi_end: f64,
    /// First step [rad]. Default 0.5 deg.
    pub initial_step: f64,
    /// Largest step [rad]. Default 5 deg.
    pub max_step: f64,
    /// Smallest step before the continuation gives up [rad]. Default 1e-7.
    pub min_step: f64,
    /// Relative energy tolerance of the step control [-]: the largest interpolation error
    /// of the energy curve it aims at, over the largest energy. Default 1e-5.
    pub energy_tolerance: f64,
    /// How the interpolation error is estimated. Default [`ErrorEstimate::Neighbour`].
    pub error_estimate: ErrorEstimate,
    /// Resolution of the fully-taut angle [rad]. Default 0.05 deg.
    pub event_resolution: f64,
    /// A solve that stops short of the solver's tolerance (stalled at kinks of nearly
    /// slack elements) is kept when its residual is at most this times the tension scale;
    /// such angles are counted in [`DeploymentCurve::inexact_angles`]. Default 1e-8, the
    /// equilibrium bound the project holds every solved angle to; 0 keeps only converged
    /// solves.
    pub inexact_tolerance: f64,
    /// Tension scale of the solver's residual test and slack count [N]
    /// ([`SolverOptions::tension_scale`](super::SolverOptions::tension_scale)): `None`, the
    /// default, takes the largest tension of the state solved at `phi_end`, the design state
    /// when `phi_end` is the design angle. A curve that starts lower (a continuation resumed
    /// at an angle already solved) passes the design's, so that what counts as slack and
    /// as converged does not depend on where it starts. Ignored unless finite and > 0.
    pub tension_scale: Option<f64>,
}

impl Default for CurveOptions {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        Self {
            phi_start: deg,
            phi_end: std::f64::consts::FRAC_PI_2,
            initial_step: 0.5 * deg,
            max_step: 5.0 * deg,
            min_step: 1e-7,
            energy_tolerance: 1e-5,
            error_estimate: ErrorEstimate::Neighbour,
            event_resolution: 0.05 * deg,
            inexact_tolerance: 1e-8,
            tension_scale: None,
        }
    }
}

/// One solved angle of the curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    /// The equilibrium at this angle.
    pub state: Equilibrium,
}

/// Why the continuation stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CurveError {
    #[error("cancelled")]
    Cancelled,
    #[error("{0}")]
    Solve(SolveError),
    #[error("step below {min_step} rad at phi = {phi} rad")]
    StepTooSmall { phi: f64, min_step: f64 },
}

impl From<SolveError> for CurveError {
    /// An interrupted solve is a cancelled curve.
    fn from(e: SolveError) -> Self {
        match e {
            SolveError::Interrupted { .. } => Self::Cancelled,
            e => Self::Solve(e),
        }
    }
}

/// The deployment curve of a net.
#[derive(Debug, Clone, PartialEq)]
pub struct DeploymentCurve {
    /// Solved angles in increasing `phi`.
    pub points: Vec<CurvePoint>,
    /// Tension histories of the recorded elements [N]: `tensions[r][k]` is the tension of
    /// recorded element `r` at `points[k]`.
    pub tensions: Vec<Vec<f64>>,
    /// Sparse factorisations over the whole continuation (including rejected steps).
    pub factorisations: usize,
    /// Solver iterations over the whole continuation: of every solve that returned a
    /// state (accepted angles, steps the step control rejected, the check at the start
    /// angle), not of solves that failed.
    pub newton_iterations: usize,
    /// Of these, interior-point iterations (an inexact angle's are counted as Newton
    /// iterations: its failed solve reports only their sum).
    pub interior_iterations: usize,
    /// Steps rejected, by the step control or because their solve failed.
    pub rejected_steps: usize,
    /// Angles kept although their solve stalled short of the tolerance.
    pub inexact_angles: usize,
    /// Number of elements of the net.
    elements: usize,
}

impl DeploymentCurve {
    /// Lowest solved angle with a taut element, scanning upward from the start: the onset
    /// of tension [rad]. `None` if the net is slack everywhere.
    pub fn onset_angle(&self) -> Option<f64> {
        self.points
            .iter()
            .find(|p| p.state.slack < self.element_count())
            .map(|p| p.state.phi)
    }

    /// The highest solved angle below [`DeploymentCurve::onset_angle`], where every
    /// element is slack [rad]: the first element becomes taut between the two (the onset
    /// is bracketed, not bisected). `None` when the net is taut at the lowest angle or
    /// slack at every angle.
    pub fn onset_slack_below(&self) -> Option<f64> {
        let m = self.element_count();
        let first_taut = self.points.iter().position(|p| p.state.slack < m)?;
        first_taut.checked_sub(1).map(|i| self.points[i].state.phi)
    }

    /// Lowest angle above which every solved angle has every element taut [rad].
    pub fn fully_taut_angle(&self) -> Option<f64> {
        let mut out = None;
        for p in self.points.iter().rev() {
            if p.state.slack == 0 {
                out = Some(p.state.phi);
            } else {
                break;
            }
        }
        out
    }

    /// The largest tension over all solved angles [N], its element index and angle.
    pub fn peak_tension(&self) -> Option<(f64, usize, f64)> {
        self.points
            .iter()
            .filter(|p| p.state.max_tension > 0.0)
            .max_by(|a, b| a.state.max_tension.total_cmp(&b.state.max_tension))
            .map(|p| {
                (
                    p.state.max_tension,
                    p.state.max_tension_element,
                    p.state.phi,
                )
            })
    }

    /// Average sparse factorisations per solved angle.
    pub fn factorisations_per_angle(&self) -> f64 {
        self.factorisations as f64 / self.points.len().max(1) as f64
    }

    fn element_count(&self) -> usize {
        self.elements
    }
}

/// The curve, built by [`deployment_curve`]; the element count is kept for the queries.
impl DeploymentCurve {
    fn new(elements: usize, recorded: usize) -> Self {
        Self {
            points: Vec::new(),
            tensions: vec![Vec::new(); recorded],
            factorisations: 0,
            newton_iterations: 0,
            interior_iterations: 0,
            rejected_steps: 0,
            inexact_angles: 0,
            elements,
        }
    }
}

/// A state at which a step was rejected as too coarse ([`deployment_curve`]).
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
/// NaN with [`ErrorEstimate::Neighbour`] (the predictor then takes the tangent from the last
/// factorisation, as it always did) or when the solve left no factorisation; `None` and 0
/// for a fully slack state.
#[derive(Clone)]
struct PathSlope {
    tangent: Option<Vec<f64>>,
    second_derivative: f64,
}

/// Iterative refinement steps of the tangent for [`ErrorEstimate::Quintic`] at most.
const TANGENT_REFINEMENTS: usize = 10;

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

/// The largest difference on `[0, h]` between the quintic Hermite interpolant of `(E, E',
/// E'')` at both ends and the cubic one of `(E, E')`: the cubic's error where the quintic
/// is exact, so an estimate from this interval's own data. The difference vanishes with its
/// slope at both ends, `h^2 s^2 (1 - s)^2 ((1 - s) a + s b)` with `s` in `[0, 1]`, where `2a`
/// and `2b` are the gaps between the true `E''` and the cubic's at the two ends.
/// `None` when an `E''` is not finite (no tangent).
fn quintic_defect(h: f64, e: [f64; 2], d1: [f64; 2], d2: [f64; 2]) -> Option<f64> {
    if !(d2[0].is_finite() && d2[1].is_finite()) {
        return None;
    }
    let slope = (e[1] - e[0]) / h;
    let cubic0 = (6.0 * slope - 4.0 * d1[0] - 2.0 * d1[1]) / h;
    let cubic1 = (-6.0 * slope + 2.0 * d1[0] + 4.0 * d1[1]) / h;
    let a = 0.5 * (d2[0] - cubic0);
    let b = 0.5 * (d2[1] - cubic1);
    let largest = (1..DEFECT_SAMPLES)
        .map(|i| {
            let t = i as f64 / DEFECT_SAMPLES as f64;
            (t * t * (1.0 - t) * (1.0 - t) * ((1.0 - t) * a + t * b)).abs()
        })
        .fold(0.0, f64::max);
    Some(largest * h * h)
}

/// Samples of [`quintic_defect`] over the interval: its largest value lies within
/// `1/DEFECT_SAMPLES` of one of them, and at most a relative 1 % above it.
const DEFECT_SAMPLES: usize = 40;

/// A step reaching at least this fraction of the way to a pending solved state goes there.
const SNAP: f64 = 0.7;

/// Energies below this fraction of the largest are rounding (tensions at the solver's
/// residual): the onset cut of the step control does not apply to them.
const ROUNDING_ENERGY: f64 = 1e-12;

/// A fully slack state carries only rounding-level tensions: its energy and slope are
/// zero (so the Hermite curve is exactly zero where the net is slack).
fn zero_if_slack(mut s: Equilibrium, elements: usize) -> Equilibrium {
    if s.slack == elements {
        s.energy = 0.0;
        s.derivative = 0.0;
    }
    s
}

/// Which state changes a step may not jump over without refinement.
fn regime(slack: usize, elements: usize) -> u8 {
    if slack == elements {
        0
    } else if slack > 0 {
        1
    } else {
        2
    }
}

/// Follows the equilibrium from `options.phi_end` down to `options.phi_start`.
///
/// `x` holds the free coordinates of the design state on entry and those of the last
/// solved angle (the start angle) on return. `record` lists element indices whose tensions
/// are kept. `on_point(point, fraction)` is called after each accepted angle with the
/// fraction of the angle range done; returning `false` cancels.
pub fn deployment_curve(
    solver: &mut EquilibriumSolver,
    x: &mut [f64],
    options: &CurveOptions,
    record: &[usize],
    on_point: &mut dyn FnMut(&CurvePoint, f64) -> bool,
) -> Result<DeploymentCurve, CurveError> {
    deployment_curve_until(solver, x, options, record, on_point, &|| false)
}

/// [`deployment_curve`], also cancelled within one solver iteration when `stop` returns
/// true (see [`EquilibriumSolver::solve_until`]), not only between angles: the solves of
/// one angle of a 1e5-element net, its rejected steps included, can take tens of seconds.
pub fn deployment_curve_until(
    solver: &mut EquilibriumSolver,
    x: &mut [f64],
    options: &CurveOptions,
    record: &[usize],
    on_point: &mut dyn FnMut(&CurvePoint, f64) -> bool,
    stop: &dyn Fn() -> bool,
) -> Result<DeploymentCurve, CurveError> {
    let m = solver.element_count();
    let mut curve = DeploymentCurve::new(m, record.len());
    let f0 = solver.factorisations();
    let span = (options.phi_end - options.phi_start).max(f64::MIN_POSITIVE);
    let mut descending: Vec<CurvePoint> = Vec::new();
    let mut tension_rows: Vec<Vec<f64>> = Vec::new();
    let keep = |solver: &EquilibriumSolver, x: &[f64], phi: f64| -> Vec<f64> {
        if record.is_empty() {
            return Vec::new();
        }
        let t = solver.tensions(x, phi);
        record.iter().map(|&i| t[i]).collect()
    };

    let mut phi = options.phi_end;
    let first = solver.solve_until(phi, x, stop)?;
    solver.set_tension_scale(match options.tension_scale {
        Some(scale) if scale.is_finite() && scale > 0.0 => scale,
        _ => first.max_tension,
    });
    curve.newton_iterations += first.iterations;
    curve.interior_iterations += first.interior_iterations;
    let mut e_ref = first.energy.max(1e-9);
    let mut slope = PathSlope::of(solver, x, phi, &first, options.error_estimate);
    trace_angle(&first, false, solver.factorisations() - f0);
    let point = CurvePoint { state: first };
    descending.push(point);
    tension_rows.push(keep(solver, x, phi));
    if !on_point(&point, 0.0) {
        return Err(CurveError::Cancelled);
    }
    let mut h = options.initial_step.min(options.max_step);
    let mut x_trial = x.to_vec();
    let mut x_alt = x.to_vec();
    let mut x_far = x.to_vec();
    let mut checked_slack = false;
    // The solved state before the last one, for the secant predictor.
    let mut older: Option<(f64, Vec<f64>)> = None;
    // Third derivative and width of the last accepted Hermite piece.
    let mut last_piece: Option<(f64, f64)> = None;
    // Equilibria solved at steps that the step control rejected as too coarse, nearest
    // last (each rejection retries closer to `phi`). They are exact states: the
    // continuation steps onto them instead of solving there again, and interpolates
    // between `x` and the nearest of them as its predictor for the angles in between.
    let mut pending: Vec<Pending> = Vec::new();
    while phi > options.phi_start {
        pending.retain(|p| p.phi < phi);
        let remaining = phi - options.phi_start;
        if h >= remaining || remaining - h < 0.1 * h {
            h = remaining;
        }
        // Step onto the nearest solved state when the step would reach most of the way.
        let stored = match pending.last() {
            Some(p) if h >= SNAP * (phi - p.phi) && p.rejected_from != phi => {
                h = phi - p.phi;
                true
            }
            _ => false,
        };
        let phi_new = if stored {
            pending[pending.len() - 1].phi
        } else if h == remaining {
            options.phi_start
        } else {
            phi - h
        };
        let prev = descending[descending.len() - 1].state;
        // Predictor: tangent step or previous state, whichever has the lower energy.
        x_trial.copy_from_slice(x);
        let mut tangent = None;
        let fresh;
        if prev.slack < m
            && !stored
            && let Some(dx) = match slope.tangent.as_ref() {
                Some(dx) => Some(dx),
                None => {
                    fresh = solver.tangent(x, phi);
                    fresh.as_ref()
                }
            }
        {
            x_alt.copy_from_slice(x);
            for (xi, di) in x_alt.iter_mut().zip(dx) {
                *xi -= h * di;
            }
            if solver.energy(&x_alt, phi_new) < solver.energy(&x_trial, phi_new) {
                x_trial.copy_from_slice(&x_alt);
            }
            tangent = Some(dx);
        }
        // Quadratic predictor through the tangent and the state before, when its residual
        // is lower: the stiff cables turn the tangent's O(h^2) position error into
        // residuals of the order of the tensions on the steps of the partly slack states.
        if let (Some(dx), Some((phi_older, x_older))) = (tangent, older.as_ref()) {
            let h1 = phi_older - phi;
            for (((a, &xi), &xo), &di) in x_alt.iter_mut().zip(x.iter()).zip(x_older).zip(dx) {
                let c = (xo - xi - h1 * di) / (h1 * h1);
                *a = xi - h * di + c * h * h;
            }
            if solver.max_residual(&x_alt, phi_new) < solver.max_residual(&x_trial, phi_new) {
                x_trial.copy_from_slice(&x_alt);
            }
        }
        // Secant predictor through the last two solved states, when its residual is lower:
        // in the partly slack states the path x(phi) bends too fast for the tangent.
        if let Some((phi_older, x_older)) = older.as_ref()
            && prev.slack < m
            && !stored
        {
            let f = h / (phi_older - phi);
            for ((a, &xi), &xo) in x_alt.iter_mut().zip(x.iter()).zip(x_older) {
                *a = xi + (xi - xo) * f;
            }
            if solver.max_residual(&x_alt, phi_new) < solver.max_residual(&x_trial, phi_new) {
                x_trial.copy_from_slice(&x_alt);
            }
        }
        // Interpolation towards the nearest solved state below, when its residual is lower.
        // (Not towards a fully slack state: its free nodes are anywhere the net is slack.)
        if let Some(p) = pending.last()
            && !stored
            && p.state.slack < m
        {
            let f = h / (phi - p.phi);
            for ((a, &xi), &xp) in x_alt.iter_mut().zip(x.iter()).zip(&p.x) {
                *a = xi + (xp - xi) * f;
            }
            if solver.max_residual(&x_alt, phi_new) < solver.max_residual(&x_trial, phi_new) {
                x_trial.copy_from_slice(&x_alt);
            }
        }
        // The last state carried by the boundary's best-fit affine motion, when its residual
        // is lower: on steps where the net's shape follows the ring more closely than its
        // tangent does (7 of the 9,967-element curve's steps, which then took 69
        // factorisations instead of 73, and 173 instead of 194 at 99,361 elements).
        if !stored {
            carried_with_boundary(solver, x, phi, phi_new, &mut x_alt);
            let carried_residual = solver.max_residual(&x_alt, phi_new);
            let mut best = solver.max_residual(&x_trial, phi_new);
            if carried_residual < best {
                x_trial.copy_from_slice(&x_alt);
                best = carried_residual;
            }
            // The secant through the last two states, both carried to the new angle: the
            // net's motion relative to the ring, extrapolated. (It won on 15 of the 9,967-
            // element curve's steps, in the collapse with 3.3-8.3 N against 8.6-22 N, and
            // took the curves of 3,433 / 9,967 / 34,933 elements from 67 / 69 / 159
            // factorisations to 61 / 62 / 150.)
            if let Some((phi_older, x_older)) = older.as_ref()
                && prev.slack < m
            {
                carried_with_boundary(solver, x_older, *phi_older, phi_new, &mut x_far);
                let f = h / (phi_older - phi);
                for (o, &c) in x_far.iter_mut().zip(x_alt.iter()) {
                    *o = c + f * (c - *o);
                }
                if solver.max_residual(&x_far, phi_new) < best {
                    x_trial.copy_from_slice(&x_far);
                }
            }
        }
        let mut inexact = false;
        let mut new_slope = None;
        let solved = if stored {
            let p = &pending[pending.len() - 1];
            x_trial.copy_from_slice(&p.x);
            inexact = p.inexact;
            new_slope = Some(p.slope.clone());
            Ok(p.state)
        } else {
            solver.solve_until(phi_new, &mut x_trial, stop)
        };
        let state = match solved {
            Ok(s) => zero_if_slack(s, m),
            // A solve stalled at kinks close to the solution: kept, and counted, when its
            // residual is within `inexact_tolerance` of the tension scale.
            Err(SolveError::NoConvergence {
                iterations,
                residual,
                ..
            }) if residual <= options.inexact_tolerance * solver.options().tension_scale => {
                inexact = true;
                zero_if_slack(solver.state(&x_trial, phi_new, iterations), m)
            }
            Err(SolveError::Interrupted { .. }) => return Err(CurveError::Cancelled),
            Err(e) => {
                tracing::debug!(
                    from_deg = phi.to_degrees(),
                    to_deg = phi_new.to_degrees(),
                    error = %e,
                    factorisations = solver.factorisations() - f0,
                    "net curve: solve failed, step shortened"
                );
                curve.rejected_steps += 1;
                h *= 0.25;
                if h < options.min_step {
                    return Err(e.into());
                }
                continue;
            }
        };
        if !stored {
            curve.newton_iterations += state.iterations;
            curve.interior_iterations += state.interior_iterations;
        }
        let new_slope = match new_slope {
            Some(s) => s,
            None => PathSlope::of(solver, &x_trial, phi_new, &state, options.error_estimate),
        };
        e_ref = e_ref.max(state.energy);
        // The piece runs from phi_new (energy state) to phi (energy prev).
        let c3 = 6.0 * (prev.derivative + state.derivative) / (h * h)
            + 12.0 * (state.energy - prev.energy) / (h * h * h);
        let neighbour = match last_piece {
            Some((c3_prev, h_prev)) => h.powi(4) * (c3 - c3_prev).abs() / (192.0 * (h + h_prev)),
            None => h.powi(3) * c3.abs() / 12.0,
        };
        // (The quintic estimate falls back on the neighbour one where an end has no E''.)
        let err = quintic_defect(
            h,
            [state.energy, prev.energy],
            [state.derivative, prev.derivative],
            [new_slope.second_derivative, slope.second_derivative],
        )
        .unwrap_or(neighbour);
        let tol = options.energy_tolerance * e_ref;
        // Only the fully taut angle is bisected: the states just above the onset of tension
        // are the solver's hardest (nearly slack, many elements at their kink), and the
        // energy control already refines the steps where E_c rises from zero.
        let (r0, r1) = (regime(prev.slack, m), regime(state.slack, m));
        let event = r0 != r1 && r0.min(r1) > 0;
        // The piece from a fully slack angle (E = E' = 0) up to a taut one is
        // `E_1 s^2 (3 - 2 s) + h E'_1 s^2 (s - 1)`, `s` in [0, 1]: non-negative if and only if
        // `h E'_1 <= 3 E_1`. Near the onset `E ~ c (phi - phi_on)^2`, so the step is cut to
        // `2.8 E_1 / E'_1`, just below the onset that this quadratic predicts (where the
        // net should be slack, and the solve is cheap).
        // (Not from a state whose energy is at rounding level: its few "taut" elements carry
        // tensions at the solver's residual, and the cut would shrink the step to nothing.)
        let onset_too_coarse = r1 == 0
            && r0 > 0
            && prev.energy > ROUNDING_ENERGY * e_ref
            && h * prev.derivative > 3.0 * prev.energy;
        let too_coarse = err > tol || (event && h > options.event_resolution) || onset_too_coarse;
        if too_coarse && h > options.min_step {
            tracing::debug!(
                from_deg = phi.to_degrees(),
                to_deg = phi_new.to_degrees(),
                stored,
                error_over_tolerance = err / tol,
                event,
                onset = onset_too_coarse,
                energy = state.energy,
                factorisations = solver.factorisations() - f0,
                "net curve: step rejected"
            );
            curve.rejected_steps += 1;
            if stored {
                // Not again from this angle: the next try solves closer.
                if let Some(p) = pending.last_mut() {
                    p.rejected_from = phi;
                }
            } else {
                pending.push(Pending {
                    phi: phi_new,
                    x: x_trial.clone(),
                    state,
                    slope: new_slope,
                    inexact,
                    // The step from here onto it was just rejected.
                    rejected_from: phi,
                });
            }
            let shrink = if onset_too_coarse {
                (2.8 * prev.energy / (prev.derivative * h)).clamp(0.01, 0.9)
            } else if err > tol {
                (0.9 * (tol / err).powf(0.25)).clamp(0.2, 0.5)
            } else {
                0.5
            };
            h = (h * shrink).max(options.min_step);
            continue;
        }
        if too_coarse {
            return Err(CurveError::StepTooSmall {
                phi,
                min_step: options.min_step,
            });
        }
        if inexact {
            curve.inexact_angles += 1;
        }
        match older.as_mut() {
            Some((p_older, x_older)) => {
                *p_older = phi;
                x_older.copy_from_slice(x);
            }
            None => older = Some((phi, x.to_vec())),
        }
        x.copy_from_slice(&x_trial);
        phi = phi_new;
        slope = new_slope;
        last_piece = Some((c3, h));
        trace_angle(&state, stored, solver.factorisations() - f0);
        let point = CurvePoint { state };
        descending.push(point);
        tension_rows.push(keep(solver, x, phi));
        if !on_point(&point, (options.phi_end - phi) / span) {
            return Err(CurveError::Cancelled);
        }
        // (Not while a state solved below is taut: the net tightens again there, and the
        // curve must not be set to zero across it.)
        if state.slack == m
            && !checked_slack
            && phi > options.phi_start
            && pending.iter().all(|p| p.state.slack == m)
        {
            // The net has gone fully slack: the rest of the curve is zero. One solve at the
            // start angle checks it (and the continuation goes on if it is not).
            checked_slack = true;
            x_alt.copy_from_slice(x);
            // Started from the free nodes carried along by the boundary's motion, when that
            // has the lower energy: the fully slack state's own positions, with the
            // boundary at the start angle, stretch the rim elements (1.6e6 J against 113 J
            // on the paper's net; the check took 9 factorisations on the 34,933-element
            // net, 1 from the carried positions).
            carried_with_boundary(solver, x, phi, options.phi_start, &mut x_trial);
            if solver.energy(&x_trial, options.phi_start) < solver.energy(&x_alt, options.phi_start)
            {
                x_alt.copy_from_slice(&x_trial);
            }
            let end = solver.solve_until(options.phi_start, &mut x_alt, stop);
            if let Err(SolveError::Interrupted { .. }) = end {
                return Err(CurveError::Cancelled);
            }
            if let Ok(end) = end {
                curve.newton_iterations += end.iterations;
                curve.interior_iterations += end.interior_iterations;
                if end.slack == m || end.energy <= 1e-12 * e_ref {
                    x.copy_from_slice(&x_alt);
                    phi = options.phi_start;
                    let point = CurvePoint {
                        state: zero_if_slack(end, m),
                    };
                    trace_angle(&point.state, false, solver.factorisations() - f0);
                    descending.push(point);
                    tension_rows.push(keep(solver, x, phi));
                    if !on_point(&point, 1.0) {
                        return Err(CurveError::Cancelled);
                    }
                    break;
                }
            }
        }
        let grow = if err > 0.0 {
            (0.9 * (tol / err).powf(0.25)).clamp(0.2, 2.0)
        } else {
            2.0
        };
        h = (h * grow).clamp(options.min_step, options.max_step);
    }
    descending.reverse();
    tension_rows.reverse();
    curve.points = descending;
    for row in tension_rows {
        for (r, t) in row.into_iter().enumerate() {
            curve.tensions[r].push(t);
        }
    }
    curve.factorisations = solver.factorisations() - f0;
    Ok(curve)
}

/// The debug event of an angle the curve keeps (`stored`: stepped onto a state solved
/// earlier), with the factorisations of the curve so far.
fn trace_angle(state: &Equilibrium, stored: bool, factorisations: usize) {
    tracing::debug!(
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

/// The free positions `x` at `phi` carried to `phi_new` by the affine map that best fits
/// the boundary nodes' motion ([`affine_fit`]), into `out`; `x` itself when the boundary
/// nodes do not span space.
fn carried_with_boundary(
    solver: &EquilibriumSolver,
    x: &[f64],
    phi: f64,
    phi_new: f64,
    out: &mut [f64],
) {
    out.copy_from_slice(x);
    let from = solver.boundary_positions(phi);
    let to = solver.boundary_positions(phi_new);
    if let Some(map) = affine_fit(&from, &to) {
        for (a, xi) in out.chunks_exact_mut(3).zip(x.chunks_exact(3)) {
            let y = map * nalgebra::Vector4::new(xi[0], xi[1], xi[2], 1.0);
            a.copy_from_slice(y.as_slice());
        }
    }
}

/// The affine map `y = A p + b`, as the 3x4 matrix `[A b]`, that maps the points `from`
/// onto `to` in least squares (normal equations); `None` when `from` does not span space.
fn affine_fit(
    from: &[nalgebra::Vector3<f64>],
    to: &[nalgebra::Vector3<f64>],
) -> Option<nalgebra::Matrix3x4<f64>> {
    let mut ptp = nalgebra::Matrix4::<f64>::zeros();
    let mut ytp = nalgebra::Matrix3x4::<f64>::zeros();
    for (p, y) in from.iter().zip(to) {
        let q = nalgebra::Vector4::new(p.x, p.y, p.z, 1.0);
        ptp += q * q.transpose();
        ytp += y * q.transpose();
    }
    let map = ytp * ptp.try_inverse()?;
    map.iter().all(|v| v.is_finite()).then_some(map)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::elastic::HermiteCurve;
    use crate::net::{GenerateSpec, RestLengths, generate_form_found};
    use crate::truss::{Truss, TrussParams};

    /// The paper's 18-bay net, form-found: its solver and design positions.
    fn paper_net() -> (EquilibriumSolver, Vec<f64>) {
        let truss = Truss::new(TrussParams::paper_18_bay()).unwrap();
        let (file, _) = generate_form_found(&truss, &GenerateSpec::paper(18)).unwrap();
        let net = file.compile(18, RestLengths::Required).unwrap();
        let solver = EquilibriumSolver::new(&net, &truss, Default::default()).unwrap();
        let x = net
            .free_positions
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect();
        (solver, x)
    }

    /// The carried positions: the identity for no motion. From 90 deg to 1 deg on the
    /// paper's net the batten ends travel up to 4.8 m and the fit misses them by at most
    /// 0.42 m (the linkage is not affine; asserted below a tenth of the travel), and the
    /// carried design positions hold 0.17 J against 1.7e6 J for the design positions left
    /// where they are (asserted below 1e-5 of it).
    #[test]
    fn free_nodes_carried_with_the_boundary() {
        let (solver, x) = paper_net();
        let deg = std::f64::consts::PI / 180.0;
        let mut y = vec![0.0; x.len()];
        carried_with_boundary(&solver, &x, 90.0 * deg, 90.0 * deg, &mut y);
        let moved = x
            .iter()
            .zip(&y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(moved <= 1e-12, "{moved} m");
        let (from, to) = (
            solver.boundary_positions(90.0 * deg),
            solver.boundary_positions(deg),
        );
        let map = affine_fit(&from, &to).unwrap();
        let (mut miss, mut travel) = (0.0f64, 0.0f64);
        for (a, b) in from.iter().zip(&to) {
            let c = map * nalgebra::Vector4::new(a.x, a.y, a.z, 1.0);
            miss = miss.max((c - b).norm());
            travel = travel.max((b - a).norm());
        }
        assert!(
            miss < 0.1 * travel,
            "fit misses by {miss} m, travel {travel} m"
        );
        carried_with_boundary(&solver, &x, 90.0 * deg, deg, &mut y);
        let (e_carried, e_design) = (solver.energy(&y, deg), solver.energy(&x, deg));
        assert!(
            e_carried < 1e-5 * e_design,
            "{e_carried} J carried against {e_design} J"
        );
    }

    /// The fit recovers a known affine map (a rotation, a stretch and a shift) exactly from
    /// the paper truss's batten ends at 60 deg, and finds no map for points in one plane.
    #[test]
    fn the_affine_fit_recovers_an_affine_motion() {
        let (solver, _) = paper_net();
        let from = solver.boundary_positions(60f64.to_radians());
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let a = nalgebra::Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
            * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(0.7, 1.2, 0.9));
        let b = nalgebra::Vector3::new(0.25, -1.5, 3.0);
        let to: Vec<_> = from.iter().map(|p| a * p + b).collect();
        let map = affine_fit(&from, &to).unwrap();
        let worst = (map.fixed_view::<3, 3>(0, 0) - a)
            .abs()
            .max()
            .max((map.column(3) - b).abs().max());
        assert!(worst <= 1e-12, "{worst}");
        let flat: Vec<_> = from
            .iter()
            .map(|p| nalgebra::Vector3::new(p.x, p.y, 0.0))
            .collect();
        assert!(affine_fit(&flat, &to).is_none());
    }

    /// The quintic defect is the cubic Hermite piece's true error when the energy is a
    /// quintic (the quintic interpolant is then exact): on three quintics over intervals of
    /// different lengths and origins, against the largest error of the dynamics' cubic
    /// ([`HermiteCurve`]) on 2,001 points (asserted within 1 %, the 40 samples' resolution,
    /// and never above it).
    #[test]
    fn the_quintic_defect_is_the_cubic_s_error_on_a_quintic() {
        let cases: [([f64; 6], f64, f64); 3] = [
            ([1.0, -2.0, 0.5, 3.0, -1.5, 0.7], 0.3, 0.4),
            ([0.0, 0.0, 0.0, 0.0, 0.0, 1.0], -1.0, 2.0),
            ([5.0, 1.0, -4.0, 2.0, 8.0, -6.0], 1.2, 0.05),
        ];
        for (c, a, h) in cases {
            let p = |x: f64| c.iter().rev().fold(0.0, |acc, ck| acc * x + ck);
            let dp = |x: f64| (1..6).rev().fold(0.0, |acc, k| acc * x + k as f64 * c[k]);
            let d2p = |x: f64| {
                (2..6)
                    .rev()
                    .fold(0.0, |acc, k| acc * x + (k * (k - 1)) as f64 * c[k])
            };
            let b = a + h;
            // The cubic Hermite curve that the dynamics use, through both ends.
            let curve =
                HermiteCurve::new(vec![a, b], vec![p(a), p(b)], Some(vec![dp(a), dp(b)])).unwrap();
            let truth = (0..=2000)
                .map(|i| {
                    let x = a + h * i as f64 / 2000.0;
                    (p(x) - curve.eval(x).0).abs()
                })
                .fold(0.0, f64::max);
            let defect = quintic_defect(h, [p(a), p(b)], [dp(a), dp(b)], [d2p(a), d2p(b)]).unwrap();
            assert!(
                defect <= truth * (1.0 + 1e-12) && defect >= 0.99 * truth,
                "interval [{a}, {b}]: defect {defect:e} against the error {truth:e}"
            );
        }
        assert_eq!(
            quintic_defect(1.0, [0.0; 2], [0.0; 2], [f64::NAN, 0.0]),
            None
        );
    }
}
