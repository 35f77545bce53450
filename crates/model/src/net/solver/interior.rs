//! Primal-dual interior-point iteration for the partly slack states.
//!
//! The equilibrium is the minimum of `sum_e k_e/2 c_e^2` subject to `L_e(x) - l_e - c_e <= 0`
//! (the elongation `c_e` is at least the stretch; at the optimum `c_e = max(L_e - l_e, 0)`),
//! a convex problem since `L_e = |C_e(x)|` is convex. Its multiplier is the tension
//! `t_e = k_e c_e`, and with the gap `w_e = l_e + t_e/k_e - L_e` the optimality conditions
//! are
//!
//! ```text
//! sum_e t_e dL_e/dx = 0,   L_e - l_e - t_e/k_e + w_e = 0,   t_e w_e = 0,   t_e, w_e >= 0.
//! ```
//!
//! Newton steps on these with `t_e w_e = mu` (Mehrotra's predictor-corrector for `mu`, a
//! fraction-to-the-boundary rule for the step) treat tension and gap as unknowns of their
//! own: an element's slack/taut state is not a combinatorial choice the iteration has to
//! make one element at a time, which is what makes plain Newton crawl when thousands of
//! elements change state between two angles. Eliminating `dt_e`, `dw_e` element by element
//! leaves a system in `dx` with the pattern of the Hessian,
//!
//! ```text
//! sum_e [k_eff u u^T + (t_e/L_e)(I - u u^T)] dx = -r_x - sum_e dL_e/dx k_eff (r_p + mu_c/t_e - w_e),
//! k_eff = k t_e / (t_e + k w_e),
//! ```
//!
//! factorised with the solver's symbolic Cholesky; predictor, corrector and up to
//! [`CENTRALITY_CORRECTORS`] of Gondzio's centrality correctors share the factorisation.
//! In the partly slack states the fraction-to-the-boundary rule cuts the steps to 0.3-0.5:
//! a few elements whose tension the step would take far below zero (slack elements beside
//! the soft transverse modes of taut chains, whose length the step changes most) block the
//! whole step. A centrality corrector asks the elements whose complementarity products would
//! leave a box around the target to stay in it, at the cost of one more solve; it is kept
//! when it lengthens the step.
//!
//! ## Reference
//! S. Wright, *Primal-Dual Interior-Point Methods*, SIAM 1997, chords. 10 (Mehrotra's method);
//! J. Gondzio, "Multiple centrality corrections in a primal-dual method for linear
//! programming", Comput. Optim. Appl. 6 (1996) 137-156; M. Colombo, J. Gondzio, "Further
//! development of multiple centrality correctors for interior point methods", Comput.
//! Optim. Appl. 41 (2008) 277-305 (the box `[BETA_MIN, BETA_MAX]` and the acceptance rule);
//! Y. Kanno, M. Ohsaki, J. Ito, "Large-deformation and friction analysis of non-linear
//! elastic cable networks by second-order cone programming", IJNME 55 (2002) 1079-1114
//! (cable networks with slack members as a conic convex program).

use nalgebra::Vector3;

use super::system::NetSystem;
use super::{NodeIndex, SolveError};
use crate::net::observe::{CurveObserver, TRACE_TARGET};

/// Fraction of the way to the boundary of `t, w >= 0` a step may go: 0.995, and once the
/// slack set has settled (the affine step at least [`SETTLED_AFFINE_STEP`]) `max(0.995, 1 -
/// mu/mu_0)`, `mu_0` the complementarity at the start of the run (or of its last restart),
/// at most [`TO_BOUNDARY_MAX`]
/// (IPOPT's `tau = max(tau_min, 1 - mu)`, with `mu` relative to the run's start). At the
/// fixed cap every element sits at it in the last iterations of a nearly slack solve, and
/// `mu` falls by only 200 times an iteration; the rising cap took the curves of the
/// benchmark nets of 3,433 / 9,967 / 34,933 / 99,361 elements from 81 / 87 / 191 / 226
/// factorisations to 79 / 86 / 188 / 221. (A cap rising with `mu` alone, the slack set
/// unsettled, left a run from the design positions at the nearly slack end of a
/// 3,433-element net's collapse stalled at 2.5e-8 N after 27 iterations.)
const TO_BOUNDARY: f64 = 0.995;
/// The largest fraction of the way to the boundary a step may go: iterates stay inside.
const TO_BOUNDARY_MAX: f64 = 1.0 - 1e-12;

