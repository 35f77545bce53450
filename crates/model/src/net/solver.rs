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
//! The linear system is `(H_d + mu I) p = -g_d`, `mu = 1e-10 k_max + min(0.1 |g|_inf /
//! l_mean, 1e-3 k_max)`, so the shifted matrix is positive definite even when elements are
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
//! The sparsity pattern of `H` (3x3 blocks for
//! each pair of free nodes joined by an element) is analysed once with faer's symbolic
//! Cholesky; each Newton step refactors numerically into the same buffers.
//! On nets of [`SolverOptions::split_min_free`] free nodes and more the matrix is split in
//! two domains joined by a separator, each domain's interior ordered by nested dissection,
//! factorised and solved on two threads ([`linear`]); smaller ones are ordered by AMD and
//! factorised whole on one (see [`PAR`]). The last
//! factorisation also gives the tangent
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

use super::file::{Element, Ix, Net};
use crate::truss::{NodeForm, Truss};

mod interior;
mod linear;

use linear::Factor;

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
    /// The caller's stop check (see [`EquilibriumSolver::solve_until`]) said stop.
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

/// Energy, gradient and tension statistics at a state.
#[derive(Debug, Clone, Copy)]
struct Eval {
    energy: f64,
    max_tension: f64,
    max_tension_element: usize,
    slack: usize,
}

/// Sparse Newton solver for one net on one truss; reuse it across angles.
pub struct EquilibriumSolver {
    nf: usize,
    elements: Vec<Element>,
    boundary: Vec<NodeForm>,
    /// Value slots of each element's blocks, `slot_start[e]..slot_start[e+1]`.
    slots: Vec<u32>,
    slot_start: Vec<u32>,
    /// Value slot of each diagonal entry.
    diag_slots: Vec<u32>,
    values: Vec<f64>,
    system: Factor,
    have_factor: bool,
    factorisations: usize,
    /// The last solve went to the interior-point iteration (for
    /// [`SolverOptions::interior_after_repeat`]).
    last_interior: bool,
    k_max: f64,
    l_mean: f64,
    options: SolverOptions,
}

/// An element counts as slack when its tension is at most this fraction of the net's
/// tension scale (rounding-level tensions of a net that has gone slack).
pub const SLACK_FRACTION: f64 = 1e-10;

/// The smoothing parameter `d` of an iteration is this times the exact residual over the
/// largest stiffness [m]: the kinks are rounded over about a tenth of the strain error the
/// residual stands for.
const SMOOTHING: f64 = 0.1;

/// faer's factorisations and solves run on one thread each. faer parallelises only inside
/// the dense blocks of the supernodal factor, and on this project's 2-core machine its
/// rayon pool was slower at every size tried: 374 ms against 283 ms per numeric
/// factorisation of the 99,361-element net (1.9e7 factor entries), 88 against 64 ms at
/// 34,933 elements (idle machine, buffers reused). The second core is used by splitting a
/// large net's systems in two domains, one per thread ([`linear`]).
const PAR: Par = Par::Seq;

/// Beyond `|s| > SMOOTH_CUTOFF d` the exact law stands for the smoothed one.
const SMOOTH_CUTOFF: f64 = 1e3;

/// The Levenberg shift is this times the smoothed residual over the mean rest length
/// [N/m] (at most `1e-3 k_max`): small against the geometric stiffness `t/L` of a taut
/// net, so the steps and the reused factorisations stay close to Newton's. (1 gave 381
/// factorisations on the 3,433-element benchmark net, 0.1 gave 296; 0.01 no better.)
const LEVENBERG: f64 = 0.1;

/// The default of [`SolverOptions::interior_after`]: a partly slack state that Newton has not
/// solved in this many iterations goes to the interior-point iteration of [`interior`]
/// (then Newton polishes, if need be), unless Newton's last step was a modified-Newton
/// step that divided the residual by 4: it is then converging on its slack set, and goes
/// on. (Switching such solves cost the 34,933-element curve two interior-point
/// factorisations at each of its partly slack angles with a settled slack set.) Newton is
/// cheaper on the taut and mildly slack states and gives the interior-point iteration a
/// better start; from 6 to 12 the count of factorisations on the benchmark nets changed
/// by less than 10 %.
const INTERIOR_AFTER: usize = 10;

/// The default of [`SolverOptions::interior_after_repeat`]. In the collapse each solve
/// spent about 10 fresh factorisations on Newton iterations that did not converge before
/// its interior-point run (about 76 of the 99,361-element curve's 221). After a solve that
/// went there, 3 Newton iterations took the curves of the 3,433 / 9,967 / 34,933 / 99,361
/// element nets from 79 / 86 / 188 / 221 factorisations to 73 / 80 / 173 / 199; 5 gave
/// 75 / 82 / 181 (the paper's net and the 967-element one never get there: 44 and 57).
/// Going there at once was worse then (209 at 34,933 elements): from the predictor the
/// interior-point iteration needed 10-27 iterations, from a few Newton steps 6-20.
/// Session 12 measured again, with the rising step cap, the correctors and the carried
/// predictors in: 3 / 2 / 1 / 0 Newton iterations took the nets of 163 / 967 / 3,433 /
/// 9,967 / 34,933 / 99,361 elements to 36 / 47 / 61 / 62 / 150 / 159, 36 / 47 / 61 / 60 /
/// 148 / 155, 36 / 51 / 61 / 60 / 139 / 151 and 36 / 50 / 59 / 61 / 138 / 151
/// factorisations; on the nets of 5,917 / 19,903 / 54,163 elements 3 gave 74 / 196 / 155
/// and 1 gave 70 / 168 / 141. One is in: as good or better on eight of the nine nets, and
/// the large nets are where the cost is (the 967-element net's last nearly slack states,
/// which Newton solves in 3-5 iterations, then take 1 + 6).
const INTERIOR_AFTER_REPEAT: usize = 1;

