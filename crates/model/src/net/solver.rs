//! Tension-only equilibrium of the free nodes for given boundary positions (Eqs. 23-24).
//!
//! For boundary positions `r_b(phi)` from the truss, the free nodes `x` sit where the
//! elastic energy
//!
//! ```text
//! E_c(x, phi) = sum_e 1/2 k_e max(|C_e| - l_e, 0)^2        (Eq. 24)
//! ```
//!
//! is at a minimum (the equilibrium of Eq. 23). `E_c` is convex in `x` (a convex,
//! non-decreasing function of a norm of an affine map), C1, and piecewise C2. Its gradient
//! at node `i` is `sum_e -t_e u_e` over the elements at `i`, with tension
//! `t_e = k_e max(L_e - l_e, 0)` and `u_e` the unit vector from `i` to the other end; the
//! Hessian block of a taut element is `K_e = k_e u u^T + (t_e/L_e)(I - u u^T)`, zero for a
//! slack one.
//!
//! The solver is a smoothing Newton method (a Levenberg-regularised Newton method with a
//! line search, on a smoothed energy whose smoothing vanishes with the residual). The
//! tension-only kink makes the Newton matrix jump between `0` and `k u u^T` as an element
//! crosses `L = l`, and in the nearly slack states at the end of the net's tension many
//! elements sit *at* their kink at the solution (taut to rounding, carrying nothing): the
//! generalised Hessian is then singular and Newton steps overshoot along the soft
//! directions of the net, to crawl back one element at a time. Each iteration therefore
//! takes its step on the energy of the smoothed law
//!
//! ```text
//! t_d(s) = k (s + sqrt(s^2 + d^2)) / 2,      s = L - l,
//! ```
//!
//! (Chen-Harker-Kanzow-Smale smoothing of `k max(s, 0)`: convex, C-infinity, `t_d - t` at
//! most `k d / 2`) with `d = SMOOTHING res / k_max`, `res` the residual of the *exact*
//! problem, never growing within a solve. Far from the solution the kinks are rounded over
//! the strains the step can change; near it `d` falls with the residual, so the iteration
//! is the exact semismooth Newton method in the end. Convergence is always tested on the
//! exact residual, and every reported quantity (energy, tensions, slope) is exact.
//!
//! The linear system is `(H_d + mu I) p = -g_d`, `mu = 1e-10 k_max + min(LEVENBERG
//! |g|_inf / l_mean, 1e-3 k_max)`, so the shifted matrix is positive definite even when elements are
//! slack and the shift vanishes as the residual does.
//!
//! Smoothing does not cure the partly slack states where thousands of elements change
//! between slack and taut from one angle to the next (the collapse of the net's tension on
//! large nets): the line search then cuts step after step at elements the Newton model
//! holds slack, and the iteration needs 60-100 factorisations per angle. A partly slack
//! state that Newton has not solved in [`SolverOptions::interior_after`] iterations
//! ([`SolverOptions::interior_after_repeat`] when the solver's last solve went there too)
//! is handed to a
//! primal-dual interior-point iteration ([`interior`]) with tensions and gaps as unknowns
//! of their own, which typically needs 5-30 iterations there, whatever the number of
//! elements that change state, and converges superlinearly to the tolerance once its
//! complementarity `mu` is small, also in the last, nearly slack states where most
//! elements sit at their kink. What it leaves within [`POLISH_WITHIN`] times the tolerance
//! Newton polishes; a solve it leaves farther off fails, and the continuation shortens its
//! step.
//!
//! The pieces are types of their own: the net system ([`system`]: energy, gradient,
//! Hessian, assembly into the factor's slots), the Newton iteration ([`newton`]) and the
//! interior-point iteration ([`interior`]) over it, and the sparse linear algebra
//! ([`linear`]). The sparsity pattern of `H` (3x3 blocks for each pair of free nodes
//! joined by an element) is analysed once with faer's symbolic Cholesky; each Newton step
//! refactors numerically into the same buffers. On nets of
//! [`SolverOptions::split_min_free`] free nodes and more the matrix is split in two domains
//! joined by a separator, each domain's interior ordered by nested dissection, factorised
//! and solved on two threads; smaller ones are ordered by AMD and factorised whole on one
//! (see [`PAR`]). The last factorisation also gives the tangent
//! `dx/dphi = H^{-1} sum_e K_e dr_b/dphi` used as a predictor by the continuation in
//! [`super::deploy`].
//!
//! At an equilibrium the envelope result (`docs/model.md`, "Cable net") gives the exact slope
//! `dE_c/dphi = sum_b f_b . dr_b/dphi`, `f_b = dE_c/dr_b` the resultant of the tensions
//! on boundary node `b`: the free nodes contribute nothing since their residual is zero.
//!
//! ## Reference
//! `docs/model.md`, "Cable net"; `docs/net-solver.md`; J. Nocedal, S. Wright, *Numerical
//! Optimization*, Sect. 3.1 (Wolfe conditions), 3.4 (modified Newton) and 3.5
//! (line search by bracketing); X. Chen, L. Qi, D. Sun, "Global and superlinear convergence
//! of the smoothing Newton method", Math. Comp. 67 (1998) 519-540 (the smoothing and its
//! parameter tied to the residual).