/// The affine step from which the slack set counts as settled, for [`TO_BOUNDARY`].
const SETTLED_AFFINE_STEP: f64 = 0.9;

/// The starting tensions are at least this times the tension scale (and the gaps the same
/// over `k`): Newton's last point has many tensions and gaps at zero, the boundary of the
/// region the iteration must stay inside.
const START_FLOOR: f64 = 1e-3;

/// Iterations without a new best exact residual before a restart. The exact residual (of
/// the law's tensions at `x`) is not the iteration's merit: it rises and falls while `mu`
/// is large and falls superlinearly once `mu` is small, so the count must let a run
/// through its first iterations. (At 3, runs that would have converged in 10 iterations
/// were restarted and stalled: the 3,433-element net then failed a solve, and the
/// 34,933- and 99,361-element nets did not finish their curve.)
const STALL: usize = 8;

/// Restarts before the best point is left to Newton.
const RESTARTS: usize = 2;

/// Gondzio centrality correctors per iteration at most (one solve each, no factorisation).
/// The curve of the 99,361-element net took 559 factorisations with none, 352 with two,
/// 266 with four (and 19 s less than with two), 269 with eight; that of the 34,933-element
/// net 242, 232 and 230 (none, two, four).
const CENTRALITY_CORRECTORS: usize = 4;

/// A corrector aims at the step `min(1, CORRECTOR_REACH alpha)` and is kept when it gains
/// at least `CORRECTOR_GAIN` of the way there.
const CORRECTOR_REACH: f64 = 1.5;
const CORRECTOR_GAIN: f64 = 0.1;

/// The box `[BETA_MIN, BETA_MAX] mu_target` the correctors keep the products `t_e w_e` in.
const BETA_MIN: f64 = 0.1;
const BETA_MAX: f64 = 10.0;

/// Per-element data of one iteration.
struct Chords {
    /// Unit chord of each element.
    unit: Vec<Vector3<f64>>,
    /// Length of each element [m].
    length: Vec<f64>,
}

/// The primal-dual interior-point iteration on a net system: its elements' tensions and
/// gaps as unknowns of their own beside the free coordinates.
pub(super) struct InteriorPoint<'a> {
    system: &'a mut NetSystem,
    /// [`SolverOptions::residual_tolerance`](super::SolverOptions::residual_tolerance).
    residual_tolerance: f64,
}

impl<'a> InteriorPoint<'a> {
    /// The iteration on `system`, converged when the exact residual is at most
    /// `residual_tolerance` times the larger of the largest tension and the tension scale.
    pub(super) fn new(system: &'a mut NetSystem, residual_tolerance: f64) -> Self {
        Self {
            system,
            residual_tolerance,
        }
    }

    /// The residual a run must reach at a state of largest tension `max_tension` [N].
    fn tolerance(&self, max_tension: f64) -> f64 {
        self.residual_tolerance * max_tension.max(self.system.tension_scale)
    }

    /// Unit chords and lengths of every element at `x`, into `chords`' buffers.
    fn chords(&self, x: &[f64], boundary: &[Vector3<f64>], chords: &mut Chords) {
        let system = &*self.system;
        for ((e, u), len) in system
            .elements
            .iter()
            .zip(&mut chords.unit)
            .zip(&mut chords.length)
        {
            let (d, l, _) = system.chord(x, boundary, e);
            *u = d / l;
            *len = l;
        }
    }