/// The default of [`SolverOptions::split_min_free`].
const SPLIT_MIN_FREE: usize = 2000;

/// Interior-point iterations per solve at most.
const INTERIOR_MAX: usize = 60;

/// Newton polishes what the interior-point iteration leaves within this factor of the
/// tolerance; a solve it leaves farther off fails at once. (A Newton polish from 5e6 times
/// the tolerance ran to its iteration limit on the 99,361-element net: 30 factorisations
/// for a step the continuation then retried shorter anyway.)
const POLISH_WITHIN: f64 = 1e3;

/// The relative residual at which [`EquilibriumSolver::tangent_refined`] stops refining.
const TANGENT_TOLERANCE: f64 = 1e-6;

/// Upper-triangle index pairs `(r, c)`, `r <= c`, of a 3x3 diagonal block.
const UPPER: [(usize, usize); 6] = [(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2)];

impl std::fmt::Debug for EquilibriumSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EquilibriumSolver")
            .field("free_nodes", &self.nf)
            .field("elements", &self.elements.len())
            .field("nnz", &self.values.len())
            .field("factor_nnz", &self.system.sparsity().1)
            .field("system", &self.system)
            .finish()
    }
}

impl EquilibriumSolver {
    /// Analyses the net's sparsity pattern on the given truss. Elements with a NaN rest
    /// length (before form finding) are allowed here; solving needs rest lengths.
    pub fn new(net: &Net, truss: &Truss, options: SolverOptions) -> Result<Self, SolveError> {
        let nf = net.free_count();
        let (factor, layout) = Factor::new(
            nf,
            &net.free_positions,
            &net.elements,
            options.split_min_free,
        )?;
        let boundary = net.boundary.iter().map(|&b| truss.node_form(b)).collect();
        let k_max = net.elements.iter().map(|e| e.stiffness).fold(0.0, f64::max);
        let finite_l: Vec<f64> = net
            .elements
            .iter()
            .map(|e| e.rest_length)
            .filter(|l| l.is_finite())
            .collect();
        let l_mean = if finite_l.is_empty() {
            1.0
        } else {
            finite_l.iter().sum::<f64>() / finite_l.len() as f64
        };
        Ok(Self {
            nf,
            elements: net.elements.clone(),
            boundary,
            slots: layout.slots,
            slot_start: layout.slot_start,
            diag_slots: layout.diag_slots,
            values: vec![0.0; layout.nnz],
            system: factor,
            have_factor: false,
            factorisations: 0,
            last_interior: false,
            k_max,
            l_mean,
            options,
        })
    }

    /// Number of free nodes.
    pub fn free_count(&self) -> usize {
        self.nf
    }
    /// The options in force.
    pub fn options(&self) -> &SolverOptions {
        &self.options
    }
    /// Sets the tension scale of the residual test [N] (ignored unless finite and > 0).
    pub fn set_tension_scale(&mut self, scale: f64) {
        if scale.is_finite() && scale > 0.0 {
            self.options.tension_scale = scale;
        }
    }
    /// Number of elements.
    pub fn element_count(&self) -> usize {
        self.elements.len()
    }
    /// Sparse factorisations done so far (Newton steps and retries, form finding).
    pub fn factorisations(&self) -> usize {
        self.factorisations
    }
    /// Stored entries of `H` (one triangle) and of its Cholesky factor(s).
    pub fn sparsity(&self) -> (usize, usize) {
        self.system.sparsity()
    }
    /// Floating-point operations of one numeric factorisation (the sum of squared column
    /// counts, and a third of the cube of a split's dense separator; NaN for a simplicial
    /// factor).
    pub fn factor_flops(&self) -> f64 {
        self.system.flops()
    }
    /// Dofs of the separator between the two domains of a split solver (0 when whole).
    pub fn separator_dofs(&self) -> usize {
        self.system.separator_dofs()
    }
    /// The elements in index form.
    pub fn elements(&self) -> &[Element] {
        &self.elements
    }
    /// Replaces the rest lengths (same element order as the net).
    pub fn set_rest_lengths(&mut self, rest: &[f64]) {
        for (e, &l) in self.elements.iter_mut().zip(rest) {
            e.rest_length = l;
        }
        let n = rest.len().max(1) as f64;
        self.l_mean = rest.iter().sum::<f64>() / n;
    }

    /// Boundary node positions at `phi` [m].
    pub fn boundary_positions(&self, phi: f64) -> Vec<Vector3<f64>> {
        self.boundary.iter().map(|f| f.position(phi)).collect()
    }
    /// Boundary node velocities `dr/dphi` at `phi` [m/rad].
    pub fn boundary_velocities(&self, phi: f64) -> Vec<Vector3<f64>> {
        self.boundary.iter().map(|f| f.velocity(phi)).collect()
    }

