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

mod continuation;
mod predict;
mod step_control;

use serde::{Deserialize, Serialize};

use std::ops::ControlFlow;

#[cfg(doc)]
use super::observe::NoObserver;
use super::observe::{CurveEvent, CurveObserver};
use super::solver::{Equilibrium, EquilibriumSolver, GroupState, SolveError};
use continuation::Continuation;

/// How the step control estimates the interpolation error of a cubic Hermite piece.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    /// The element groups' names ([`EquilibriumSolver::group_names`]).
    pub groups: Vec<String>,
    /// Every group's state at every point: `group_states[k][g]` is group `g` at
    /// `points[k]` (its largest tension and taut count, for every net, recorded or not).
    pub group_states: Vec<Vec<GroupState>>,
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
    fn new(elements: usize, recorded: usize, groups: Vec<String>) -> Self {
        Self {
            points: Vec::new(),
            tensions: vec![Vec::new(); recorded],
            groups,
            group_states: Vec::new(),
            factorisations: 0,
            newton_iterations: 0,
            interior_iterations: 0,
            rejected_steps: 0,
            inexact_angles: 0,
            elements,
        }
    }
}

/// Follows the equilibrium from `options.phi_end` down to `options.phi_start`.
///
/// `x` holds the free coordinates of the design state on entry and those of the last
/// solved angle (the start angle) on return. `record` lists element indices whose tensions
/// are kept. `observer` is checked before every solver iteration and sees every
/// [`CurveEvent`] (each accepted angle with the fraction of the angle range done); when it
/// says stop the curve ends with [`CurveError::Cancelled`]. Pass [`NoObserver`] for none.
///
/// ```
/// use meshdeploy_model::net::{
///     CurveOptions, EquilibriumSolver, GenerateSpec, NoObserver, RestLengths, SolverOptions,
///     deployment_curve, generate_form_found,
/// };
/// use meshdeploy_model::truss::{Truss, TrussParams};
///
/// let truss = Truss::new(TrussParams::paper_18_bay())?;
/// let (file, _) = generate_form_found(&truss, &GenerateSpec::paper(18))?;
/// let net = file.compile(18, RestLengths::Required)?;
/// let mut solver = EquilibriumSolver::new(&net, &truss, SolverOptions::default())?;
/// let mut x: Vec<f64> = net.free_positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
/// let options = CurveOptions::default();
/// let curve = deployment_curve(&mut solver, &mut x, &options, &[], &mut NoObserver)?;
///
/// // From the start angle up to the design angle, every solved angle in equilibrium.
/// let (first, last) = (curve.points[0].state, curve.points[curve.points.len() - 1].state);
/// assert_eq!(first.phi, options.phi_start);
/// assert_eq!(last.phi, options.phi_end);
/// let scale = last.max_tension;
/// assert!(curve.points.iter().all(|p| p.state.max_residual <= 1e-8 * scale));
/// // The net is slack at the start angle and holds its design energy at 90 deg.
/// assert_eq!(first.energy, 0.0);
/// assert!(last.energy > 0.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn deployment_curve(
    solver: &mut EquilibriumSolver,
    x: &mut [f64],
    options: &CurveOptions,
    record: &[usize],
    observer: &mut dyn CurveObserver,
) -> Result<DeploymentCurve, CurveError> {
    Continuation::start(solver, x, options, record, observer)?.run()
}

/// The equilibria at `angles` [rad] from one continuation: [`deployment_curve`] from the
/// design state `x` at `options.phi_end` down to the lowest of `angles`, then each angle
/// solved warm-started from the state of that continuation nearest it (taken as it is
/// when the continuation kept that very angle). Returns, in the order of `angles`, each
/// angle's equilibrium and its free coordinates [m].
///
/// The same equilibria as a continuation that lands on every requested angle, to the
/// solver's tolerance, at the cost of one curve and one solve per angle; the curve's
/// tension scale (that of `options`, default the design's largest tension) is that of
/// every solve. `observer` sees the curve and every solve, as in [`deployment_curve`].
///
/// ```
/// use meshdeploy_model::net::{
///     CurveOptions, EquilibriumSolver, GenerateSpec, NoObserver, RestLengths, SolverOptions,
///     equilibria_at, generate_form_found,
/// };
/// use meshdeploy_model::truss::{Truss, TrussParams};
///
/// let mut params = TrussParams::paper_18_bay();
/// params.bays = 12;
/// params.longeron_length = 4.8 * (std::f64::consts::PI / 12.0).sin();
/// let truss = Truss::new(params)?;
/// let (file, _) = generate_form_found(&truss, &GenerateSpec::paper(12))?;
/// let net = file.compile(12, RestLengths::Required)?;
/// let mut solver = EquilibriumSolver::new(&net, &truss, SolverOptions::default())?;
/// let x: Vec<f64> = net.free_positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
/// let angles = [85f64.to_radians(), 89f64.to_radians(), 30f64.to_radians()];
/// let options = CurveOptions::default();
/// let states = equilibria_at(&mut solver, &x, &options, &angles, &mut NoObserver)?;
///
/// // Each angle in equilibrium at its positions to the solver's tolerance (relative to the
/// // larger of the design's and the state's largest tension), in the order asked; slack
/// // at 30 deg, taut above.
/// let design = solver.solve(options.phi_end, &mut x.clone(), &mut NoObserver)?;
/// let relative = SolverOptions::default().residual_tolerance;
/// for ((state, positions), &phi) in states.iter().zip(&angles) {
///     assert_eq!(state.phi, phi);
///     let tolerance = relative * state.max_tension.max(design.max_tension);
///     assert!(solver.max_residual(positions, phi) <= tolerance);
/// }
/// assert!(states[0].0.energy > 0.0 && states[1].0.energy > 0.0);
/// assert_eq!(states[2].0.energy, 0.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn equilibria_at(
    solver: &mut EquilibriumSolver,
    x: &[f64],
    options: &CurveOptions,
    angles: &[f64],
    observer: &mut dyn CurveObserver,
) -> Result<Vec<(Equilibrium, Vec<f64>)>, CurveError> {
    let lowest = angles.iter().copied().fold(options.phi_end, f64::min);
    let curve_options = CurveOptions {
        phi_start: lowest,
        ..*options
    };
    let mut nearest = Nearest {
        inner: observer,
        angles,
        states: vec![None; angles.len()],
    };
    let mut x_curve = x.to_vec();
    deployment_curve(solver, &mut x_curve, &curve_options, &[], &mut nearest)?;
    let Nearest { inner, states, .. } = nearest;
    let mut out = Vec::with_capacity(angles.len());
    for (&phi, nearest) in angles.iter().zip(states) {
        let Some((_, state, mut positions)) = nearest else {
            unreachable!("a curve keeps at least its first angle");
        };
        let state = if state.phi == phi {
            state
        } else {
            solver.solve(phi, &mut positions, inner)?
        };
        out.push((state, positions));
    }
    Ok(out)
}

