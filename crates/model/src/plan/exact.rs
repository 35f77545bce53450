//! The planned motion with its force-limited arcs exact: the grid's solution decides the
//! structure (which limit holds where), the equation of motion decides the arcs.
//!
//! On the grid a cell's force limit holds at the cell's end only; between nodes the force
//! of a constant acceleration differs from it by a term of the cell's width. Here every
//! maximal run of cells at `max_force` or `min_force` becomes one cell of a
//! [`PhaseTable`] *held* at that force: the equation of motion integrated along it, so the
//! force is the limit everywhere on the arc. The switching angles follow from the arcs:
//!
//! - **into `max_force`**: the arc starts where the grid's run starts, from the speed
//!   the motion has there;
//! - **`max_force` into `max_speed_deg`**: where the arc reaches the speed limit (a root
//!   along the arc);
//! - **into `min_force`** (braking): the switching angle `s` is shot for so that the
//!   braking arc from the preceding arc's state at `s` ends at the grid's speed at the end
//!   of the braking run (the latch speed at the latch): regula falsi on `s` within a few
//!   cells of the grid's switch;
//! - **out of `min_force`**: at the grid's node where the run ends, whose speed the shot
//!   arc meets;
//! - every other cell (acceleration and speed limits, free cells of a `closest` plan)
//!   keeps the grid's nodes at constant acceleration; the first such cell after an arc
//!   starts from the arc's end state.

use std::sync::Arc;

use super::{Active, Limits, TimeOptimal};
use crate::ModelError;
use crate::dynamics::Dynamics;
use crate::motion::PhaseTable;
use crate::motion::phase::held_arc;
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

/// A stretch of the motion before a braking arc, as speed over angle.
enum Before<'a> {
    /// A held arc's steps.
    Held(&'a [Step]),
    /// Constant acceleration between the grid's nodes.
    Grid(&'a TimeOptimal),
}

impl Before<'_> {
    /// The speed at `phi` [rad/s].
    fn speed_at(&self, phi: f64) -> f64 {
        match self {
            Self::Held(steps) => speed_on_steps(steps, phi),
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

/// The speed of a held arc where it passes `phi` (clamped to the arc) [rad/s].
fn speed_on_steps(steps: &[Step], phi: f64) -> f64 {
    let j = steps
        .partition_point(|s| s.at(s.t0)[0] <= phi)
        .clamp(1, steps.len())
        - 1;
    let s = &steps[j];
    let (mut lo, mut hi) = (s.t0, s.t_last);
    if s.at(hi)[0] <= phi {
        return s.at(hi)[1];
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if s.at(mid)[0] < phi {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    s.at(0.5 * (lo + hi))[1]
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
    let runs = runs(&grid.active);
    let mut out = Builder {
        phi: vec![grid.phi[0]],
        speed: vec![grid.speed[0]],
        ..Builder::default()
    };
    let mut r = 0;
    while r < runs.len() {
        let (a, b, active) = runs[r];
        let next = runs.get(r + 1).copied();
        match active {
            Active::MaxForce => {
                let (phi0, v0) = out.last();
                let braking = next.filter(|n| n.2 == Active::MinForce);
                let speed_limit = next.filter(|n| n.2 == Active::MaxSpeed);
                let reach = match braking.or(speed_limit) {
                    Some((_, e, _)) => (grid.phi[b] + window).min(grid.phi[e]),
                    None => grid.phi[b],
                };
                let arc = held_arc(
                    dynamics,
                    limits.max_force,
                    (phi0, v0, 0.0),
                    (reach, grid.speed[b].max(v0)),
                )
                .map_err(|why| ModelError::new("max_force", why))?;
                let before = Before::Held(&arc.steps);
                if let Some((_, e, _)) = braking {
                    let lo = phi0.max(grid.phi[b] - window);
                    let (s, v_end) = shoot(dynamics, limits, grid, &before, (lo, reach), e)?;
                    out.push(s, before.speed_at(s), Some(limits.max_force), active);
                    out.push(grid.phi[e], v_end, Some(limits.min_force), Active::MinForce);
                    r += 2;
                    continue;
                }
                let v = grid.speed[b];
                match speed_limit.and_then(|_| speed_crossing(&arc.steps, v)) {
                    Some(s) => out.push(s, v, Some(limits.max_force), active),
                    None => out.push(
                        grid.phi[b],
                        before.speed_at(grid.phi[b]),
                        Some(limits.max_force),
                        active,
                    ),
                }
            }
            Active::MinForce => {
                // Braking after free cells: shot from the grid's path.
                let (phi0, _) = out.last();
                let before = Before::Grid(grid);
                let (s, v_end) = shoot(dynamics, limits, grid, &before, (phi0, grid.phi[b]), b)?;
                push_grid_cells(&mut out, grid, a, s);
                out.push(s, before.speed_at(s), None, Active::None);
                out.push(grid.phi[b], v_end, Some(limits.min_force), active);
            }
            _ => push_grid_cells(&mut out, grid, a, grid.phi[b]),
        }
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

/// The first angle where a held arc reaches the speed `v` [rad].
fn speed_crossing(steps: &[Step], v: f64) -> Option<f64> {
    let s = steps.iter().find(|s| s.at(s.t_last)[1] >= v)?;
    let (mut lo, mut hi) = (s.t0, s.t_last);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if s.at(mid)[1] < v {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(s.at(hi)[0])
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
