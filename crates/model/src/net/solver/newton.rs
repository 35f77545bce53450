//! The smoothing Newton iteration on a net system: one iteration sets the smoothing from
//! the exact residual, tries the last factorisation as a modified-Newton step, and
//! otherwise assembles and factorises `H_d + mu I` afresh (raising the Levenberg shift
//! `mu` a hundredfold on each failure), with a line search on the smoothed energy.
//!
//! ## Reference
//! J. Nocedal, S. Wright, *Numerical Optimization*, Sect. 3.1 (Wolfe conditions), 3.4
//! (modified Newton) and 3.5 (line search by bracketing); X. Chen, L. Qi, D. Sun, "Global
//! and superlinear convergence of the smoothing Newton method", Math. Comp. 67 (1998)
//! 519-540.

use nalgebra::Vector3;

use super::system::{Eval, NetSystem};
use super::{LEVENBERG, SMOOTHING};

/// A modified-Newton step is kept when it divides the exact residual by at least this
/// much [-]; a run of such steps marks the iteration as converging on its slack set.
const MODIFIED_STEP_GAIN: f64 = 0.25;

/// Modified-Newton steps are tried in the first this many iterations of a solve, and
/// later only while they keep converging: a solve that needs many iterations is at kinks,
/// where fresh factorisations do better.
const MODIFIED_STEP_ITERATIONS: usize = 10;

/// Fresh factorisations per iteration at most, the Levenberg shift raised a hundredfold
/// after each one that fails (not positive definite, no descent, no line-search point).
const LEVENBERG_RETRIES: usize = 8;

/// The state and buffers of one solve's Newton iteration.
pub(super) struct Newton {
    /// Exact gradient at the iterate (the force residual) [N].
    pub gradient: Vec<f64>,
    /// Gradient of the smoothed energy at the iterate [N], for the step.
    smoothed_gradient: Vec<f64>,
    /// Line-search buffers: the trial point [m] and its gradient [N].
    x_trial: Vec<f64>,
    trial_gradient: Vec<f64>,
    /// The Newton direction [m].
    direction: Vec<f64>,
    /// Energy and tension statistics of the exact law at the iterate.
    pub eval: Eval,
    /// Largest node force of `gradient` [N].
    pub residual: f64,
    /// Iterations so far (modified and fresh; the interior-point ones are added by the
    /// caller).
    pub iterations: usize,
    /// Whether the last factorisation may be tried as a modified-Newton step.
    reuse: bool,
    /// Smoothing parameter `d` [m]: never grows within a solve.
    smoothing: f64,
    /// The last iteration was a modified-Newton step that divided the residual by 4.
    pub converging: bool,
}

impl Newton {
    /// The iteration from `x` at boundary positions `boundary`.
    pub fn new(system: &NetSystem, x: &[f64], boundary: &[Vector3<f64>]) -> Self {
        let n = x.len();
        let mut gradient = vec![0.0; n];
        let eval = system.evaluate(x, boundary, Some(&mut gradient), 0.0);
        let residual = NetSystem::residual(&gradient);
        Self {
            gradient,
            smoothed_gradient: vec![0.0; n],
            x_trial: vec![0.0; n],
            trial_gradient: vec![0.0; n],
            direction: vec![0.0; n],
            eval,
            residual,
            iterations: 0,
            reuse: system.has_factor(),
            smoothing: f64::INFINITY,
            converging: false,
        }
    }

    /// Evaluates the exact law at `x` again (after another method moved it), and starts the
    /// smoothing afresh with no factorisation to reuse.
    pub fn restart_at(&mut self, system: &NetSystem, x: &[f64], boundary: &[Vector3<f64>]) {
        self.eval = system.evaluate(x, boundary, Some(&mut self.gradient), 0.0);
        self.residual = NetSystem::residual(&self.gradient);
        self.smoothing = f64::INFINITY;
        self.reuse = false;
    }

    /// One iteration from `x` (overwritten with the new iterate): `false` when no step
    /// was found.
    pub fn step(
        &mut self,
        system: &mut NetSystem,
        x: &mut [f64],
        boundary: &[Vector3<f64>],
    ) -> bool {
        self.iterations += 1;
        self.smoothing = self.smoothing.min(SMOOTHING * self.residual / system.k_max);
        let smoothed = system.evaluate(
            x,
            boundary,
            Some(&mut self.smoothed_gradient),
            self.smoothing,
        );
        let smoothed_residual = NetSystem::residual(&self.smoothed_gradient);
        if self.reuse
            && system.has_factor()
            && (self.iterations <= MODIFIED_STEP_ITERATIONS || self.converging)
            && self.modified_step(system, x, boundary, smoothed.energy)
        {
            return true;
        }
        self.reuse = true;
        self.converging = false;
        self.fresh_step(system, x, boundary, smoothed.energy, smoothed_residual)
    }