    /// `dL_e/dx . v` for element `e`.
    #[inline]
    fn stretch_rate(&self, e: usize, u: &Vector3<f64>, v: &[f64]) -> f64 {
        let el = &self.system.elements[e];
        let mut s = 0.0;
        if let NodeIndex::Free(b) = el.b {
            s += u.x * v[3 * b] + u.y * v[3 * b + 1] + u.z * v[3 * b + 2];
        }
        if let NodeIndex::Free(a) = el.a {
            s -= u.x * v[3 * a] + u.y * v[3 * a + 1] + u.z * v[3 * a + 2];
        }
        s
    }

    /// Adds `f dL_e/dx` to `out`.
    #[inline]
    fn add_along(&self, e: usize, u: &Vector3<f64>, f: f64, out: &mut [f64]) {
        let el = &self.system.elements[e];
        if let NodeIndex::Free(b) = el.b {
            out[3 * b] += f * u.x;
            out[3 * b + 1] += f * u.y;
            out[3 * b + 2] += f * u.z;
        }
        if let NodeIndex::Free(a) = el.a {
            out[3 * a] -= f * u.x;
            out[3 * a + 1] -= f * u.y;
            out[3 * a + 2] -= f * u.z;
        }
    }

    /// Tensions and gaps from the exact law at the chords `chords`, each at least `floor` [N]
    /// (and `floor / k` [m]): a start inside `t, w > 0`.
    fn law_duals(&self, chords: &Chords, floor: f64, t: &mut [f64], w: &mut [f64]) {
        for (e, el) in self.system.elements.iter().enumerate() {
            let s = chords.length[e] - el.rest_length;
            t[e] = (el.stiffness * s).max(floor);
            w[e] = (-s).max(floor / el.stiffness);
        }
    }

    /// One Newton direction `(dx, dt, dw)` with the factorisation in place, for the
    /// complementarity target `t_e w_e -> mu_c(e)`.
    fn direction(
        &mut self,
        it: &Iterate<'_>,
        mu_c: &dyn Fn(usize) -> f64,
        rhs: &mut [f64],
        dx: &mut [f64],
        dt: &mut [f64],
        dw: &mut [f64],
    ) {
        for (r, v) in rhs.iter_mut().zip(it.rx) {
            *r = -v;
        }
        for e in 0..self.system.elements.len() {
            let f = it.keff[e] * (it.rp[e] + mu_c(e) / it.t[e] - it.w[e]);
            self.add_along(e, &it.chords.unit[e], -f, rhs);
        }
        dx.copy_from_slice(rhs);
        self.system.solve_in_place(dx);
        for e in 0..self.system.elements.len() {
            let ds = self.stretch_rate(e, &it.chords.unit[e], dx);
            dt[e] = it.keff[e] * (ds + it.rp[e] + mu_c(e) / it.t[e] - it.w[e]);
            dw[e] = (mu_c(e) - it.t[e] * it.w[e] - it.w[e] * dt[e]) / it.t[e];
        }
    }

