//! One grid cell of the phase plane: which squared speed `y` at its end can follow a
//! squared speed `x` at its start.
//!
//! Within a cell of width `h` the acceleration is constant, `u = (y - x) / (2 h)`, and the
//! limits on the force and the speed are imposed at the cell's end, with the state `y`
//! there: the damping moment `c sqrt(y)` is then taken implicitly. The damping time `M / c`
//! of a truss (milliseconds) is far below the time a cell takes, and an explicit damping
//! term would make the sets swing from cell to cell; the implicit one is L-stable, like
//! the backward Euler step it is.
//!
//! With `A = M/(2h) + M'/2 > 0` (the grid fine enough against the inertia's variation),
//! the force `F(x, y) = g (A y + c sqrt(y) + E' - M x / (2h))` rises with `y` and falls
//! with `x`, so the least and greatest admissible `y` ([`Cell::y_lo`], [`Cell::y_hi`]) both
//! rise with `x`, and every set the planner needs has a closed form.

use super::sets::{SpeedSet, quadratic_at_least_zero};

/// The equation of motion at one grid angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Node {
    /// phi [rad].
    pub phi: f64,
    /// M [kg m^2].
    pub inertia: f64,
    /// dM/dphi [kg m^2/rad].
    pub inertia_rate: f64,
    /// d(E_c + E_g)/dphi [J/rad].
    pub potential_rate: f64,
    /// Cable force per generalised moment `1 / (k |dL_d/dphi|)` [1/m].
    pub force_per_moment: f64,
    /// Greatest squared speed allowed here (speed and cable-speed limits) [rad^2/s^2].
    pub x_max: f64,
}

/// The force and acceleration bounds of the drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Least cable force [N].
    pub min_force: f64,
    /// Greatest cable force [N].
    pub max_force: f64,
    /// Greatest |phiddot| [rad/s^2], infinite without a limit.
    pub max_accel: f64,
    /// Damping coefficient `c = 4 n xi` [N m s/rad].
    pub damping: f64,
}

/// The cell from one node to the next.
#[derive(Debug, Clone, Copy)]
pub struct Cell<'a> {
    /// Width [rad].
    pub h: f64,
    /// The node at the cell's end, where its limits are imposed.
    pub to: &'a Node,
    pub bounds: &'a Bounds,
}