    /// The step on the last factorisation, kept (`true`) when it divides the exact
    /// residual by [`MODIFIED_STEP_GAIN`].
    fn modified_step(
        &mut self,
        system: &mut NetSystem,
        x: &mut [f64],
        boundary: &[Vector3<f64>],
        smoothed_energy: f64,
    ) -> bool {
        let slope = system.newton_direction(&self.smoothed_gradient, &mut self.direction);
        if !(slope < 0.0 && self.line_search(system, x, slope, boundary, smoothed_energy)) {
            return false;
        }
        let trial = system.evaluate(&self.x_trial, boundary, Some(&mut self.trial_gradient), 0.0);
        let trial_residual = NetSystem::residual(&self.trial_gradient);
        if trial_residual.is_nan() || trial_residual > MODIFIED_STEP_GAIN * self.residual {
            return false;
        }
        self.converging = true;
        x.copy_from_slice(&self.x_trial);
        std::mem::swap(&mut self.gradient, &mut self.trial_gradient);
        self.eval = trial;
        self.residual = trial_residual;
        true
    }

    /// The step on a fresh factorisation of `H_d + mu I` at `x`, `mu = 1e-10 k_max +
    /// min(LEVENBERG res_d / l_mean, 1e-3 k_max)` raised a hundredfold after each failure,
    /// [`LEVENBERG_RETRIES`] times at most; `false` when none gives a step.
    fn fresh_step(
        &mut self,
        system: &mut NetSystem,
        x: &mut [f64],
        boundary: &[Vector3<f64>],
        smoothed_energy: f64,
        smoothed_residual: f64,
    ) -> bool {
        let mut shift = 1e-10 * system.k_max
            + (LEVENBERG * smoothed_residual / system.l_mean).min(1e-3 * system.k_max);
        for _ in 0..LEVENBERG_RETRIES {
            system.assemble(x, boundary, shift, self.smoothing);
            if system.factor().is_err() {
                shift *= 100.0;
                continue;
            }
            let slope = system.newton_direction(&self.smoothed_gradient, &mut self.direction);
            if slope.is_nan() || slope >= 0.0 {
                shift *= 100.0;
                continue;
            }
            if self.line_search(system, x, slope, boundary, smoothed_energy) {
                x.copy_from_slice(&self.x_trial);
                self.eval = system.evaluate(x, boundary, Some(&mut self.gradient), 0.0);
                self.residual = NetSystem::residual(&self.gradient);
                return true;
            }
            shift *= 100.0;
        }
        false
    }

    /// Line search along `self.direction` from `x` on the energy of the iteration's
    /// smoothing (energy `energy`, slope `g.p < 0` at `x`). The full step is taken when it
    /// satisfies Armijo's condition (or, within the energy's rounding, does not overshoot).
    /// Otherwise, `E` being convex, `s(a) = g(x + a p) . p` is non-decreasing and its root
    /// in `(0, 1)` is bracketed and narrowed by a safeguarded secant (Illinois) until
    /// `|s(a)| <= |s(0)|/2` with Armijo's condition (strong Wolfe conditions). On success
    /// (`true`) `self.x_trial`, `self.trial_gradient` hold the new point.
    fn line_search(
        &mut self,
        system: &NetSystem,
        x: &[f64],
        slope: f64,
        boundary: &[Vector3<f64>],
        energy: f64,
    ) -> bool {
        let smoothing = self.smoothing;
        let direction = &self.direction;
        let x_trial = &mut self.x_trial;
        let trial_gradient = &mut self.trial_gradient;
        let mut at = |alpha: f64| {
            for i in 0..x.len() {
                x_trial[i] = x[i] + alpha * direction[i];
            }
            let eval = system.evaluate(x_trial, boundary, Some(trial_gradient), smoothing);
            let s: f64 = trial_gradient
                .iter()
                .zip(direction)
                .map(|(a, b)| a * b)
                .sum();
            (eval, s)
        };
        let (eval_1, slope_1) = at(1.0);
        if !(eval_1.energy.is_finite() && slope_1.is_finite()) {
            return false;
        }
        // The full step when it satisfies Armijo's condition, or when the energy change is
        // below its rounding and the slope has not changed sign badly.
        let noise = 1e-13 * energy.abs().max(eval_1.energy.abs());
        if eval_1.energy <= energy + 1e-4 * slope
            || ((eval_1.energy - energy).abs() <= noise && slope_1.abs() <= slope.abs())
        {
            return true;
        }
        let (mut a_lo, mut s_lo) = (0.0, slope);
        let (mut a_hi, mut s_hi) = (1.0, slope_1);
        let mut side = 0i8;
        for _ in 0..60 {
            let width = a_hi - a_lo;
            let mut a = a_lo - s_lo * width / (s_hi - s_lo);
            if !a.is_finite() {
                a = a_lo + 0.5 * width;
            }
            a = a.clamp(a_lo + 1e-3 * width, a_hi - 1e-3 * width);
            let (eval, s_a) = at(a);
            if s_a.abs() <= 0.5 * slope.abs()
                && (eval.energy <= energy + 1e-4 * a * slope
                    || (eval.energy - energy).abs() <= noise)
            {
                return true;
            }
            if s_a < 0.0 {
                a_lo = a;
                s_lo = s_a;
                if side == -1 {
                    s_hi *= 0.5;
                }
                side = -1;
            } else {
                a_hi = a;
                s_hi = s_a;
                if side == 1 {
                    s_lo *= 0.5;
                }
                side = 1;
            }
        }
        false
    }
}