use faer::Par;
use nalgebra::{Matrix3, Vector3};

use super::file::{Element, Net, NodeIndex};
use super::observe::{CurveEvent, CurveObserver, report};
use crate::truss::Truss;

mod interior;
mod linear;
mod newton;
mod system;

use interior::InteriorPoint;
use newton::Newton;
use system::NetSystem;

/// Options of the equilibrium solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    /// Convergence when the largest free-node force residual is at most this times
    /// `max(t_max, tension_scale)` [-], `t_max` the largest tension of the state. Default
    /// 5e-11; range (0, 1e-3].
    pub residual_tolerance: f64,
    /// Tension scale of the net [N], > 0: the residual of a nearly slack state is measured
    /// against it. Default 1 N; the continuation sets it to the largest design tension.
    pub tension_scale: f64,
    /// Newton iterations per angle before giving up. Default 100; >= 1.
    pub max_iterations: usize,
    /// Newton iterations after which a partly slack state goes to the interior-point
    /// iteration (unless Newton is converging on modified-Newton steps). Default 10; 0
    /// starts there, `usize::MAX` never goes.
    pub interior_after: usize,
    /// The same, in place of `interior_after` when it is smaller, for a solve that follows
    /// one that went to the interior-point iteration (the solver's previous `solve` call,
    /// whatever its angle and outcome): the states of the collapse come in a run, and
    /// Newton's iterations there are mostly spent. Default 1.
    pub interior_after_repeat: usize,
    /// Nets with at least this many free nodes have their linear systems split in two
    /// domains, factorised and solved on two threads (see [`linear`]); others are
    /// factorised whole on one. Default 2000; `usize::MAX` never splits.
    pub split_min_free: usize,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            residual_tolerance: 5e-11,
            tension_scale: 1.0,
            max_iterations: 100,
            interior_after: INTERIOR_AFTER,
            interior_after_repeat: INTERIOR_AFTER_REPEAT,
            split_min_free: SPLIT_MIN_FREE,
        }
    }
}

/// Why a solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error(
        "no equilibrium after {iterations} Newton iterations at phi = {phi} rad (residual {residual} N)"
    )]
    NoConvergence {
        phi: f64,
        iterations: usize,
        residual: f64,
    },
    #[error("non-finite state at phi = {phi} rad")]
    NonFinite { phi: f64 },
    #[error("sparse factorisation failed: {0}")]
    Factorisation(String),
    /// The observer's termination check ([`CurveObserver::check`]) said stop.
    #[error("interrupted at phi = {phi} rad")]
    Interrupted { phi: f64 },
}