    #[inline]
    fn pos(x: &[f64], bpos: &[Vector3<f64>], ix: Ix) -> Vector3<f64> {
        match ix {
            Ix::Free(i) => Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]),
            Ix::Boundary(b) => bpos[b],
        }
    }

    /// Chord `C = r_b - r_a`, its length and the tension of element `e`.
    #[inline]
    fn chord(&self, x: &[f64], bpos: &[Vector3<f64>], e: &Element) -> (Vector3<f64>, f64, f64) {
        let d = Self::pos(x, bpos, e.b) - Self::pos(x, bpos, e.a);
        let len = d.norm();
        let t = e.stiffness * (len - e.rest_length).max(0.0);
        (d, len, t)
    }

    /// Energy and, if asked, the gradient with respect to the free coordinates, of the
    /// exact law (`delta = 0`) or of the smoothed one. The tension statistics are always
    /// those of the exact law.
    fn evaluate(
        &self,
        x: &[f64],
        bpos: &[Vector3<f64>],
        grad: Option<&mut [f64]>,
        delta: f64,
    ) -> Eval {
        let mut out = Eval {
            energy: 0.0,
            max_tension: 0.0,
            max_tension_element: 0,
            slack: 0,
        };
        let mut grad = grad;
        if let Some(g) = grad.as_deref_mut() {
            g.fill(0.0);
        }
        let slack_below = SLACK_FRACTION * self.options.tension_scale;
        for (k, e) in self.elements.iter().enumerate() {
            let (d, len, t) = self.chord(x, bpos, e);
            if t <= slack_below {
                out.slack += 1;
            }
            if t > out.max_tension {
                out.max_tension = t;
                out.max_tension_element = k;
            }
            let (t, energy) = match smooth_law(len - e.rest_length, e.stiffness, delta) {
                Some((ts, psi, _)) => (ts, psi),
                None if delta == 0.0 => (t, 0.5 * t * t / e.stiffness),
                None => (
                    t,
                    0.5 * t * t / e.stiffness + smooth_offset(e.stiffness, delta, t > 0.0),
                ),
            };
            out.energy += energy;
            if t <= 0.0 {
                continue;
            }
            if let Some(g) = grad.as_deref_mut() {
                let f = d * (t / len);
                if let Ix::Free(a) = e.a {
                    g[3 * a] -= f.x;
                    g[3 * a + 1] -= f.y;
                    g[3 * a + 2] -= f.z;
                }
                if let Ix::Free(b) = e.b {
                    g[3 * b] += f.x;
                    g[3 * b + 1] += f.y;
                    g[3 * b + 2] += f.z;
                }
            }
        }
        out
    }

    /// Largest per-node force residual `max_i |g_i|` [N]; NaN when any component is NaN
    /// (`f64::max` would drop it, and the callers' finiteness checks would pass a NaN
    /// state).
    fn residual(grad: &[f64]) -> f64 {
        grad.chunks_exact(3)
            .map(|g| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt())
            .fold(0.0, |m: f64, r| {
                if m.is_nan() || r.is_nan() {
                    f64::NAN
                } else {
                    m.max(r)
                }
            })
    }

    /// Element stiffness block `K_e = k_a u u^T + (t/L)(I - u u^T)`, `k_a = dt/dL`.
    #[inline]
    fn block(d: &Vector3<f64>, len: f64, t: f64, k: f64) -> Matrix3<f64> {
        let u = d / len;
        let uu = u * u.transpose();
        uu * (k - t / len) + Matrix3::identity() * (t / len)
    }

    /// Adds `sign * m` to the blocks of element `e` (diagonal blocks `+m`, coupling `-m`).
    #[inline]
    fn scatter(&mut self, e: usize, m: &Matrix3<f64>) {
        let s0 = self.slot_start[e] as usize;
        let s1 = self.slot_start[e + 1] as usize;
        let el = self.elements[e];
        let mut s = s0;
        for end in [el.a, el.b] {
            if let Ix::Free(_) = end {
                for (r, c) in UPPER {
                    self.values[self.slots[s] as usize] += m[(r, c)];
                    s += 1;
                }
            }
        }
        if s < s1 {
            // Coupling block between the two free ends: -m (symmetric, so the orientation
            // of the pair does not matter).
            for r in 0..3 {
                for c in 0..3 {
                    self.values[self.slots[s] as usize] -= m[(r, c)];
                    s += 1;
                }
            }
        }
    }

    /// Assembles `H_d + mu I` at `x` (one triangle), `H_d` the Hessian of the energy with
    /// the law of smoothing `delta` [m].
    fn assemble(&mut self, x: &[f64], bpos: &[Vector3<f64>], mu: f64, delta: f64) {
        self.values.fill(0.0);
        for e in 0..self.elements.len() {
            let el = self.elements[e];
            if matches!((el.a, el.b), (Ix::Boundary(_), Ix::Boundary(_))) {
                continue;
            }
            let (d, len, t) = self.chord(x, bpos, &el);
            let (t, axial) = match smooth_law(len - el.rest_length, el.stiffness, delta) {
                Some((ts, _, dt)) => (ts, dt),
                None if t > 0.0 => (t, el.stiffness),
                None => continue,
            };
            if axial <= 1e-14 * el.stiffness && t <= 1e-14 * el.stiffness * len {
                continue;
            }
            let m = Self::block(&d, len, t, axial);
            self.scatter(e, &m);
        }
        for &s in &self.diag_slots {
            self.values[s as usize] += mu;
        }
    }

    /// Assembles a matrix from per-element blocks given by `block(e)` (for form finding),
    /// plus `shift` on the diagonal, and factorises it.
    pub(crate) fn factor_custom(
        &mut self,
        block: impl Fn(usize) -> Option<Matrix3<f64>>,
        shift: f64,
    ) -> Result<(), SolveError> {
        self.values.fill(0.0);
        for e in 0..self.elements.len() {
            if let Some(m) = block(e) {
                self.scatter(e, &m);
            }
        }
        for &s in &self.diag_slots {
            self.values[s as usize] += shift;
        }
        self.factor()
    }

    /// Numeric factorisation of the assembled values.
    fn factor(&mut self) -> Result<(), SolveError> {
        self.factorisations += 1;
        self.have_factor = false;
        self.system.factor(&mut self.values)?;
        self.have_factor = true;
        Ok(())
    }

    /// Solves with the last factorisation in place.
    pub(crate) fn solve_in_place(&mut self, rhs: &mut [f64]) {
        self.system.solve_in_place(rhs);
    }

    /// The step `p = -F^{-1} g` with the factorisation `F` in place; returns the slope
    /// `g . p` (negative for a descent direction).
    fn newton_direction(&mut self, g: &[f64], p: &mut [f64]) -> f64 {
        for (pi, gi) in p.iter_mut().zip(g) {
            *pi = -gi;
        }
        self.solve_in_place(p);
        p.iter().zip(g).map(|(a, b)| a * b).sum()
    }

    /// The residual a solve must reach [N]: [`SolverOptions::residual_tolerance`] times the
    /// largest tension at the point, or the tension scale when that is larger.
    fn tolerance(&self, max_tension: f64) -> f64 {
        self.options.residual_tolerance * max_tension.max(self.options.tension_scale)
    }

    /// Whether a factorisation is available for [`Self::tangent`].
    pub fn has_factor(&self) -> bool {
        self.have_factor
    }

    /// Tangent `dx/dphi` at `(x, phi)` from the last factorisation: the solution of
    /// `H dx = sum_e K_e dr_b/dphi` over elements with a free and a boundary end.
    pub fn tangent(&mut self, x: &[f64], phi: f64) -> Option<Vec<f64>> {
        self.tangent_refined(x, phi, 0)
    }

    /// [`Self::tangent`] with `H` the exact stiffness at `(x, phi)`: the last factorisation
    /// may be of an earlier iterate or angle (Newton reuses factorisations), smoothed, or of
    /// the interior point, so up to `refinements` steps of iterative refinement follow, while
    /// each at least halves the relative residual and it is above [`TANGENT_TOLERANCE`]; a
    /// step that raises the residual is undone. (On the paper's 12-bay net, whose curve
    /// reuses factorisations over many angles, the unrefined tangent's `E''` was off enough
    /// to make the quintic error estimate take 182 angles instead of 36.)
    pub fn tangent_refined(&mut self, x: &[f64], phi: f64, refinements: usize) -> Option<Vec<f64>> {
        if !self.have_factor {
            return None;
        }
        let bpos = self.boundary_positions(phi);
        let bvel = self.boundary_velocities(phi);
        let mut rhs = vec![0.0; 3 * self.nf];
        for e in &self.elements {
            let (free, b) = match (e.a, e.b) {
                (Ix::Free(a), Ix::Boundary(b)) | (Ix::Boundary(b), Ix::Free(a)) => (a, b),
                _ => continue,
            };
            let (d, len, t) = self.chord(x, &bpos, e);
            if t <= 0.0 {
                continue;
            }
            let v = Self::block(&d, len, t, e.stiffness) * bvel[b];
            rhs[3 * free] += v.x;
            rhs[3 * free + 1] += v.y;
            rhs[3 * free + 2] += v.z;
        }
        let b = if refinements > 0 {
            rhs.clone()
        } else {
            Vec::new()
        };
        self.solve_in_place(&mut rhs);
        if !rhs.iter().all(|v| v.is_finite()) {
            return None;
        }
        if refinements == 0 {
            return Some(rhs);
        }
        let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
        let b_norm = norm(&b);
        let mut r = vec![0.0; b.len()];
        let mut previous = rhs.clone();
        let mut best = f64::INFINITY;
        for k in 0..=refinements {
            self.stiffness_product(x, &bpos, &rhs, &mut r);
            for (ri, bi) in r.iter_mut().zip(&b) {
                *ri = bi - *ri;
            }
            let rel = norm(&r) / b_norm.max(f64::MIN_POSITIVE);
            if rel > best {
                // The last correction made it worse (a factorisation far from this
                // stiffness): the iterate before it is the best.
                rhs.copy_from_slice(&previous);
                break;
            }
            if rel <= TANGENT_TOLERANCE || rel >= 0.5 * best || k == refinements {
                break;
            }
            best = rel;
            self.solve_in_place(&mut r);
            if !r.iter().all(|v| v.is_finite()) {
                break;
            }
            previous.copy_from_slice(&rhs);
            for (xi, ri) in rhs.iter_mut().zip(&r) {
                *xi += ri;
            }
        }
        Some(rhs)
    }

    /// `out = H v` with `H` the exact stiffness of the free coordinates at `(x, bpos)`
    /// (taut elements' tangent blocks; slack ones add nothing).
    fn stiffness_product(&self, x: &[f64], bpos: &[Vector3<f64>], v: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        let at = |ix: Ix| match ix {
            Ix::Free(i) => Vector3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]),
            Ix::Boundary(_) => Vector3::zeros(),
        };
        for e in &self.elements {
            let (d, len, t) = self.chord(x, bpos, e);
            if t <= 0.0 {
                continue;
            }
            let f = Self::block(&d, len, t, e.stiffness) * (at(e.b) - at(e.a));
            if let Ix::Free(b) = e.b {
                out[3 * b] += f.x;
                out[3 * b + 1] += f.y;
                out[3 * b + 2] += f.z;
            }
            if let Ix::Free(a) = e.a {
                out[3 * a] -= f.x;
                out[3 * a + 1] -= f.y;
                out[3 * a + 2] -= f.z;
            }
        }
    }

    /// The state at `(x, phi)` as it is (no solve): energy, envelope slope, residual,
    /// tensions. For an `x` that is not an equilibrium the slope is not exact.
    pub fn state(&self, x: &[f64], phi: f64, iterations: usize) -> Equilibrium {
        let bpos = self.boundary_positions(phi);
        let mut g = vec![0.0; 3 * self.nf];
        let ev = self.evaluate(x, &bpos, Some(&mut g), 0.0);
        Equilibrium {
            phi,
            energy: ev.energy,
            derivative: self.envelope_derivative(x, phi),
            max_residual: Self::residual(&g),
            max_tension: ev.max_tension,
            max_tension_element: ev.max_tension_element,
            slack: ev.slack,
            iterations,
            interior_iterations: 0,
        }
    }

    /// `E_c` at `(x, phi)` without solving [J].
    pub fn energy(&self, x: &[f64], phi: f64) -> f64 {
        let bpos = self.boundary_positions(phi);
        self.evaluate(x, &bpos, None, 0.0).energy
    }

    /// Element tensions at `(x, phi)` [N], element order.
    pub fn tensions(&self, x: &[f64], phi: f64) -> Vec<f64> {
        let bpos = self.boundary_positions(phi);
        self.elements
            .iter()
            .map(|e| self.chord(x, &bpos, e).2)
            .collect()
    }

    /// Largest free-node force residual at `(x, phi)` [N].
    pub fn max_residual(&self, x: &[f64], phi: f64) -> f64 {
        let bpos = self.boundary_positions(phi);
        let mut g = vec![0.0; 3 * self.nf];
        self.evaluate(x, &bpos, Some(&mut g), 0.0);
        Self::residual(&g)
    }

    /// `dE_c/dphi = sum_b f_b . dr_b/dphi` at `(x, phi)` (exact at an equilibrium) [J/rad].
    pub fn envelope_derivative(&self, x: &[f64], phi: f64) -> f64 {
        let bpos = self.boundary_positions(phi);
        let bvel = self.boundary_velocities(phi);
        let mut s = 0.0;
        for e in &self.elements {
            let (d, len, t) = self.chord(x, &bpos, e);
            if t <= 0.0 {
                continue;
            }
            let f = d * (t / len); // dE/dr_b for the element's end b; -f for end a
            if let Ix::Boundary(b) = e.b {
                s += f.dot(&bvel[b]);
            }
            if let Ix::Boundary(a) = e.a {
                s -= f.dot(&bvel[a]);
            }
        }
        s
    }

    /// `d^2E_c/dphi^2` along the equilibrium path through `(x, phi)`, given its tangent
    /// `dx = dx/dphi` ([`Self::tangent_refined`]) [J/rad^2]. The envelope slope is
    /// `sum_e f_e . w_e` with `f_e = t C/|C|` and `w_e` the boundary ends' velocities
    /// (`dr_b/dphi` at end b, minus that at end a); its derivative is
    /// `sum_e (K_e C') . w_e + f_e . w'_e`, where `C'` is the chord's rate (`dx` at free
    /// ends, the velocity at boundary ends), `K_e` the element's tangent stiffness and
    /// `w'_e` the boundary ends' accelerations. Elements at or below their rest length add
    /// nothing (the one-sided derivative of the slackening side). Exact to the tangent's
    /// accuracy.
    pub fn envelope_second_derivative(&self, x: &[f64], phi: f64, dx: &[f64]) -> f64 {
        let bpos = self.boundary_positions(phi);
        let bvel = self.boundary_velocities(phi);
        let bacc: Vec<Vector3<f64>> = self.boundary.iter().map(|f| f.acceleration(phi)).collect();
        let rate = |ix: Ix| match ix {
            Ix::Free(i) => Vector3::new(dx[3 * i], dx[3 * i + 1], dx[3 * i + 2]),
            Ix::Boundary(b) => bvel[b],
        };
        let mut s = 0.0;
        for e in &self.elements {
            let (w, wd) = match (e.a, e.b) {
                (Ix::Free(_), Ix::Free(_)) => continue,
                (Ix::Free(_), Ix::Boundary(b)) => (bvel[b], bacc[b]),
                (Ix::Boundary(a), Ix::Free(_)) => (-bvel[a], -bacc[a]),
                (Ix::Boundary(a), Ix::Boundary(b)) => (bvel[b] - bvel[a], bacc[b] - bacc[a]),
            };
            let (d, len, t) = self.chord(x, &bpos, e);
            if t <= 0.0 {
                continue;
            }
            let dd = rate(e.b) - rate(e.a);
            let f = d * (t / len);
            s += (Self::block(&d, len, t, e.stiffness) * dd).dot(&w) + f.dot(&wd);
        }
        s
    }

    /// Line search along `p` from `x` on the energy of smoothing `delta` (energy `energy`,
    /// slope `g.p < 0` at `x`). The full step is
    /// taken when it satisfies Armijo's condition (or, within the energy's rounding, does
    /// not overshoot). Otherwise, `E` being convex, `s(a) = g(x + a p) . p` is
    /// non-decreasing and its root in `(0, 1)` is bracketed and narrowed by a safeguarded
    /// secant (Illinois) until `|s(a)| <= |s(0)|/2` with Armijo's condition (strong Wolfe
    /// conditions). On success (`true`) `x_trial`, `g_trial` hold the new point.
    #[expect(
        clippy::too_many_arguments,
        reason = "buffers of the Newton loop, kept allocated"
    )]
    fn line_search(
        &self,
        x: &[f64],
        p: &[f64],
        slope: f64,
        bpos: &[Vector3<f64>],
        x_trial: &mut [f64],
        g_trial: &mut [f64],
        energy: f64,
        delta: f64,
    ) -> bool {
        let at = |alpha: f64, x_trial: &mut [f64], g_trial: &mut [f64]| {
            for i in 0..x.len() {
                x_trial[i] = x[i] + alpha * p[i];
            }
            let ev = self.evaluate(x_trial, bpos, Some(g_trial), delta);
            let s: f64 = g_trial.iter().zip(p).map(|(a, b)| a * b).sum();
            (ev, s)
        };
        let (ev1, s1) = at(1.0, x_trial, g_trial);
        if !(ev1.energy.is_finite() && s1.is_finite()) {
            return false;
        }
        // The full step when it satisfies Armijo's condition, or when the energy change is
        // below its rounding and the slope has not changed sign badly.
        let noise = 1e-13 * energy.abs().max(ev1.energy.abs());
        if ev1.energy <= energy + 1e-4 * slope
            || ((ev1.energy - energy).abs() <= noise && s1.abs() <= slope.abs())
        {
            return true;
        }
        let (mut a_lo, mut s_lo) = (0.0, slope);
        let (mut a_hi, mut s_hi) = (1.0, s1);
        let mut side = 0i8;
        for _ in 0..60 {
            let w = a_hi - a_lo;
            let mut a = a_lo - s_lo * w / (s_hi - s_lo);
            if !a.is_finite() {
                a = a_lo + 0.5 * w;
            }
            a = a.clamp(a_lo + 1e-3 * w, a_hi - 1e-3 * w);
            let (ev, sa) = at(a, x_trial, g_trial);
            if sa.abs() <= 0.5 * slope.abs()
                && (ev.energy <= energy + 1e-4 * a * slope || (ev.energy - energy).abs() <= noise)
            {
                return true;
            }
            if sa < 0.0 {
                a_lo = a;
                s_lo = sa;
                if side == -1 {
                    s_hi *= 0.5;
                }
                side = -1;
            } else {
                a_hi = a;
                s_hi = sa;
                if side == 1 {
                    s_lo *= 0.5;
                }
                side = 1;
            }
        }
        false
    }

    /// Solves for the equilibrium at `phi`, starting from and overwriting `x`
    /// (free coordinates, `3 * free_count()` values, node-major).
    ///
    /// Each iteration sets the smoothing from the exact residual, then first tries the last
    /// factorisation (from the previous iteration or angle) as a modified-Newton step, kept
    /// when it divides the exact residual by at least 4; otherwise `H_d + mu I` is assembled
    /// and factorised afresh at the current point.
    pub fn solve(&mut self, phi: f64, x: &mut [f64]) -> Result<Equilibrium, SolveError> {
        self.solve_until(phi, x, &|| false)
    }

    /// [`EquilibriumSolver::solve`], calling `stop` before every iteration (Newton and
    /// interior-point, each at most one factorisation but for the Levenberg retries): when
    /// it returns true the solve ends with [`SolveError::Interrupted`], `x` at the last
    /// iterate. A cancelled job thus stops within one iteration (about 0.3 s at 1e5
    /// elements) instead of at the end of the angle's solve.
    pub fn solve_until(
        &mut self,
        phi: f64,
        x: &mut [f64],
        stop: &dyn Fn() -> bool,
    ) -> Result<Equilibrium, SolveError> {
        let n = 3 * self.nf;
        let bpos = self.boundary_positions(phi);
        // Exact gradient (the residual), smoothed gradient (the step), trial buffers.
        let mut g = vec![0.0; n];
        let mut gs = vec![0.0; n];
        let mut g_trial = vec![0.0; n];
        let mut x_trial = vec![0.0; n];
        let mut p = vec![0.0; n];
        let mut ev = self.evaluate(x, &bpos, Some(&mut g), 0.0);
        let mut res = Self::residual(&g);
        let mut iterations = 0;
        let mut reuse = self.have_factor;
        let mut delta = f64::INFINITY;
        let mut interior_done = false;
        let mut interior_iterations = 0;
        // The last iteration was a modified-Newton step that divided the residual by 4.
        let mut converging = false;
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
        let out = loop {
            if stop() {
                break Err(SolveError::Interrupted { phi });
            }
            if !(ev.energy.is_finite() && res.is_finite()) {
                break Err(SolveError::NonFinite { phi });
            }
            let tol = self.tolerance(ev.max_tension);
            if res <= tol {
                break Ok(());
            }
            if iterations >= self.options.max_iterations {
                break Err(SolveError::NoConvergence {
                    phi,
                    iterations,
                    residual: res,
                });
            }
            if !interior_done && iterations >= interior_after && ev.slack > 0 && !converging {
                interior_done = true;
                // Set before the run, so that a run that fails still counts.
                self.last_interior = true;
                let newton = iterations;
                interior_iterations = self.interior(phi, x, &bpos, INTERIOR_MAX, stop)?;
                iterations += interior_iterations;
                ev = self.evaluate(x, &bpos, Some(&mut g), 0.0);
                res = Self::residual(&g);
                let tol = self.tolerance(ev.max_tension);
                tracing::debug!(
                    phi_deg = phi.to_degrees(),
                    newton_iterations = newton,
                    interior_iterations,
                    residual = res,
                    tolerance = tol,
                    slack = ev.slack,
                    "equilibrium: interior-point run"
                );
                if res > POLISH_WITHIN * tol {
                    // Newton does not finish what the interior-point iteration left this
                    // far off; the continuation retries with a shorter step.
                    break Err(SolveError::NoConvergence {
                        phi,
                        iterations,
                        residual: res,
                    });
                }
                delta = f64::INFINITY;
                reuse = false;
                continue;
            }
            iterations += 1;
            delta = delta.min(SMOOTHING * res / self.k_max);
            let evs = self.evaluate(x, &bpos, Some(&mut gs), delta);
            let res_s = Self::residual(&gs);
            // Modified-Newton steps only early, or while they keep dividing the residual by
            // 4: a solve that needs many iterations is at kinks, where fresh factorisations
            // do better.
            if reuse && self.have_factor && (iterations <= 10 || converging) {
                let slope = self.newton_direction(&gs, &mut p);
                if slope < 0.0
                    && self.line_search(
                        x,
                        &p,
                        slope,
                        &bpos,
                        &mut x_trial,
                        &mut g_trial,
                        evs.energy,
                        delta,
                    )
                {
                    let trial = self.evaluate(&x_trial, &bpos, Some(&mut g_trial), 0.0);
                    let res_trial = Self::residual(&g_trial);
                    if res_trial <= 0.25 * res {
                        converging = true;
                        x.copy_from_slice(&x_trial);
                        std::mem::swap(&mut g, &mut g_trial);
                        ev = trial;
                        res = res_trial;
                        continue;
                    }
                }
            }
            reuse = true;
            converging = false;
            let mut mu =
                1e-10 * self.k_max + (LEVENBERG * res_s / self.l_mean).min(1e-3 * self.k_max);
            let mut accepted = false;
            for _ in 0..8 {
                self.assemble(x, &bpos, mu, delta);
                if self.factor().is_err() {
                    mu *= 100.0;
                    continue;
                }
                let slope = self.newton_direction(&gs, &mut p);
                if slope.is_nan() || slope >= 0.0 {
                    mu *= 100.0;
                    continue;
                }
                if self.line_search(
                    x,
                    &p,
                    slope,
                    &bpos,
                    &mut x_trial,
                    &mut g_trial,
                    evs.energy,
                    delta,
                ) {
                    x.copy_from_slice(&x_trial);
                    ev = self.evaluate(x, &bpos, Some(&mut g), 0.0);
                    res = Self::residual(&g);
                    accepted = true;
                    break;
                }
                mu *= 100.0;
            }
            if !accepted {
                break Err(SolveError::NoConvergence {
                    phi,
                    iterations,
                    residual: res,
                });
            }
        };
        out?;
        // A fully slack net (every tension at most SLACK_FRACTION of the scale, rounding
        // within the residual tolerance) has E_c = 0 and a zero slope.
        let fully_slack = ev.slack == self.elements.len();
        Ok(Equilibrium {
            phi,
            energy: if fully_slack { 0.0 } else { ev.energy },
            derivative: if fully_slack {
                0.0
            } else {
                self.envelope_derivative(x, phi)
            },
            max_residual: res,
            max_tension: ev.max_tension,
            max_tension_element: ev.max_tension_element,
            slack: ev.slack,
            iterations,
            interior_iterations,
        })
    }
}