    /// Runs the interior-point iteration from `x` (overwritten) at boundary positions
    /// `boundary`, the tensions starting from the exact law, until the exact law's residual is
    /// within the solver's tolerance at the current point ([`InteriorPoint::tolerance`]
    /// of its largest tension, not of the start's: from positions far off, such as the
    /// design positions at a nearly slack angle, the start's tensions are hundreds of times
    /// the solution's) or `max_iter` iterations; a run that stalls short of it (the gaps
    /// of elements at their kink at rounding level) restarts twice from its best point,
    /// then leaves that point to the Newton iteration. Returns the iterations done (one
    /// factorisation each).
    pub(super) fn run(
        &mut self,
        phi: f64,
        x: &mut [f64],
        boundary: &[Vector3<f64>],
        max_iter: usize,
        observer: &mut dyn CurveObserver,
    ) -> Result<usize, SolveError> {
        let m = self.system.elements.len();
        let n = x.len();
        let mut chords = Chords {
            unit: vec![Vector3::zeros(); m],
            length: vec![0.0; m],
        };
        self.chords(x, boundary, &mut chords);
        let mut t = vec![0.0; m];
        let mut w = vec![0.0; m];
        self.law_duals(
            &chords,
            START_FLOOR * self.system.tension_scale,
            &mut t,
            &mut w,
        );
        let (mut rp, mut keff) = (vec![0.0; m], vec![0.0; m]);
        let (mut rx, mut g, mut rhs) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let (mut dx_aff, mut dt_aff, mut dw_aff) = (vec![0.0; n], vec![0.0; m], vec![0.0; m]);
        let (mut dx, mut dt, mut dw) = (vec![0.0; n], vec![0.0; m], vec![0.0; m]);
        let (mut dx_c, mut dt_c, mut dw_c) = (vec![0.0; n], vec![0.0; m], vec![0.0; m]);
        // Complementarity targets of the direction in hand and of a corrector's trial.
        let (mut target_e, mut trial_e) = (vec![0.0; m], vec![0.0; m]);
        let mut x_best = x.to_vec();
        let (mut best, mut best_at) = (f64::INFINITY, 0);
        let mut restarts = 0;
        // The best residual when the last restart was made.
        let mut restarted_at = f64::INFINITY;
        let mut iterations = 0;
        // The complementarity at the start of the run (or of its last restart).
        let mut mu_start = f64::NAN;
        while iterations < max_iter {
            if observer.check().is_break() {
                return Err(SolveError::Interrupted { phi });
            }
            let eval = self.system.evaluate(x, boundary, Some(&mut g), 0.0);
            let res_exact = NetSystem::residual(&g);
            if !res_exact.is_finite() {
                return Err(SolveError::NonFinite { phi });
            }
            let tol = self.tolerance(eval.max_tension);
            if res_exact <= tol {
                break;
            }
            if res_exact < best {
                (best, best_at) = (res_exact, iterations);
                x_best.copy_from_slice(x);
            } else if iterations >= best_at + STALL {
                x.copy_from_slice(&x_best);
                // A restart from the point of the last one would replay it exactly.
                if restarts == RESTARTS || best >= restarted_at {
                    break;
                }
                restarts += 1;
                restarted_at = best;
                best_at = iterations;
                self.chords(x, boundary, &mut chords);
                self.law_duals(&chords, best.max(tol), &mut t, &mut w);
                mu_start = f64::NAN;
            }
            // Residuals: equilibrium with the tensions t, the law, complementarity.
            rx.fill(0.0);
            let mut mu = 0.0;
            for (e, el) in self.system.elements.iter().enumerate() {
                rp[e] = chords.length[e] - el.rest_length - t[e] / el.stiffness + w[e];
                keff[e] = el.stiffness * t[e] / (t[e] + el.stiffness * w[e]);
                mu += t[e] * w[e];
            }
            mu /= m as f64;
            if mu_start.is_nan() {
                mu_start = mu;
            }
            for (e, (u, te)) in chords.unit.iter().zip(&t).enumerate() {
                self.add_along(e, u, *te, &mut rx);
            }
            iterations += 1;
            // The reduced matrix: axial stiffness k_eff, geometric stiffness t/L.
            // (`factor_blocks` skips the elements between two boundary nodes.)
            let shift = 1e-12 * self.system.k_max;
            self.system.factor_blocks(
                |e| {
                    Some(NetSystem::block(
                        &chords.unit[e],
                        1.0,
                        t[e] / chords.length[e],
                        keff[e],
                    ))
                },
                shift,
            )?;
            let it = Iterate {
                chords: &chords,
                t: &t,
                w: &w,
                rx: &rx,
                rp: &rp,
                keff: &keff,
            };
            // Predictor (affine, target 0), then Mehrotra's centring sigma = (mu_aff/mu)^3
            // and second-order correction, on the same factorisation. (Capping sigma at
            // 0.03, since the correctors lengthen the steps, took the 34,933-element net's
            // curve from 232 factorisations to 219, but left the nearly slack solves of the
            // 99,361-element net stalled at 6e-6 N, and its curve failed.)
            self.direction(
                &it,
                &|_| 0.0,
                &mut rhs,
                &mut dx_aff,
                &mut dt_aff,
                &mut dw_aff,
            );
            let a_aff = step_to_boundary(&t, &dt_aff, &w, &dw_aff, 1.0);
            let tau = to_boundary_cap(a_aff, mu, mu_start);
            let mu_aff = t
                .iter()
                .zip(&w)
                .zip(dt_aff.iter().zip(&dw_aff))
                .map(|((te, we), (d_t, d_w))| (te + a_aff * d_t) * (we + a_aff * d_w))
                .sum::<f64>()
                / m as f64;
            let target = (mu_aff / mu).clamp(0.0, 1.0).powi(3) * mu;
            for (e, c) in target_e.iter_mut().enumerate() {
                *c = target - dt_aff[e] * dw_aff[e];
            }
            self.direction(&it, &|e| target_e[e], &mut rhs, &mut dx, &mut dt, &mut dw);
            let mut alpha = step_to_boundary(&t, &dt, &w, &dw, tau);
            // Gondzio's centrality correctors: the products t w at the aimed-at step are
            // pulled into the box around the target, the feasibility residuals unchanged.
            for _ in 0..CENTRALITY_CORRECTORS {
                if alpha >= 1.0 {
                    break;
                }
                let aim = (CORRECTOR_REACH * alpha).min(1.0);
                let (lo, hi) = (BETA_MIN * target, BETA_MAX * target);
                for e in 0..m {
                    let v = (t[e] + aim * dt[e]) * (w[e] + aim * dw[e]);
                    let pull = if v < lo {
                        lo - v
                    } else if v > hi {
                        (hi - v).max(-hi)
                    } else {
                        0.0
                    };
                    trial_e[e] = target_e[e] + pull;
                }
                self.direction(
                    &it,
                    &|e| trial_e[e],
                    &mut rhs,
                    &mut dx_c,
                    &mut dt_c,
                    &mut dw_c,
                );
                let a_c = step_to_boundary(&t, &dt_c, &w, &dw_c, tau);
                if a_c < alpha + CORRECTOR_GAIN * (aim - alpha) {
                    break;
                }
                alpha = a_c;
                std::mem::swap(&mut dx, &mut dx_c);
                std::mem::swap(&mut dt, &mut dt_c);
                std::mem::swap(&mut dw, &mut dw_c);
                std::mem::swap(&mut target_e, &mut trial_e);
            }
            // Fields are evaluated only when the event is enabled (`NET_TRACE=2` in the
            // `net_curve` example).
            tracing::trace!(
                target: TRACE_TARGET,
                phi_deg = phi.to_degrees(),
                iteration = iterations,
                residual = res_exact,
                mu,
                affine_step = a_aff,
                centring = target / mu,
                step = alpha,
                to_boundary = tau,
                slack = (0..m)
                    .filter(|&e| t[e] < self.system.elements[e].stiffness * w[e])
                    .count(),
                "equilibrium: interior-point iteration"
            );
            for (xi, di) in x.iter_mut().zip(&dx) {
                *xi += alpha * di;
            }
            for (v, d) in t.iter_mut().zip(&dt).chain(w.iter_mut().zip(&dw)) {
                *v += alpha * d;
            }
            self.chords(x, boundary, &mut chords);
        }
        // Out of iterations: the last iterate may be worse than the best one.
        if iterations == max_iter && best.is_finite() {
            self.system.evaluate(x, boundary, Some(&mut g), 0.0);
            let last = NetSystem::residual(&g);
            if last.is_nan() || last > best {
                x.copy_from_slice(&x_best);
            }
        }
        Ok(iterations)
    }
}