/// The result of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equilibrium {
    /// Deployment angle [rad].
    pub phi: f64,
    /// `E_c` at the equilibrium [J]; exactly 0 when every element is slack.
    pub energy: f64,
    /// `dE_c/dphi` by the envelope result [J/rad]; exactly 0 when every element is slack.
    pub derivative: f64,
    /// Largest free-node force residual [N].
    pub max_residual: f64,
    /// Largest element tension [N] and the element's index.
    pub max_tension: f64,
    pub max_tension_element: usize,
    /// Slack elements: tension at most [`SLACK_FRACTION`] of the tension scale.
    pub slack: usize,
    /// Newton iterations (a modified-Newton step reuses the last factorisation; fresh ones
    /// and their retries are counted in [`EquilibriumSolver::factorisations`]).
    pub iterations: usize,
    /// Of these, interior-point iterations ([`interior`]; one factorisation each).
    pub interior_iterations: usize,
}

/// Sparse Newton solver for one net on one truss; reuse it across angles (the pattern is
/// analysed once, and each solve may start from the last factorisation).
///
/// ```
/// use meshdeploy_model::net::{
///     EquilibriumSolver, GenerateSpec, NoObserver, RestLengths, SolverOptions,
///     generate_form_found,
/// };
/// use meshdeploy_model::truss::{Truss, TrussParams};
///
/// // The paper's 18-bay net (163 elements), form-found at the design angle.
/// let truss = Truss::new(TrussParams::paper_18_bay())?;
/// let (file, _) = generate_form_found(&truss, &GenerateSpec::paper(18))?;
/// let net = file.compile(18, RestLengths::Required)?;
/// let mut solver = EquilibriumSolver::new(&net, &truss, SolverOptions::default())?;
/// let mut x: Vec<f64> = net.free_positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
///
/// let phi = 85f64.to_radians();
/// let state = solver.solve(phi, &mut x, &mut NoObserver)?;
/// // In equilibrium to the tolerance, measured independently at the returned positions.
/// let tolerance = 5e-11 * state.max_tension.max(1.0);
/// assert!(solver.max_residual(&x, phi) <= tolerance);
/// // The envelope slope against a central difference of solved energies.
/// let h = 1e-5;
/// let mut energy = |p: f64| solver.solve(p, &mut x.clone(), &mut NoObserver).map(|s| s.energy);
/// let difference = (energy(phi + h)? - energy(phi - h)?) / (2.0 * h);
/// assert!((difference - state.derivative).abs() <= 1e-5 * state.derivative.abs());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct EquilibriumSolver {
    system: NetSystem,
    /// The last solve went to the interior-point iteration (for
    /// [`SolverOptions::interior_after_repeat`]).
    last_interior: bool,
    options: SolverOptions,
    /// The element groups' names, in the order of their first element.
    group_names: Vec<String>,
    /// Each element's group: an index into `group_names`.
    group_of: Vec<usize>,
}

/// One element group's state at an angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupState {
    /// Largest element tension of the group [N] (0 when it is all slack).
    pub max_tension: f64,
    /// Taut elements: tension above [`SLACK_FRACTION`] of the tension scale, the
    /// complement of [`Equilibrium::slack`].
    pub taut: usize,
}

/// An element counts as slack when its tension is at most this fraction of the net's
/// tension scale [-]: rounding-level tensions of a net that has gone slack.
pub const SLACK_FRACTION: f64 = 1e-10;

/// The smoothing parameter `d` of an iteration is this times the exact residual over the
/// largest stiffness [m]: the kinks are rounded over about a tenth of the strain error the
/// residual stands for.
const SMOOTHING: f64 = 0.1;

/// faer's factorisations and solves run on one thread each. faer parallelises only inside
/// the dense blocks of the supernodal factor, and on a 2-core machine its thread pool is
/// slower than one thread at every net size (283 against 374 ms per numeric factorisation
/// of the 99,361-element net); the second core is used by splitting a large net's systems
/// in two domains, one per thread ([`linear`]).
const PAR: Par = Par::Seq;

/// The Levenberg shift is this times the smoothed residual over the mean rest length
/// [N/m] (at most `1e-3 k_max`): small against the geometric stiffness `t/L` of a taut
/// net, so the steps and the reused factorisations stay close to Newton's. Range (0, 1];
/// 1 takes about 30 % more factorisations on the benchmark nets, and 0.01 none fewer.
const LEVENBERG: f64 = 0.1;

