//! The planned motion with its limited arcs exact: the grid's solution decides the
//! structure (which limit holds where), the equation of motion decides the arcs.
//!
//! On the grid a cell's force limit holds at the cell's end only; between nodes the force
//! of a constant acceleration differs from it by a term of the cell's width. Here every
//! maximal run of cells at `max_force` or `min_force` becomes one cell of a
//! [`PhaseTable`] *held* at that force: the equation of motion integrated along it, so the
//! force is the limit everywhere on the arc. Runs at the acceleration limit and at the
//! speed limit become single cells of constant acceleration (zero at the speed limit),
//! exact as they are. Each arc starts from the state the motion has where the previous
//! one ends, and ends where the next limit takes over:
//!
//! - **onto the force limit** from an acceleration or speed limit: where following that
//!   limit would need more than `max_force`;
//! - **onto the acceleration limit** from the force limit: where the force limit would
//!   allow more than `max_accel_deg`;
//! - **onto the speed limit**: where the arc reaches it;
//! - **into `min_force`** (braking): the switching angle `s` is shot for so that the
//!   braking arc from the preceding arc's state at `s` ends at the grid's speed at the end
//!   of the braking run (the latch speed at the latch): regula falsi on `s` within a few
//!   cells of the grid's switch; the braking run ends at that grid node;
//! - **onto the grid's own cells** (a reel-in speed limit, the free cells of a `closest`
//!   plan): where the arc meets their path, or at the grid's node when it does not within
//!   a few cells.
//!
//! Each switch is searched for near the grid's (within [`WINDOW_CELLS`] cells before it,
//! and up to twenty after it), probed and bisected to adjacent doubles.

use std::sync::Arc;

use super::{Active, Limits, TimeOptimal};
use crate::ModelError;
use crate::dynamics::Dynamics;
use crate::motion::PhaseTable;
use crate::motion::phase::{held_arc, passing};
use crate::ode::Step;

/// A planned motion with exact arcs: its table and the limit deciding each of its cells.
#[derive(Debug, Clone, PartialEq)]
pub struct ExactMotion {
    pub table: PhaseTable,
    /// Per cell of `table`.
    pub active: Vec<Active>,
}

impl ExactMotion {
    /// Maximal angle intervals with one deciding limit: `(phi_from, phi_to, limit)` [rad].
    pub fn arcs(&self) -> Vec<(f64, f64, Active)> {
        let phi = self.table.angles();
        let mut out: Vec<(f64, f64, Active)> = Vec::new();
        for (i, &a) in self.active.iter().enumerate() {
            match out.last_mut() {
                Some(last) if last.2 == a => last.1 = phi[i + 1],
                _ => out.push((phi[i], phi[i + 1], a)),
            }
        }
        out
    }
}

/// Uniform grid cells on each side of the grid's switch searched for the exact one.
const WINDOW_CELLS: f64 = 3.0;

/// Relative accuracy [-] of a braking arc's end speed against its target.
const SHOT_TOLERANCE: f64 = 1e-11;

/// Regula falsi iterations of one shot at most.
const MAX_SHOTS: usize = 100;

/// The table being built: nodes, speeds and the force and limit of each cell.
#[derive(Default)]
struct Builder {
    phi: Vec<f64>,
    speed: Vec<f64>,
    force: Vec<Option<f64>>,
    active: Vec<Active>,
}

impl Builder {
    fn push(&mut self, phi: f64, speed: f64, force: Option<f64>, active: Active) {
        if phi <= self.phi[self.phi.len() - 1] {
            return;
        }
        self.phi.push(phi);
        self.speed.push(speed);
        self.force.push(force);
        self.active.push(active);
    }

    fn last(&self) -> (f64, f64) {
        (
            self.phi[self.phi.len() - 1],
            self.speed[self.speed.len() - 1],
        )
    }
}

/// A stretch of the motion as speed over angle: an arc followed from a known state, or
/// the grid's own path.
enum Before<'a> {
    /// A held arc's steps.
    Held(&'a [Step]),
    /// Constant acceleration `u` [rad/s^2] from `x0` [rad^2/s^2] at `phi0` [rad] (an
    /// acceleration limit, or a speed limit at `u = 0`).
    Accel { phi0: f64, x0: f64, u: f64 },
    /// Constant acceleration between the grid's nodes.
    Grid(&'a TimeOptimal),
}

impl Before<'_> {
    /// The speed at `phi` [rad/s].
    fn speed_at(&self, phi: f64) -> f64 {
        match self {
            Self::Held(steps) => passing(steps, phi).1,
            Self::Accel { phi0, x0, u } => (x0 + 2.0 * u * (phi - phi0)).max(0.0).sqrt(),
            Self::Grid(grid) => {
                let n = grid.phi.len();
                let k = grid.phi.partition_point(|&p| p <= phi).clamp(1, n - 1) - 1;
                let (x0, x1) = (grid.speed[k].powi(2), grid.speed[k + 1].powi(2));
                let f = (phi - grid.phi[k]) / (grid.phi[k + 1] - grid.phi[k]);
                (x0 + (x1 - x0) * f).max(0.0).sqrt()
            }
        }
    }
}

