//! The feasible motion closest to a reference: least squares of `phidot(phi) -
//! phidot_ref(phi)` over the angle, optionally no longer than a given duration.
//!
//! Dynamic programming over the corridor: at each grid angle the corridor's speeds are
//! divided into [`LEVELS`] levels; a level may follow a level of the previous angle where
//! the cell's limits allow it (the least and greatest successor both rise with the
//! predecessor, so the allowed predecessors of a level are a window that slides forward,
//! and its least cost is kept in a monotone deque: linear time per angle). A duration
//! limit enters as a price per second (Lagrange), bisected until the motion takes no
//! longer. The levels' path is then made exactly feasible by a forward pass that takes,
//! at each angle, the admissible speed nearest to it, so the result meets every limit on
//! the grid as the time-optimal motion does; its distance from the optimum on the grid is
//! of the order of a level.

use std::collections::VecDeque;

use super::cell::{Cell, Node};
use super::{Corridor, Infeasible, Limits, TimeOptimal, motion_on_grid};

/// Speed levels per grid angle.
pub const LEVELS: usize = 128;

/// What the closest motion follows.
pub struct Closest<'a> {
    /// The reference speed at an angle [rad/s].
    pub reference: &'a dyn Fn(f64) -> f64,
    /// Longest duration allowed [s] (the reference's, to keep it).
    pub max_duration: Option<f64>,
}