/// The default of [`SolverOptions::interior_after`]: a partly slack state that Newton has
/// not solved in this many iterations goes to the interior-point iteration of [`interior`]
/// (then Newton polishes, if need be), unless Newton's last step was a modified-Newton step
/// that divided the residual by 4: it is then converging on its slack set, and goes on.
/// Newton is cheaper on the taut and mildly slack states and gives the interior-point
/// iteration a better start; values from 6 to 12 change the factorisations of the
/// benchmark nets' curves by less than 10 %.
const INTERIOR_AFTER: usize = 10;

/// The default of [`SolverOptions::interior_after_repeat`]: after a solve that went to the
/// interior-point iteration, the next goes there after one Newton iteration. The partly
/// slack states of the collapse come in a run, and there the Newton iterations before the
/// handover are mostly spent: one iteration gives the interior point a start better than
/// the predictor's, at a tenth of the cost of ten. The curves of the benchmark nets take
/// as few or fewer factorisations with 1 than with 0, 2 or 3 on eight of nine nets.
const INTERIOR_AFTER_REPEAT: usize = 1;

/// The default of [`SolverOptions::split_min_free`].
const SPLIT_MIN_FREE: usize = 2000;

/// Interior-point iterations per solve at most.
const INTERIOR_MAX: usize = 60;

/// Newton polishes what the interior-point iteration leaves within this factor of the
/// tolerance [-]; a solve it leaves farther off fails at once, since a Newton polish from
/// far off runs to its iteration limit for a step the continuation then retries shorter.
const POLISH_WITHIN: f64 = 1e3;

/// Upper-triangle index pairs `(r, c)`, `r <= c`, of a 3x3 diagonal block.
const UPPER: [(usize, usize); 6] = [(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2)];

impl std::fmt::Debug for EquilibriumSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EquilibriumSolver")
            .field("system", &self.system)
            .field("options", &self.options)
            .finish()
    }
}

impl EquilibriumSolver {
    /// Analyses the net's sparsity pattern on the given truss. Elements with a NaN rest
    /// length (before form finding) are allowed here; solving needs rest lengths.
    pub fn new(net: &Net, truss: &Truss, options: SolverOptions) -> Result<Self, SolveError> {
        let system = NetSystem::new(net, truss, options.split_min_free, options.tension_scale)?;
        let mut group_names: Vec<String> = Vec::new();
        let group_of = net
            .groups
            .iter()
            .map(|g| match group_names.iter().position(|n| n == g) {
                Some(i) => i,
                None => {
                    group_names.push(g.clone());
                    group_names.len() - 1
                }
            })
            .collect();
        Ok(Self {
            system,
            last_interior: false,
            options,
            group_names,
            group_of,
        })
    }

    /// The element groups' names, in the order of their first element.
    pub fn group_names(&self) -> &[String] {
        &self.group_names
    }
    /// Per group (in [`Self::group_names`] order) at `(x, phi)`: its largest tension and
    /// its taut elements, counted as [`Equilibrium::slack`] counts the slack ones.
    pub fn group_states(&self, x: &[f64], phi: f64) -> Vec<GroupState> {
        let slack_below = SLACK_FRACTION * self.system.tension_scale;
        let mut out = vec![
            GroupState {
                max_tension: 0.0,
                taut: 0,
            };
            self.group_names.len()
        ];
        for (t, &g) in self.tensions(x, phi).iter().zip(&self.group_of) {
            let s = &mut out[g];
            s.max_tension = s.max_tension.max(*t);
            s.taut += usize::from(*t > slack_below);
        }
        out
    }