/// The smoothed tension law at stretch `s = L - l` [m] with smoothing `d` [m]: tension [N],
/// energy [J] and stiffness `dt/ds` [N/m]. The Chen-Harker-Kanzow-Smale smoothing of
/// `k max(s, 0)`,
///
/// ```text
/// t_d(s) = k (s + r) / 2,   E_d(s) = k/4 (s (s + r) + d^2 ln((s + r) / d)),   r = sqrt(s^2 + d^2),
/// ```
///
/// is convex and smooth, exceeds the exact law by at most `k d / 2`, and gives every slack
/// element a small tension and stiffness: the soft directions of a partly slack net get a
/// curvature consistent with the gradient, which the constant Levenberg shift does not
/// give. `None` for `d = 0` and beyond `|s| > SMOOTH_CUTOFF d`, where the exact law plus
/// [`smooth_offset`] stands for it (the dropped tail tension is below `k d / (4
/// SMOOTH_CUTOFF)`, and the energy is continuous at the cutoff to `O(k d^2 / SMOOTH_CUTOFF)`).
/// The forms for `s < 0` avoid the cancellation of `s + r`.
#[inline]
fn smooth_law(s: f64, k: f64, d: f64) -> Option<(f64, f64, f64)> {
    if d.is_nan() || d <= 0.0 || s.abs() > SMOOTH_CUTOFF * d {
        return None;
    }
    let r = s.hypot(d);
    let (spr, one_plus) = if s >= 0.0 {
        (s + r, 1.0 + s / r)
    } else {
        let q = d * d / (r - s);
        (q, q / r)
    };
    let t = 0.5 * k * spr;
    let energy = 0.25 * k * (s * spr + d * d * (spr / d).ln());
    Some((t, energy, 0.5 * k * one_plus))
}