/// Probes of a switch search over its window.
const SWITCH_PROBES: usize = 256;

/// The first angle in `[lo, hi]` where `holds` turns true after having been false
/// (probed, then bisected to adjacent doubles).
fn first_switch(lo: f64, hi: f64, holds: impl Fn(f64) -> bool) -> Option<f64> {
    let mut armed = false;
    let mut prev = lo;
    for k in 0..=SWITCH_PROBES {
        let phi = lo + (hi - lo) * k as f64 / SWITCH_PROBES as f64;
        let now = holds(phi);
        if now && armed {
            let (mut a, mut b) = (prev, phi);
            loop {
                let mid = 0.5 * (a + b);
                if mid <= a || mid >= b {
                    return Some(b);
                }
                if holds(mid) {
                    b = mid;
                } else {
                    a = mid;
                }
            }
        }
        armed |= !now;
        prev = phi;
    }
    None
}

/// The grid motion `grid` with its force-limited runs made exact on `dynamics`.
pub fn exact_motion(
    dynamics: &Arc<Dynamics>,
    limits: &Limits,
    grid: &TimeOptimal,
) -> Result<ExactMotion, ModelError> {
    let n = grid.phi.len();
    let h = (grid.phi[n - 1] - grid.phi[0]) / (n - 1) as f64;
    let window = WINDOW_CELLS * h;
    let phi_end = grid.phi[n - 1];
    let runs = runs(&grid.active);
    let mut out = Builder {
        phi: vec![grid.phi[0]],
        speed: vec![grid.speed[0]],
        ..Builder::default()
    };
    let max_accel = limits.max_accel.unwrap_or(f64::INFINITY);
    let mut r = 0;
    while r < runs.len() {
        let (a, b, active) = runs[r];
        let next = runs.get(r + 1).copied();
        let next_limit = next.map(|n| n.2);
        let (phi0, v0) = out.last();
        let (force, u) = match active {
            Active::MaxForce => (Some(limits.max_force), 0.0),
            Active::MaxAccel => (None, max_accel),
            Active::MaxSpeed => (None, 0.0),
            Active::MinForce => {
                // Braking after free cells: shot from the grid's path.
                let before = Before::Grid(grid);
                let (s, v_end) = shoot(dynamics, limits, grid, &before, (phi0, grid.phi[b]), b)?;
                push_grid_cells(&mut out, grid, a, s);
                out.push(s, before.speed_at(s), None, Active::None);
                out.push(grid.phi[b], v_end, Some(limits.min_force), active);
                r += 1;
                continue;
            }
            _ => {
                push_grid_cells(&mut out, grid, a, grid.phi[b]);
                r += 1;
                continue;
            }
        };
        // The arc from the current state, far enough for its end to be found.
        let reach = match next {
            Some((_, e, Active::MinForce)) => (grid.phi[b] + window).min(grid.phi[e]),
            Some((_, e, _)) => (grid.phi[b] + 20.0 * h).min(grid.phi[e]),
            None => phi_end,
        };
        let held;
        let arc = match force {
            Some(f) => {
                held = held_arc(dynamics, f, (phi0, v0, 0.0), (reach, grid.speed[b].max(v0)))
                    .map_err(|why| ModelError::new("max_force", why))?;
                Before::Held(&held.steps)
            }
            None => Before::Accel {
                phi0,
                x0: v0 * v0,
                u,
            },
        };
        // The force of following the arc at `phi` [N].
        let force_on = |phi: f64| {
            let w = arc.speed_at(phi);
            let accel = match force {
                Some(f) => dynamics.acceleration_under(phi, w, f),
                None => u,
            };
            dynamics.forces(phi, w, accel).driving_force
        };
        let lo = phi0.max(grid.phi[b] - window);
        let end = match next_limit {
            Some(Active::MinForce) => {
                let e = next.map_or(n - 1, |n| n.1);
                let (s, v_end) = shoot(dynamics, limits, grid, &arc, (lo, reach), e)?;
                out.push(s, arc.speed_at(s), force, active);
                out.push(grid.phi[e], v_end, Some(limits.min_force), Active::MinForce);
                r += 2;
                continue;
            }
            None => Some(phi_end),
            // Off a speed or acceleration limit onto the force limit: where following it
            // needs more than max_force.
            Some(Active::MaxForce) if force.is_none() => {
                first_switch(lo, reach, |phi| force_on(phi) > limits.max_force)
            }
            // Off the force limit onto the acceleration limit.
            Some(Active::MaxAccel) if force.is_some() => first_switch(lo, reach, |phi| {
                let w = arc.speed_at(phi);
                dynamics.acceleration_under(phi, w, limits.max_force) > max_accel
            }),
            // Onto the speed limit.
            Some(Active::MaxSpeed) => {
                let v = limits.max_speed.unwrap_or(f64::INFINITY);
                first_switch(lo, reach, |phi| arc.speed_at(phi) >= v)
            }
            // Onto the grid's own cells: where the arc meets their path.
            Some(_) => {
                let path = Before::Grid(grid);
                first_switch(lo, reach, |phi| arc.speed_at(phi) >= path.speed_at(phi))
            }
        };
        let s = end.unwrap_or(grid.phi[b]).max(phi0);
        let v = match next_limit {
            Some(Active::MaxSpeed) if end.is_some() => limits.max_speed.unwrap_or(0.0),
            _ => arc.speed_at(s),
        };
        out.push(s, v, force, active);
        r += 1;
    }
    let (phi, speed, force, active) = (out.phi, out.speed, out.force, out.active);
    let table = PhaseTable::held_from_radians(phi, speed, force, Arc::clone(dynamics))?;
    Ok(ExactMotion { table, active })
}