    /// Number of free nodes.
    pub fn free_count(&self) -> usize {
        self.system.free_count()
    }
    /// The options in force.
    pub fn options(&self) -> &SolverOptions {
        &self.options
    }
    /// Sets the tension scale of the residual test [N] (ignored unless finite and > 0).
    pub fn set_tension_scale(&mut self, scale: f64) {
        if scale.is_finite() && scale > 0.0 {
            self.options.tension_scale = scale;
            self.system.tension_scale = scale;
        }
    }
    /// Number of elements.
    pub fn element_count(&self) -> usize {
        self.system.element_count()
    }
    /// Sparse factorisations done so far (Newton steps and retries, form finding).
    pub fn factorisations(&self) -> usize {
        self.system.factorisations()
    }
    /// Stored entries of `H` (one triangle) and of its Cholesky factor(s).
    pub fn sparsity(&self) -> (usize, usize) {
        self.system.sparsity()
    }
    /// Floating-point operations of one numeric factorisation (the sum of squared column
    /// counts, and a third of the cube of a split's dense separator; NaN for a simplicial
    /// factor).
    pub fn factor_flops(&self) -> f64 {
        self.system.factor_flops()
    }
    /// Dofs of the separator between the two domains of a split solver (0 when whole).
    pub fn separator_dofs(&self) -> usize {
        self.system.separator_dofs()
    }
    /// The elements in index form.
    pub fn elements(&self) -> &[Element] {
        self.system.elements()
    }
    /// Replaces the rest lengths (same element order as the net).
    pub fn set_rest_lengths(&mut self, rest: &[f64]) {
        self.system.set_rest_lengths(rest);
    }
    /// Boundary node positions at `phi` [m].
    pub fn boundary_positions(&self, phi: f64) -> Vec<Vector3<f64>> {
        self.system.boundary_positions(phi)
    }
    /// Boundary node velocities `dr/dphi` at `phi` [m/rad].
    pub fn boundary_velocities(&self, phi: f64) -> Vec<Vector3<f64>> {
        self.system.boundary_velocities(phi)
    }
    /// Assembles a matrix from per-element blocks given by `block(e)` (for form finding),
    /// plus `shift` on the diagonal, and factorises it.
    pub(crate) fn factor_custom(
        &mut self,
        block: impl Fn(usize) -> Option<Matrix3<f64>>,
        shift: f64,
    ) -> Result<(), SolveError> {
        self.system.factor_blocks(block, shift)
    }
    /// Solves with the last factorisation in place.
    pub(crate) fn solve_in_place(&mut self, rhs: &mut [f64]) {
        self.system.solve_in_place(rhs);
    }
    /// Whether a factorisation is available for [`Self::tangent`].
    pub fn has_factor(&self) -> bool {
        self.system.has_factor()
    }
    /// Tangent `dx/dphi` at `(x, phi)` from the last factorisation: the solution of
    /// `H dx = sum_e K_e dr_b/dphi` over elements with a free and a boundary end.
    pub fn tangent(&mut self, x: &[f64], phi: f64) -> Option<Vec<f64>> {
        self.system.tangent(x, phi)
    }
    /// [`Self::tangent`] refined against the exact stiffness at `(x, phi)` by up to
    /// `refinements` steps of iterative refinement (see [`NetSystem::tangent_refined`]).
    pub fn tangent_refined(&mut self, x: &[f64], phi: f64, refinements: usize) -> Option<Vec<f64>> {
        self.system.tangent_refined(x, phi, refinements)
    }
    /// The state at `(x, phi)` as it is (no solve): energy, envelope slope, residual,
    /// tensions. For an `x` that is not an equilibrium the slope is not exact.
    pub fn state(&self, x: &[f64], phi: f64, iterations: usize) -> Equilibrium {
        self.system.state(x, phi, iterations)
    }
    /// `E_c` at `(x, phi)` without solving [J].
    pub fn energy(&self, x: &[f64], phi: f64) -> f64 {
        self.system.energy(x, phi)
    }
    /// Element tensions at `(x, phi)` [N], element order.
    pub fn tensions(&self, x: &[f64], phi: f64) -> Vec<f64> {
        self.system.tensions(x, phi)
    }
    /// Largest free-node force residual at `(x, phi)` [N].
    pub fn max_residual(&self, x: &[f64], phi: f64) -> f64 {
        self.system.max_residual(x, phi)
    }
    /// `dE_c/dphi = sum_b f_b . dr_b/dphi` at `(x, phi)` (exact at an equilibrium) [J/rad].
    pub fn envelope_derivative(&self, x: &[f64], phi: f64) -> f64 {
        self.system.envelope_derivative(x, phi)
    }
    /// `d^2E_c/dphi^2` along the equilibrium path through `(x, phi)`, given its tangent
    /// `dx = dx/dphi` ([`Self::tangent_refined`]) [J/rad^2] (see
    /// [`NetSystem::envelope_second_derivative`]).
    pub fn envelope_second_derivative(&self, x: &[f64], phi: f64, dx: &[f64]) -> f64 {
        self.system.envelope_second_derivative(x, phi, dx)
    }