/// The closest motion, given the time-optimal one (the fastest, which decides whether a
/// duration limit can be met at all).
pub(super) fn closest(
    nodes: &[Node],
    cells: &[Cell<'_>],
    corridor: &Corridor,
    limits: &Limits,
    target: &Closest<'_>,
    fastest: &TimeOptimal,
) -> Result<TimeOptimal, Infeasible> {
    let reference: Vec<f64> = nodes
        .iter()
        .map(|n| (target.reference)(n.phi).max(0.0))
        .collect();
    if let Some(limit) = target.max_duration
        && fastest.duration() > limit * (1.0 + 1e-12)
    {
        return Err(Infeasible {
            phi: nodes[nodes.len() - 1].phi,
            reason: format!(
                "keep_duration: the reference takes {limit:.6} s, the fastest motion within \
                 the limits {:.6} s",
                fastest.duration()
            ),
        });
    }
    let levels = Levels::new(corridor, &reference, cells);
    let scratch = std::cell::RefCell::new(Scratch::default());
    let solve = |price: f64| {
        let path = levels.cheapest_path(cells, &reference, price, &mut scratch.borrow_mut());
        feasible_motion(nodes, cells, corridor, limits, &path)
    };
    let free = solve(0.0);
    let Some(limit) = target.max_duration else {
        return Ok(free);
    };
    if free.duration() <= limit {
        return Ok(free);
    }
    // The price of a second that brings the duration within the limit. The duration falls
    // about linearly in the price's logarithm, so: a bracket from the cost of the
    // reference per second of the limit (`hi` within the limit, `lo` too long, by factors
    // of 1000), then regula falsi in the logarithm (Illinois: a side kept twice has its
    // weight halved) until the duration is within 1e-4 of the limit or the bracket within
    // 1 %. The duration jumps where the path changes level, so it may not come closer.
    let weighted: f64 = (1..nodes.len())
        .map(|i| (nodes[i].phi - nodes[i - 1].phi) * reference[i] * reference[i])
        .sum();
    let excess = |m: &TimeOptimal| m.duration() - limit;
    let mut price = (weighted / limit).max(1e-300);
    // `lo` too long, `hi` within the limit.
    let (mut lo, mut hi): (Option<Probe>, Option<Probe>) = (None, None);
    let mut best = None;
    for _ in 0..40 {
        let m = solve(price);
        let e = excess(&m);
        if e <= 0.0 {
            hi = Some((price.ln(), e));
            best = Some(m);
            if lo.is_some() {
                break;
            }
            price *= 1e-3;
        } else {
            lo = Some((price.ln(), e));
            if hi.is_some() {
                break;
            }
            price *= 1e3;
        }
    }
    let (Some(mut best), Some(mut hi)) = (best, hi) else {
        return Ok(fastest.clone());
    };
    let Some(mut lo) = lo else {
        // Even the cheapest price tried keeps the limit: nothing to refine.
        return Ok(best);
    };
    let mut kept = 0i32;
    for _ in 0..16 {
        if best.duration() >= limit * (1.0 - 1e-4) || (hi.0 - lo.0).abs() < 1e-2 {
            break;
        }
        let (mut wl, mut wh) = (lo.1, hi.1);
        if kept > 1 {
            wh *= 0.5;
        } else if kept < -1 {
            wl *= 0.5;
        }
        let t = (wl / (wl - wh)).clamp(0.05, 0.95);
        let x = lo.0 + t * (hi.0 - lo.0);
        let candidate = solve(x.exp());
        let e = excess(&candidate);
        if e <= 0.0 {
            hi = (x, e);
            best = candidate;
            kept = if kept < 0 { kept - 1 } else { -1 };
        } else {
            lo = (x, e);
            kept = if kept > 0 { kept + 1 } else { 1 };
        }
    }
    Ok(best)
}

/// A price tried: `(ln price, duration - limit [s])`.
type Probe = (f64, f64);

/// The speed levels of every grid angle [rad/s], increasing: [`LEVELS`] even ones over
/// the corridor and as many within 30 % of the reference (clamped into the corridor), so
/// that a slow reference in a wide corridor is still resolved to 0.5 % of itself.
struct Levels {
    speed: Vec<Vec<f64>>,
    /// For each level of angle `i - 1`, the least and greatest successor speed at angle `i`
    /// through cell `i - 1` (index `i`; empty at 0).
    least: Vec<Vec<f64>>,
    greatest: Vec<Vec<f64>>,
    /// Per angle `i >= 1`: the tolerance of a successor, the finest level spacing of
    /// angles `i - 1` and `i` (levels are not the admissible speeds exactly; the final
    /// pass makes the path admissible).
    slack: Vec<f64>,
    /// Per angle: the angle its node stands for (half of each neighbouring cell) [rad].
    weight: Vec<f64>,
    /// Where each angle's levels start in a flat array of all levels.
    offset: Vec<usize>,
}

impl Levels {
    fn new(corridor: &Corridor, reference: &[f64], cells: &[Cell<'_>]) -> Self {
        let speed = (0..corridor.phi.len())
            .map(|i| {
                let Some((lo, hi)) = corridor.speed_bounds(i) else {
                    return Vec::new();
                };
                if hi <= lo {
                    return vec![lo];
                }
                let set = corridor.reachable[i].intersect(&corridor.controllable[i]);
                let inside = |v: f64| set.parts().iter().any(|&(a, b)| a <= v * v && v * v <= b);
                let near = reference[i].clamp(lo, hi);
                let mut levels: Vec<f64> = (0..=LEVELS)
                    .map(|k| lo + (hi - lo) * k as f64 / LEVELS as f64)
                    .chain((0..=LEVELS).map(|k| {
                        let f = 0.7 + 0.6 * k as f64 / LEVELS as f64;
                        (near * f).clamp(lo, hi)
                    }))
                    .filter(|&v| inside(v))
                    .collect();
                levels.sort_by(f64::total_cmp);
                levels.dedup();
                levels
            })
            .collect::<Vec<Vec<f64>>>();
        let mut least = vec![Vec::new()];
        let mut greatest = vec![Vec::new()];
        for (cell, prev) in cells.iter().zip(&speed) {
            let (lo, hi): (Vec<f64>, Vec<f64>) = prev
                .iter()
                .map(|&v| {
                    let x = v * v;
                    let hi = cell.y_hi(x).map_or(f64::NEG_INFINITY, f64::sqrt);
                    (cell.y_lo(x).sqrt(), hi)
                })
                .unzip();
            least.push(lo);
            greatest.push(hi);
        }
        let spacing = |v: &[f64]| {
            v.windows(2)
                .map(|w| w[1] - w[0])
                .filter(|d| *d > 0.0)
                .fold(f64::INFINITY, f64::min)
        };
        let spacings: Vec<f64> = speed.iter().map(|v| spacing(v)).collect();
        let slack = std::iter::once(0.0)
            .chain(spacings.windows(2).map(|w| {
                let s = w[0].min(w[1]);
                if s.is_finite() { s } else { 0.0 }
            }))
            .collect();
        let n = speed.len();
        let weight = (0..n)
            .map(|i| {
                let left = if i > 0 { cells[i - 1].h } else { 0.0 };
                let right = if i < cells.len() { cells[i].h } else { 0.0 };
                0.5 * (left + right)
            })
            .collect();
        let mut offset = Vec::with_capacity(n + 1);
        offset.push(0);
        for v in &speed {
            offset.push(offset[offset.len() - 1] + v.len());
        }
        Self {
            speed,
            least,
            greatest,
            slack,
            weight,
            offset,
        }
    }

    /// The levels' path of least cost: `sum w_i (v_i - ref_i)^2` (`w_i` the angle each
    /// node stands for) plus `price` times the cells' times. `scratch` keeps its buffers
    /// from one pass to the next.
    fn cheapest_path(
        &self,
        cells: &[Cell<'_>],
        reference: &[f64],
        price: f64,
        scratch: &mut Scratch,
    ) -> Vec<f64> {
        let n = self.speed.len();
        let Scratch {
            cost,
            next,
            from,
            window,
        } = scratch;
        // The cost of each level of the current angle, and the predecessor level of every
        // level of every angle (flat, by `offset`).
        cost.clear();
        cost.extend(
            self.speed[0]
                .iter()
                .map(|v| self.weight[0] * (v - reference[0]).powi(2)),
        );
        from.clear();
        from.resize(self.offset[n], 0);
        for i in 1..n {
            let cell = &cells[i - 1];
            let (prev, here) = (&self.speed[i - 1], &self.speed[i]);
            let slack = self.slack[i];
            next.clear();
            next.resize(here.len(), f64::INFINITY);
            let f = &mut from[self.offset[i]..self.offset[i + 1]];
            let (least, greatest) = (&self.least[i], &self.greatest[i]);
            let (mut first, mut last) = (0usize, 0usize);
            window.clear();
            let w = self.weight[i];
            for (b, &vb) in here.iter().enumerate() {
                // Predecessors whose least successor does not pass vb, and whose greatest
                // reaches it: a window rising with b.
                while last < prev.len() && least[last] <= vb + slack {
                    while window.back().is_some_and(|&a| cost[a] >= cost[last]) {
                        window.pop_back();
                    }
                    window.push_back(last);
                    last += 1;
                }
                while first < last && greatest[first] < vb - slack {
                    first += 1;
                }
                while window.front().is_some_and(|&a| a < first) {
                    window.pop_front();
                }
                let Some(&a) = window.front() else { continue };
                let time = if price > 0.0 {
                    let dt = 2.0 * cell.h / (prev[a] + vb);
                    if dt.is_finite() { dt } else { f64::INFINITY }
                } else {
                    0.0
                };
                next[b] = cost[a] + w * (vb - reference[i]).powi(2) + price * time;
                f[b] = a;
            }
            std::mem::swap(cost, next);
        }
        // Back from the cheapest last level.
        let mut k = (0..self.speed[n - 1].len())
            .min_by(|&a, &b| cost[a].total_cmp(&cost[b]))
            .unwrap_or(0);
        let mut path = vec![0.0; n];
        for i in (0..n).rev() {
            path[i] = self.speed[i].get(k).copied().unwrap_or(0.0);
            k = from[self.offset[i]..self.offset[i + 1]]
                .get(k)
                .copied()
                .unwrap_or(0);
        }
        path
    }
}

/// The buffers of a dynamic-programming pass, kept across the passes of one plan.
#[derive(Default)]
struct Scratch {
    cost: Vec<f64>,
    next: Vec<f64>,
    from: Vec<usize>,
    window: VecDeque<usize>,
}

/// The motion nearest to `path` that meets every limit: from rest, at each angle the
/// admissible speed (a successor of the last, within the controllable set) nearest to the
/// path's.
fn feasible_motion(
    nodes: &[Node],
    cells: &[Cell<'_>],
    corridor: &Corridor,
    limits: &Limits,
    path: &[f64],
) -> TimeOptimal {
    let mut x = vec![0.0; nodes.len()];
    for (i, cell) in cells.iter().enumerate() {
        let lo = cell.y_lo(x[i]);
        let hi = cell.y_hi(x[i]).unwrap_or(lo);
        let controllable = &corridor.controllable[i + 1];
        let admissible = controllable.intersect(&super::SpeedSet::interval(lo, hi));
        let want = path[i + 1] * path[i + 1];
        // An empty intersection is rounding (x_i is controllable): the controllable speed
        // nearest to the successors then.
        let mut y = admissible
            .nearest(want)
            .or_else(|| controllable.nearest(want.clamp(lo, hi)))
            .unwrap_or(lo);
        if x[i] == 0.0 && y == 0.0 {
            // Two nodes at rest take for ever: the fastest admissible successor instead.
            y = admissible.max().unwrap_or(hi);
        }
        x[i + 1] = y;
    }
    motion_on_grid(nodes, cells, limits, &x)
}