/// Passes everything on to `inner`, and keeps for each of `angles` the accepted state of
/// the curve nearest it: its distance [rad], the state and its free coordinates [m].
struct Nearest<'a> {
    inner: &'a mut dyn CurveObserver,
    angles: &'a [f64],
    states: Vec<Option<(f64, Equilibrium, Vec<f64>)>>,
}

impl CurveObserver for Nearest<'_> {
    fn check(&mut self) -> ControlFlow<()> {
        self.inner.check()
    }

    fn observe(&mut self, event: &CurveEvent<'_>) -> ControlFlow<()> {
        if let CurveEvent::AngleSolved {
            point, positions, ..
        } = event
        {
            for (&phi, nearest) in self.angles.iter().zip(&mut self.states) {
                let distance = (point.state.phi - phi).abs();
                if nearest.as_ref().is_none_or(|(best, ..)| distance < *best) {
                    *nearest = Some((distance, point.state, positions.to_vec()));
                }
            }
        }
        self.inner.observe(event)
    }
}

#[cfg(test)]
mod tests {
    use super::predict::{affine_fit, carried_with_boundary};
    use super::step_control::quintic_defect;
    use super::*;
    use crate::elastic::HermiteCurve;
    use crate::net::{GenerateSpec, NoObserver, RestLengths, SolverOptions, generate_form_found};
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

    /// [`equilibria_at`] against a continuation that lands on every requested angle (a
    /// curve from each angle down to the next lower one, warm-started from the one above):
    /// the same equilibria, each in equilibrium to the solver's tolerance
    /// (`residual_tolerance`, 5e-11 by default, times the larger of the design's and the
    /// state's largest tension) and
    /// their energies within 1e-12 of the design energy, on the paper's net at taut, nearly
    /// slack and slack angles, asked in no order.
    #[test]
    fn equilibria_at_angles_are_those_of_curves_landing_on_them() {
        let degrees = [85.0, 89.5, 80.0, 79.7, 79.65, 60.0, 82.0, 90.0];
        let angles: Vec<f64> = degrees.iter().map(|d: &f64| d.to_radians()).collect();
        let options = CurveOptions::default();
        let (mut solver, x) = paper_net();
        let new = equilibria_at(&mut solver, &x, &options, &angles, &mut NoObserver).unwrap();

        let (mut solver, mut x) = paper_net();
        let design = solver
            .solve(options.phi_end, &mut x, &mut NoObserver)
            .unwrap();
        solver.set_tension_scale(design.max_tension);
        let mut order: Vec<usize> = (0..angles.len()).collect();
        order.sort_by(|&i, &j| angles[j].total_cmp(&angles[i]));
        let mut old = vec![None; angles.len()];
        let mut from = options.phi_end;
        for &i in &order {
            let target = angles[i];
            old[i] = Some(if target >= from {
                solver.solve(target, &mut x, &mut NoObserver).unwrap()
            } else {
                let landing = CurveOptions {
                    phi_start: target,
                    phi_end: from,
                    tension_scale: Some(design.max_tension),
                    ..options
                };
                let curve =
                    deployment_curve(&mut solver, &mut x, &landing, &[], &mut NoObserver).unwrap();
                curve.points[0].state
            });
            from = target;
        }

        let relative = SolverOptions::default().residual_tolerance;
        for (((state, positions), old), &phi) in new.iter().zip(&old).zip(&angles) {
            let old = old.unwrap();
            let tolerance = relative * design.max_tension.max(state.max_tension);
            assert_eq!(state.phi, phi);
            assert!(state.max_residual <= tolerance && old.max_residual <= tolerance);
            assert!(solver.max_residual(positions, phi) <= tolerance);
            assert!((state.energy - old.energy).abs() <= 1e-12 * design.energy);
        }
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