impl Cell<'_> {
    /// `M/(2h) + M'/2`, > 0 on a valid grid.
    pub fn a(&self) -> f64 {
        self.to.inertia / (2.0 * self.h) + 0.5 * self.to.inertia_rate
    }

    /// `2 h a_max`: the largest change of `x` over the cell (infinite without a limit).
    fn d(&self) -> f64 {
        2.0 * self.h * self.bounds.max_accel
    }

    /// `M / (2h)`.
    fn b(&self) -> f64 {
        self.to.inertia / (2.0 * self.h)
    }

    /// The cable force at the cell's end for squared speeds `x` at its start and `y` at
    /// its end [N].
    pub fn force(&self, x: f64, y: f64) -> f64 {
        // `b (y - x)` rather than `A y - b x`: both terms are of order `M x / h`, large in
        // small cells, and their difference is the inertia term.
        self.to.force_per_moment
            * (self.b() * (y - x)
                + 0.5 * self.to.inertia_rate * y
                + self.bounds.damping * y.sqrt()
                + self.to.potential_rate)
    }

    /// The acceleration in the cell [rad/s^2].
    pub fn accel(&self, x: f64, y: f64) -> f64 {
        (y - x) / (2.0 * self.h)
    }

    /// `A y + c sqrt(y) + E'`: the moment at the end without the `x` term.
    fn end_moment(&self, y: f64) -> f64 {
        self.a() * y + self.bounds.damping * y.sqrt() + self.to.potential_rate
    }

    /// The `y >= 0` at which the force is `f` after `x`; `None` when even `y = 0` needs
    /// more.
    fn y_at_force(&self, x: f64, f: f64) -> Option<f64> {
        let r = f / self.to.force_per_moment - self.to.potential_rate + self.b() * x;
        if r < 0.0 {
            return None;
        }
        let c = self.bounds.damping;
        let s = 2.0 * r / (c + (c * c + 4.0 * self.a() * r).sqrt());
        Some(if s.is_finite() { s * s } else { 0.0 })
    }

    /// Greatest `y` after `x`, if the cell can be crossed from `x` at all.
    pub fn y_hi(&self, x: f64) -> Option<f64> {
        let y = self.y_at_force(x, self.bounds.max_force)?;
        Some(y.min(self.to.x_max).min(x + self.d()))
    }

    /// Least `y` after `x` (meaningful where [`Self::feasible`] holds).
    pub fn y_lo(&self, x: f64) -> f64 {
        let by_force = self.y_at_force(x, self.bounds.min_force).unwrap_or(0.0);
        by_force.max(x - self.d()).max(0.0)
    }

    /// The `x` from which some `y` satisfies every limit of the cell.
    pub fn feasible(&self) -> SpeedSet {
        let (b, g) = (self.b(), self.to.force_per_moment);
        let e = self.to.potential_rate;
        let bounds = self.bounds;
        // y = 0 must not already need more than max_force.
        let mut set = SpeedSet::interval((e - bounds.max_force / g) / b, f64::INFINITY);
        // The greatest y allowed must not need less than min_force.
        let xm = self.to.x_max;
        if xm.is_finite() {
            set = set.intersect(&SpeedSet::interval(
                0.0,
                (self.end_moment(xm) - bounds.min_force / g) / b,
            ));
        }
        let d = self.d();
        if d.is_finite() {
            let (p, c, m_a) = (
                0.5 * self.to.inertia_rate,
                bounds.damping,
                self.to.inertia * bounds.max_accel,
            );
            set = set.intersect(&SpeedSet::interval(0.0, xm + d));
            // Full acceleration must not need less than min_force: in s = sqrt(x + d).
            // (s = sqrt(d) is x = 0 exactly, whatever the rounding of sqrt(d)^2 - d.)
            let s0 = d.sqrt();
            let accelerate = quadratic_at_least_zero(p, c, m_a + e - bounds.min_force / g, s0)
                .map_increasing(|s| if s <= s0 { 0.0 } else { s * s - d });
            // Full deceleration (for x > d) must not need more than max_force: in
            // s = sqrt(x - d).
            let decelerate =
                quadratic_at_least_zero(-p, -c, -(e - m_a - bounds.max_force / g), 0.0)
                    .map_increasing(|s| s * s + d);
            let mut parts = decelerate.parts().to_vec();
            parts.push((0.0, d));
            set = set
                .intersect(&accelerate)
                .intersect(&SpeedSet::union_of(parts));
        }
        set
    }

    /// The `y` reachable from the `x` of `from`.
    pub fn image(&self, from: &SpeedSet) -> SpeedSet {
        let parts = from
            .intersect(&self.feasible())
            .parts()
            .iter()
            .filter_map(|&(lo, hi)| Some((self.y_lo(lo), self.y_hi(hi)?)))
            .collect();
        SpeedSet::union_of(parts)
    }

    /// The `x` from which some `y` of `to` can be reached.
    pub fn preimage(&self, to: &SpeedSet) -> SpeedSet {
        let (b, g) = (self.b(), self.to.force_per_moment);
        let bounds = self.bounds;
        let d = self.d();
        let parts = to
            .parts()
            .iter()
            .filter(|&&(lo, _)| lo <= self.to.x_max)
            .map(|&(lo, hi)| {
                let hi = hi.min(self.to.x_max);
                // y_lo(x) <= hi and y_hi(x) >= lo, both bounds rising with x.
                let upper = (hi + d).min((self.end_moment(hi) - bounds.min_force / g) / b);
                let lower = (lo - d).max((self.end_moment(lo) - bounds.max_force / g) / b);
                (lower, upper)
            })
            .collect();
        SpeedSet::union_of(parts).intersect(&self.feasible())
    }
}
