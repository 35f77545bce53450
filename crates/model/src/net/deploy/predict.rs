//! The continuation's predictors: from the last solved state, the candidates for the free
//! coordinates at the next angle, of which the one of lowest energy or residual starts
//! the solve.
//!
//! - the previous state itself, or the tangent step `x - h dx/dphi` when its energy is
//!   lower;
//! - the quadratic through the tangent and the state before (the stiff cables turn the
//!   tangent's `O(h^2)` position error into residuals of the order of the tensions on the
//!   steps of the partly slack states);
//! - the secant through the last two states (in the partly slack states the path `x(phi)`
//!   bends too fast for the tangent);
//! - the interpolation towards the nearest state solved below at a rejected step;
//! - the last state carried by the affine map that best fits the boundary's motion, and
//!   the secant through the last two states carried that way (the net's motion relative
//!   to the ring, extrapolated): on steps where the net's shape follows the ring more
//!   closely than its tangent does.

use nalgebra::{Matrix3x4, Matrix4, Vector3, Vector4};

use super::super::solver::EquilibriumSolver;

/// What the predictors of one step from `phi` to `phi_new = phi - h` know.
pub(super) struct Step<'s> {
    /// The last solved angle [rad] and its free coordinates [m].
    pub phi: f64,
    pub x: &'s [f64],
    /// The angle predicted for [rad] and the step `phi - phi_new` [rad].
    pub phi_new: f64,
    pub h: f64,
    /// Whether the last solved state has a taut element.
    pub taut: bool,
    /// The path's tangent `dx/dphi` at the last state [m/rad], when taut and known.
    pub tangent: Option<&'s [f64]>,
    /// The solved state before the last one: its angle [rad] and coordinates [m].
    pub older: Option<(f64, &'s [f64])>,
    /// The nearest state solved below at a rejected step, when it is taut: its angle
    /// [rad] and coordinates [m].
    pub pending: Option<(f64, &'s [f64])>,
}

/// Work buffers of the predictors (`3 * free_count()` values each).
pub(super) struct Buffers {
    pub candidate: Vec<f64>,
    pub far: Vec<f64>,
}

/// Writes the best of the predictors of `step` into `out`.
pub(super) fn predict(
    solver: &EquilibriumSolver,
    step: &Step<'_>,
    buffers: &mut Buffers,
    out: &mut [f64],
) {
    out.copy_from_slice(step.x);
    let candidate = &mut buffers.candidate;
    if let Some(dx) = step.tangent {
        candidate.copy_from_slice(step.x);
        for (xi, di) in candidate.iter_mut().zip(dx) {
            *xi -= step.h * di;
        }
        if solver.energy(candidate, step.phi_new) < solver.energy(out, step.phi_new) {
            out.copy_from_slice(candidate);
        }
        if let Some((phi_older, x_older)) = step.older {
            quadratic(step, dx, phi_older, x_older, candidate);
            keep_if_lower_residual(solver, step.phi_new, candidate, out);
        }
    }
    if let Some((phi_older, x_older)) = step.older
        && step.taut
    {
        let f = step.h / (phi_older - step.phi);
        for ((a, &xi), &xo) in candidate.iter_mut().zip(step.x).zip(x_older) {
            *a = xi + (xi - xo) * f;
        }
        keep_if_lower_residual(solver, step.phi_new, candidate, out);
    }
    if let Some((phi_pending, x_pending)) = step.pending {
        let f = step.h / (step.phi - phi_pending);
        for ((a, &xi), &xp) in candidate.iter_mut().zip(step.x).zip(x_pending) {
            *a = xi + (xp - xi) * f;
        }
        keep_if_lower_residual(solver, step.phi_new, candidate, out);
    }
    carried(solver, step, buffers, out);
}

/// The quadratic `x - h dx + c h^2` through the tangent at `x` and the state before.
fn quadratic(step: &Step<'_>, dx: &[f64], phi_older: f64, x_older: &[f64], out: &mut [f64]) {
    let h1 = phi_older - step.phi;
    let h = step.h;
    for (((a, &xi), &xo), &di) in out.iter_mut().zip(step.x).zip(x_older).zip(dx) {
        let c = (xo - xi - h1 * di) / (h1 * h1);
        *a = xi - h * di + c * h * h;
    }
}

/// Copies `candidate` into `out` when its residual at `phi` is the lower.
fn keep_if_lower_residual(
    solver: &EquilibriumSolver,
    phi: f64,
    candidate: &[f64],
    out: &mut [f64],
) {
    if solver.max_residual(candidate, phi) < solver.max_residual(out, phi) {
        out.copy_from_slice(candidate);
    }
}

/// The last state carried with the boundary, and the secant through the last two states
/// carried that way, each kept in `out` when its residual is the lower.
fn carried(solver: &EquilibriumSolver, step: &Step<'_>, buffers: &mut Buffers, out: &mut [f64]) {
    let Buffers { candidate, far } = buffers;
    carried_with_boundary(solver, step.x, step.phi, step.phi_new, candidate);
    let carried_residual = solver.max_residual(candidate, step.phi_new);
    let mut best = solver.max_residual(out, step.phi_new);
    if carried_residual < best {
        out.copy_from_slice(candidate);
        best = carried_residual;
    }
    if let Some((phi_older, x_older)) = step.older
        && step.taut
    {
        carried_with_boundary(solver, x_older, phi_older, step.phi_new, far);
        let f = step.h / (phi_older - step.phi);
        for (o, &c) in far.iter_mut().zip(candidate.iter()) {
            *o = c + f * (c - *o);
        }
        if solver.max_residual(far, step.phi_new) < best {
            out.copy_from_slice(far);
        }
    }
}

/// The free positions `x` at `phi` carried to `phi_new` by the affine map that best fits
/// the boundary nodes' motion ([`affine_fit`]), into `out`; `x` itself when the boundary
/// nodes do not span space.
pub(super) fn carried_with_boundary(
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
            let y = map * Vector4::new(xi[0], xi[1], xi[2], 1.0);
            a.copy_from_slice(y.as_slice());
        }
    }
}

/// The affine map `y = A p + b`, as the 3x4 matrix `[A b]`, that maps the points `from`
/// onto `to` in least squares (normal equations); `None` when `from` does not span space.
pub(super) fn affine_fit(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Option<Matrix3x4<f64>> {
    let mut ptp = Matrix4::<f64>::zeros();
    let mut ytp = Matrix3x4::<f64>::zeros();
    for (p, y) in from.iter().zip(to) {
        let q = Vector4::new(p.x, p.y, p.z, 1.0);
        ptp += q * q.transpose();
        ytp += y * q.transpose();
    }
    let map = ytp * ptp.try_inverse()?;
    map.iter().all(|v| v.is_finite()).then_some(map)
}