/// The grid's cells from node `from` up to the angle `to` (exclusive of nodes at or
/// beyond it), each keeping the grid's limit.
fn push_grid_cells(out: &mut Builder, grid: &TimeOptimal, from: usize, to: f64) {
    for i in from + 1..grid.phi.len() {
        if grid.phi[i] > to {
            break;
        }
        out.push(grid.phi[i], grid.speed[i], None, grid.active[i - 1]);
    }
}

/// Maximal runs of one limit: `(first node, last node, limit)`, with the short free runs
/// between a `max_force` and a `min_force` run (the grid's switching cells) dropped.
fn runs(active: &[Active]) -> Vec<(usize, usize, Active)> {
    let mut out: Vec<(usize, usize, Active)> = Vec::new();
    for (i, &a) in active.iter().enumerate() {
        match out.last_mut() {
            Some(last) if last.2 == a => last.1 = i + 1,
            _ => out.push((i, i + 1, a)),
        }
    }
    let mut merged: Vec<(usize, usize, Active)> = Vec::with_capacity(out.len());
    let mut k = 0;
    while k < out.len() {
        let switching = k + 1 < out.len()
            && out[k].2 == Active::None
            && out[k].1 - out[k].0 <= 2
            && merged.last().is_some_and(|m| m.2 == Active::MaxForce)
            && out[k + 1].2 == Active::MinForce;
        if switching {
            // The braking run starts where the free cells did.
            merged.push((out[k].0, out[k + 1].1, Active::MinForce));
            k += 2;
        } else {
            merged.push(out[k]);
            k += 1;
        }
    }
    merged
}

/// The switching angle in `[lo, hi]` from which braking at `min_force` after `before`
/// ends at the grid's speed at node `end` (the latest such angle: the fastest motion),
/// and the braking arc's end speed from there [rad, rad/s]. Where even the earliest angle
/// ends faster, it is that angle (the arc's end speed says by how much).
fn shoot(
    dynamics: &Dynamics,
    limits: &Limits,
    grid: &TimeOptimal,
    before: &Before<'_>,
    (lo, hi): (f64, f64),
    end: usize,
) -> Result<(f64, f64), ModelError> {
    let (phi_e, target) = (grid.phi[end], grid.speed[end]);
    // The end speed; a truss that stalls on the way is slower than any target.
    let end_speed = |s: f64| -> Result<f64, ModelError> {
        let v = before.speed_at(s);
        if s >= phi_e {
            return Ok(v);
        }
        match held_arc(dynamics, limits.min_force, (s, v, 0.0), (phi_e, target)) {
            Ok(arc) => Ok(arc.speed),
            Err(_) if s < hi => Ok(-v - target),
            Err(why) => Err(ModelError::new("min_force", why)),
        }
    };
    let (mut a, mut b) = (lo, hi);
    let (mut va, vb) = (end_speed(a)?, end_speed(b)?);
    if va >= target || vb <= target {
        let s = if va >= target { a } else { b };
        return Ok((s, end_speed(s)?.max(0.0)));
    }
    let tol = SHOT_TOLERANCE * target.max(f64::MIN_POSITIVE);
    let (mut fa, mut fb) = (va - target, vb - target);
    let mut side = 0i8;
    for _ in 0..MAX_SHOTS {
        let s = (a * fb - b * fa) / (fb - fa);
        let s = if s > a && s < b { s } else { 0.5 * (a + b) };
        let vs = end_speed(s)?;
        let fs = vs - target;
        if fs.abs() <= tol && vs >= 0.0 {
            return Ok((s, vs));
        }
        if fs < 0.0 {
            (a, fa, va) = (s, fs, vs);
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            (b, fb) = (s, fs);
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
        if b - a <= 4.0 * f64::EPSILON * b.abs() {
            break;
        }
    }
    // Within rounding of the angle: the earlier end keeps the end speed below target.
    Ok((a, va.max(0.0)))
}