/// The state of an iteration, for [`InteriorPoint::direction`].
struct Iterate<'a> {
    chords: &'a Chords,
    t: &'a [f64],
    w: &'a [f64],
    rx: &'a [f64],
    rp: &'a [f64],
    keff: &'a [f64],
}

/// The fraction of the way to the boundary a step may go ([`TO_BOUNDARY`]), from the
/// affine step `a_aff`, the complementarity `mu` and that of the run's start `mu_start`.
fn to_boundary_cap(a_aff: f64, mu: f64, mu_start: f64) -> f64 {
    let rising = 1.0 - mu / mu_start;
    if a_aff >= SETTLED_AFFINE_STEP && rising.is_finite() {
        rising.clamp(TO_BOUNDARY, TO_BOUNDARY_MAX)
    } else {
        TO_BOUNDARY
    }
}

/// Largest `alpha <= 1` with `t + alpha dt >= (1 - cap) t` and the same for `w`: the
/// whole step when no variable would go below `1 - cap` of its value.
fn step_to_boundary(t: &[f64], dt: &[f64], w: &[f64], dw: &[f64], cap: f64) -> f64 {
    let mut a: f64 = 1.0;
    for (v, d) in t.iter().zip(dt).chain(w.iter().zip(dw)) {
        if *d < 0.0 {
            a = a.min(-cap * v / d);
        }
    }
    a.min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cap is 0.995 while the slack set is unsettled (whatever `mu`), rises as `1 -
    /// mu/mu_0` once the affine step is long, stays inside `(0, 1)`, and falls back to
    /// 0.995 for a `mu` that is not finite.
    #[test]
    fn the_step_cap_rises_only_on_a_settled_slack_set() {
        let mu0 = 4e-5;
        // Unsettled: the fixed cap, even at a tiny mu.
        assert_eq!(to_boundary_cap(0.5, 1e-20, mu0), TO_BOUNDARY);
        assert_eq!(
            to_boundary_cap(SETTLED_AFFINE_STEP - 1e-9, 1e-20, mu0),
            TO_BOUNDARY
        );
        // Settled, mu still near its start: the floor.
        assert_eq!(to_boundary_cap(0.95, 0.5 * mu0, mu0), TO_BOUNDARY);
        // Settled, mu a millionth of its start: 1 - 1e-6.
        let tau = to_boundary_cap(SETTLED_AFFINE_STEP, 1e-6 * mu0, mu0);
        assert!((tau - (1.0 - 1e-6)).abs() <= 1e-15, "{tau}");
        // The top of the range keeps iterates strictly inside.
        assert_eq!(to_boundary_cap(1.0, 0.0, mu0), TO_BOUNDARY_MAX);
        const { assert!(TO_BOUNDARY_MAX < 1.0) };
        // Not finite: the fixed cap.
        assert_eq!(to_boundary_cap(1.0, f64::NAN, mu0), TO_BOUNDARY);
        assert_eq!(to_boundary_cap(1.0, f64::INFINITY, mu0), TO_BOUNDARY);
        assert_eq!(to_boundary_cap(1.0, 1e-10, f64::NAN), TO_BOUNDARY);
    }

    /// The step to the boundary against a hand count: the most limiting decrease sets it,
    /// increases never do, and a whole step is allowed when nothing crosses zero.
    #[test]
    fn the_step_to_the_boundary_is_set_by_the_most_limiting_variable() {
        let t = [1.0, 2.0];
        let w = [0.5, 4.0];
        // t0 would reach 0 at 0.5, w1 at 2: 0.5 of the way, times the cap.
        let a = step_to_boundary(&t, &[-2.0, 1.0], &w, &[0.1, -2.0], 0.9);
        assert!((a - 0.45).abs() <= 1e-15, "{a}");
        assert_eq!(
            step_to_boundary(&t, &[1.0, 0.0], &w, &[0.0, 3.0], 0.995),
            1.0
        );
        assert_eq!(
            step_to_boundary(&t, &[-0.1, 0.0], &w, &[0.0, -0.1], 0.995),
            1.0
        );
    }
}