    /// The residual a solve must reach [N]: [`SolverOptions::residual_tolerance`] times the
    /// largest tension at the point, or the tension scale when that is larger.
    fn tolerance(&self, max_tension: f64) -> f64 {
        self.options.residual_tolerance * max_tension.max(self.options.tension_scale)
    }

    /// Solves for the equilibrium at `phi`, starting from and overwriting `x` (free
    /// coordinates, `3 * free_count()` values, node-major).
    ///
    /// Each iteration is a smoothing Newton step ([`newton`]); a partly slack state that
    /// Newton has not solved in [`SolverOptions::interior_after`] iterations goes to the
    /// interior-point iteration once. `observer` is checked before every iteration (Newton
    /// and interior-point): when it says stop, the solve ends with
    /// [`SolveError::Interrupted`], `x` at the last iterate; it sees the interior-point run
    /// as a [`CurveEvent::InteriorRun`].
    pub fn solve(
        &mut self,
        phi: f64,
        x: &mut [f64],
        observer: &mut dyn CurveObserver,
    ) -> Result<Equilibrium, SolveError> {
        let boundary = self.system.boundary_positions(phi);
        let mut newton = Newton::new(&self.system, x, &boundary);
        let mut interior_done = false;
        let mut interior_iterations = 0;
        // Newton iterations before the interior-point iteration: fewer when the last solve
        // went there; this solve's own flag is raised if and when it does.
        let interior_after = if self.last_interior {
            self.options
                .interior_after
                .min(self.options.interior_after_repeat)
        } else {
            self.options.interior_after
        };
        self.last_interior = false;
        let no_convergence = |newton: &Newton| SolveError::NoConvergence {
            phi,
            iterations: newton.iterations,
            residual: newton.residual,
        };
        loop {
            if observer.check().is_break() {
                return Err(SolveError::Interrupted { phi });
            }
            if !(newton.eval.energy.is_finite() && newton.residual.is_finite()) {
                return Err(SolveError::NonFinite { phi });
            }
            if newton.residual <= self.tolerance(newton.eval.max_tension) {
                break;
            }
            if newton.iterations >= self.options.max_iterations {
                return Err(no_convergence(&newton));
            }
            if !interior_done
                && newton.iterations >= interior_after
                && newton.eval.slack > 0
                && !newton.converging
            {
                interior_done = true;
                interior_iterations =
                    self.interior_run(phi, x, &boundary, &mut newton, observer)?;
                continue;
            }
            if !newton.step(&mut self.system, x, &boundary) {
                return Err(no_convergence(&newton));
            }
        }
        Ok(self.equilibrium(phi, x, &newton, interior_iterations))
    }

    /// Hands the state at `x` to the interior-point iteration, then back to `newton`
    /// (which polishes it if need be): the interior-point iterations done. A run that
    /// leaves the state farther than [`POLISH_WITHIN`] times the tolerance fails the solve
    /// (the continuation retries with a shorter step).
    fn interior_run(
        &mut self,
        phi: f64,
        x: &mut [f64],
        boundary: &[Vector3<f64>],
        newton: &mut Newton,
        observer: &mut dyn CurveObserver,
    ) -> Result<usize, SolveError> {
        // Set before the run, so that a run that fails still counts.
        self.last_interior = true;
        let newton_iterations = newton.iterations;
        let interior_iterations = InteriorPoint::new(
            &mut self.system,
            self.options.residual_tolerance,
        )
        .run(phi, x, boundary, INTERIOR_MAX, observer)?;
        newton.iterations += interior_iterations;
        newton.restart_at(&self.system, x, boundary);
        let tolerance = self.tolerance(newton.eval.max_tension);
        let event = CurveEvent::InteriorRun {
            phi,
            newton_iterations,
            interior_iterations,
            residual: newton.residual,
            tolerance,
            slack: newton.eval.slack,
        };
        if report(observer, &event).is_break() {
            return Err(SolveError::Interrupted { phi });
        }
        if newton.residual > POLISH_WITHIN * tolerance {
            return Err(SolveError::NoConvergence {
                phi,
                iterations: newton.iterations,
                residual: newton.residual,
            });
        }
        Ok(interior_iterations)
    }