/// The smoothed energy beyond the cutoff minus the exact one [J]: `+O` for a taut element,
/// `-O` for a slack one, `O = k d^2 (1/2 + ln(2 SMOOTH_CUTOFF)) / 4`, the limits of `E_d`
/// at `s = +-SMOOTH_CUTOFF d`.
#[inline]
fn smooth_offset(k: f64, d: f64, taut: bool) -> f64 {
    let o = 0.25 * k * d * d * (0.5 + (2.0 * SMOOTH_CUTOFF).ln());
    if taut { o } else { -o }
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
            let bpos = solver.boundary_positions(phi);
            let mut g = vec![0.0; x.len()];
            let ev = solver.evaluate(&x, &bpos, Some(&mut g), 0.0);
            assert!(
                ev.slack > 0 && ev.slack < solver.element_count(),
                "{}",
                ev.slack
            );
            solver.assemble(&x, &bpos, 1e-8 * solver.k_max, 0.0);
            solver.factor().unwrap();
            let mut p = vec![0.0; x.len()];
            solver.newton_direction(&g, &mut p);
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

    /// The residual is the largest node force, and NaN when any component is NaN, wherever
    /// it sits.
    #[test]
    fn the_residual_is_the_largest_node_force_and_keeps_nan() {
        let g = [3.0, 4.0, 0.0, 0.0, 0.0, 12.0, 1.0, 0.0, 0.0];
        assert_eq!(EquilibriumSolver::residual(&g), 12.0);
        assert_eq!(EquilibriumSolver::residual(&[]), 0.0);
        for k in 0..g.len() {
            let mut bad = g;
            bad[k] = f64::NAN;
            assert!(EquilibriumSolver::residual(&bad).is_nan(), "NaN at {k}");
        }
    }

    /// The smoothed law against central differences (energy -> tension -> stiffness), its
    /// distance from the exact law, and the energy's continuity at the cutoff.
    #[test]
    fn smoothed_law_is_consistent_and_close_to_the_exact_one() {
        let (k, d) = (15000.0, 1e-6);
        for s in [-5e-4, -3e-6, -1e-6, -2e-7, 0.0, 4e-7, 1e-6, 7e-6, 5e-4] {
            let (t, _, dt) = smooth_law(s, k, d).unwrap();
            let h = 1e-3 * d;
            let (tp, ep, _) = smooth_law(s + h, k, d).unwrap();
            let (tm, em, _) = smooth_law(s - h, k, d).unwrap();
            assert!(
                ((ep - em) / (2.0 * h) - t).abs() <= 1e-6 * (k * d),
                "E' at {s}"
            );
            assert!(((tp - tm) / (2.0 * h) - dt).abs() <= 1e-6 * k, "t' at {s}");
            let exact = k * s.max(0.0);
            assert!(
                t >= exact && t - exact <= 0.5 * k * d + 1e-12,
                "t - k s+ at {s}"
            );
        }
        assert!(smooth_law(0.0, k, 0.0).is_none());
        for sign in [1.0, -1.0] {
            let edge = sign * SMOOTH_CUTOFF * d;
            let (_, inside, _) = smooth_law(edge, k, d).unwrap();
            let exact = 0.5 * k * edge.max(0.0).powi(2);
            let outside = exact + smooth_offset(k, d, sign > 0.0);
            assert!(
                (inside - outside).abs() <= 1e-3 * k * d * d,
                "energy jump at {edge}"
            );
        }
    }
}