    /// The converged state at `x`. A fully slack net (every tension at most
    /// [`SLACK_FRACTION`] of the scale, rounding within the residual tolerance) has
    /// `E_c = 0` and a zero slope.
    fn equilibrium(
        &self,
        phi: f64,
        x: &[f64],
        newton: &Newton,
        interior_iterations: usize,
    ) -> Equilibrium {
        let eval = newton.eval;
        let fully_slack = eval.slack == self.system.element_count();
        Equilibrium {
            phi,
            energy: if fully_slack { 0.0 } else { eval.energy },
            derivative: if fully_slack {
                0.0
            } else {
                self.system.envelope_derivative(x, phi)
            },
            max_residual: newton.residual,
            max_tension: eval.max_tension,
            max_tension_element: eval.max_tension_element,
            slack: eval.slack,
            iterations: newton.iterations,
            interior_iterations,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The split and the whole factorisation solve the same Newton system of a real net:
    /// the 3,433-element net of the paper's family with its design positions carried to
    /// 80 deg (taut, stretched and slack elements; k = 15 N/mm beside geometric stiffnesses
    /// `t/L` of a few N/m), exact law, a Levenberg shift of 1e-8 k. (When measured, the
    /// two directions were 1e-14 of their largest component apart.)
    #[test]
    fn the_split_and_the_whole_factorisation_solve_the_same_newton_system() {
        use crate::net::{GenerateSpec, RestLengths, generate_form_found};
        use crate::truss::TrussParams;
        let rings = 12;
        let bays = 6 * (rings + 1);
        let mut p = TrussParams::paper_18_bay();
        p.bays = bays;
        p.longeron_length = 4.8 * (std::f64::consts::PI / bays as f64).sin();
        let truss = Truss::new(p).unwrap();
        let mut spec = GenerateSpec::paper(bays);
        spec.rings = rings;
        let (file, _) = generate_form_found(&truss, &spec).unwrap();
        let net = file.compile(bays, RestLengths::Required).unwrap();
        let x: Vec<f64> = net
            .free_positions
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect();
        let phi = 80f64.to_radians();
        let mut directions = Vec::new();
        for split_min_free in [usize::MAX, 0] {
            let options = SolverOptions {
                split_min_free,
                ..SolverOptions::default()
            };
            let mut solver = EquilibriumSolver::new(&net, &truss, options).unwrap();
            assert_eq!(solver.separator_dofs() > 0, split_min_free == 0);
            let system = &mut solver.system;
            let boundary = system.boundary_positions(phi);
            let mut g = vec![0.0; x.len()];
            let eval = system.evaluate(&x, &boundary, Some(&mut g), 0.0);
            assert!(
                eval.slack > 0 && eval.slack < system.element_count(),
                "{}",
                eval.slack
            );
            let k_max = system.k_max;
            system.assemble(&x, &boundary, 1e-8 * k_max, 0.0);
            system.factor().unwrap();
            let mut p = vec![0.0; x.len()];
            system.newton_direction(&g, &mut p);
            directions.push(p);
        }
        let scale = directions[0].iter().map(|v| v.abs()).fold(0.0, f64::max);
        let diff = directions[0]
            .iter()
            .zip(&directions[1])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(scale > 0.0);
        assert!(
            diff <= 1e-11 * scale,
            "directions differ by {diff:e} of {scale:e} m"
        );
    }
}
