//! Motion planning in the phase plane: the feasible deployment corridor and the
//! time-optimal motion under cable, speed, acceleration and latch limits.
//!
//! With the deployment angle `phi` as the path coordinate and `x(phi) = phidot^2`, the
//! cable force of Eq. 30-31 is
//!
//! ```text
//! F = g(phi) (M phiddot + 1/2 M' x + E' + c sqrt(x)),   phiddot = x'/2,
//! ```
//!
//! with `g = 1 / (k |dL_d/dphi|)`, `E = E_c + E_g` and `c = 4 n xi`: linear in `x` and `x'`
//! but for the damping. On a uniform grid in `phi` the acceleration is constant in each
//! cell, and the limits are imposed at each cell's end, damping implicitly (see
//! [`cell`]). The planner then follows the reachability analysis of time-optimal path
//! parametrisation (TOPP-RA, Pham and Pham 2018), exact on this discretisation:
//!
//! 1. the *reachable* sets `R_i`: every `x_i` some motion from rest at the start reaches
//!    within the limits (forward, one cell at a time);
//! 2. the *controllable* sets `K_i`: every `x_i` from which some motion reaches the latch
//!    within the limits and the latch speed (backward);
//! 3. the corridor `R_i ∩ K_i`, empty somewhere exactly when no motion meets every limit;
//! 4. the time-optimal motion: from rest, the greatest `x_{i+1}` reachable from `x_i`
//!    within `K_{i+1}`. It is pointwise the fastest of all feasible motions, so the
//!    fastest in total, `T = sum 2 h / (sqrt(x_i) + sqrt(x_{i+1}))`.
//!
//! The least latch speed is the least element of `R_N` (the latch limit left out): the
//! infimum over all motions within the other limits, so a designer sees whether planning
//! alone can latch slowly enough or the net must change.
//!
//! The grid's motion then decides the structure of the planned one: [`exact_motion`]
//! integrates its force-limited arcs along their limits (see [`exact`]).
//!
//! ## Limits of the method
//! On the grid the force limits hold at the nodes; between nodes the force of the cell's
//! constant acceleration differs from them by a term of the cell's width, large where
//! `E'` changes fast (about 1 % of the limit right after the paper's Eq. 33 onset at the
//! default grid): hence the exact arcs. Durations converge to second order where damping
//! is stiff and to first order without it (the end-of-cell limits are a backward-Euler
//! step). A set that splits into several intervals (a band of infeasible speeds, possible
//! with an acceleration limit and a falling inertia) is kept as such.
//!
//! ## Reference
//! `docs/model.md`, "Motion planning".

mod cell;
mod closest;
mod exact;
mod sets;

pub use cell::{Bounds, Node};
pub use closest::{Closest, LEVELS};
pub use exact::{ExactMotion, exact_motion};
pub use sets::SpeedSet;

use cell::Cell;

use crate::ModelError;
use crate::dynamics::Dynamics;

/// The limits a planned motion meets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Cable capacity [N], > `min_force`.
    pub max_force: f64,
    /// Least cable force [N]; a cable's is >= 0, a drive that can brake may go below.
    pub min_force: f64,
    /// Greatest speed at the latch [rad/s], >= 0; `None`: no latch limit.
    pub latch_speed: Option<f64>,
    /// Greatest speed [rad/s], > 0.
    pub max_speed: Option<f64>,
    /// Greatest |phiddot| [rad/s^2], > 0.
    pub max_accel: Option<f64>,
    /// Greatest reel-in speed of the cable `k |dL_d/dphi| phidot` [m/s], > 0.
    pub max_cable_speed: Option<f64>,
}

impl Limits {
    /// Checks every limit against its range ([`MAX_FORCE`], [`MAX_SPEED`], [`MAX_ACCEL`],
    /// [`MAX_CABLE_SPEED`]); paths are the job's field names, values in the job's units.
    pub fn validate(&self) -> Result<(), ModelError> {
        // A limit in (0, max]; `deg` for a field the job gives in degrees.
        let positive = |path: &str, v: Option<f64>, max: f64, deg: bool| {
            let (scale, unit) = match (deg, path.ends_with("accel_deg")) {
                (true, true) => (1f64.to_degrees(), "deg/s^2"),
                (true, false) => (1f64.to_degrees(), "deg/s"),
                _ => (1.0, "m/s"),
            };
            match v {
                Some(v) if v <= 0.0 || v > max || v.is_nan() => Err(ModelError::new(
                    path,
                    format!(
                        "must be above 0 and at most {} {unit}, got {:?}",
                        (max * scale).round(),
                        v * scale
                    ),
                )),
                _ => Ok(()),
            }
        };
        if !(-MAX_FORCE..=MAX_FORCE).contains(&self.max_force) {
            return Err(ModelError::new(
                "max_force",
                format!(
                    "must be a force from -{MAX_FORCE} to {MAX_FORCE} N, got {:?}",
                    self.max_force
                ),
            ));
        }
        if !(-MAX_FORCE..=MAX_FORCE).contains(&self.min_force) || self.min_force >= self.max_force {
            return Err(ModelError::new(
                "min_force",
                format!(
                    "must be a force from -{MAX_FORCE} N up to below max_force ({} N), got {:?}",
                    self.max_force, self.min_force
                ),
            ));
        }
        if let Some(v) = self.latch_speed
            && !(0.0..=MAX_SPEED).contains(&v)
        {
            return Err(ModelError::new(
                "latch_speed_deg",
                format!(
                    "must be a speed from 0 to {} deg/s, got {:?}",
                    MAX_SPEED.to_degrees().round(),
                    v.to_degrees()
                ),
            ));
        }
        positive("max_speed_deg", self.max_speed, MAX_SPEED, true)?;
        positive("max_accel_deg", self.max_accel, MAX_ACCEL, true)?;
        positive(
            "max_cable_speed",
            self.max_cable_speed,
            MAX_CABLE_SPEED,
            false,
        )
    }
}

/// Largest magnitude of a force limit [N].
pub const MAX_FORCE: f64 = 1e12;

/// Largest speed limit [rad/s] (10^6 deg/s).
pub const MAX_SPEED: f64 = 1e6 * std::f64::consts::PI / 180.0;

/// Largest acceleration limit [rad/s^2] (10^8 deg/s^2).
pub const MAX_ACCEL: f64 = 1e8 * std::f64::consts::PI / 180.0;

/// Largest reel-in speed limit [m/s].
pub const MAX_CABLE_SPEED: f64 = 1e6;

/// The angle grid of a plan: uniform, with its first and last cell divided geometrically
/// ([`END_HALVINGS`] times) where the speed changes fastest. Starting from rest, a damped
/// truss reaches the speed at which damping and drive balance within its damping time
/// `M / c` (milliseconds on the paper's trusses, far below a cell), and it comes to rest
/// at the latch as quickly; a single cell of constant acceleration there would take
/// twice as long as the truss does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Start angle [rad], where the truss is at rest.
    pub phi_start: f64,
    /// Latch angle [rad].
    pub phi_end: f64,
    /// Number of uniform cells, >= 2.
    pub cells: usize,
}

/// Halvings of the first and the last uniform cell: the smallest cells are `h / 2^20`,
/// below the damping boundary layers of the paper's trusses and far enough above rounding
/// (a cell's inertia term `M (y - x) / (2 h)` loses `M x / h` times the precision).
pub const END_HALVINGS: i32 = 20;

impl Grid {
    /// The grid's angles [rad], increasing, from `phi_start` to exactly `phi_end`.
    pub fn angles(&self) -> Vec<f64> {
        let n = self.cells;
        let h = (self.phi_end - self.phi_start) / n as f64;
        let uniform = |i: usize| {
            if i == n {
                self.phi_end
            } else {
                self.phi_start + (self.phi_end - self.phi_start) * i as f64 / n as f64
            }
        };
        let mut phi = Vec::with_capacity(n + 1 + 2 * END_HALVINGS as usize);
        phi.push(self.phi_start);
        phi.extend(
            (1..=END_HALVINGS)
                .rev()
                .map(|k| self.phi_start + h * 0.5f64.powi(k)),
        );
        phi.extend((1..n).map(uniform));
        phi.extend((1..=END_HALVINGS).map(|k| self.phi_end - h * 0.5f64.powi(k)));
        phi.push(self.phi_end);
        phi
    }
}

/// The limit that decides a cell of the planned motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Active {
    /// The force is at `max_force`.
    MaxForce,
    /// The force is at `min_force` (braking with a cable that only pulls).
    MinForce,
    /// Accelerating at `max_accel`.
    MaxAccel,
    /// Decelerating at `max_accel`.
    MaxDecel,
    /// At `max_speed`.
    MaxSpeed,
    /// At `max_cable_speed`.
    MaxCableSpeed,
    /// No limit at its bound (a cell where the motion switches between limits).
    None,
}

impl Active {
    /// The limit's field name in a job's `limits` (`"none"` for no limit).
    pub fn name(self) -> &'static str {
        match self {
            Self::MaxForce => "max_force",
            Self::MinForce => "min_force",
            Self::MaxAccel => "max_accel_deg",
            Self::MaxDecel => "max_decel",
            Self::MaxSpeed => "max_speed_deg",
            Self::MaxCableSpeed => "max_cable_speed",
            Self::None => "none",
        }
    }
}

/// The corridor: per grid node, the reachable and controllable squared speeds.
#[derive(Debug, Clone, PartialEq)]
pub struct Corridor {
    /// Grid angles [rad].
    pub phi: Vec<f64>,
    /// `R_i` [rad^2/s^2].
    pub reachable: Vec<SpeedSet>,
    /// `K_i` [rad^2/s^2].
    pub controllable: Vec<SpeedSet>,
}

impl Corridor {
    /// The least and greatest speed of `R_i ∩ K_i` [rad/s]; `None` where it is empty.
    pub fn speed_bounds(&self, i: usize) -> Option<(f64, f64)> {
        let set = self.reachable[i].intersect(&self.controllable[i]);
        Some((set.min()?.sqrt(), set.max()?.sqrt()))
    }

    /// The first node where the corridor is empty.
    pub fn closes_at(&self) -> Option<usize> {
        (0..self.phi.len()).find(|&i| self.speed_bounds(i).is_none())
    }
}

/// The time-optimal motion on the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeOptimal {
    /// Grid angles [rad].
    pub phi: Vec<f64>,
    /// Speed at each node [rad/s].
    pub speed: Vec<f64>,
    /// Time at each node [s], from 0.
    pub time: Vec<f64>,
    /// Cable force at each node [N] (node 0: the first cell's at its start).
    pub force: Vec<f64>,
    /// The deciding limit of each cell.
    pub active: Vec<Active>,
}

impl TimeOptimal {
    /// Total duration [s].
    pub fn duration(&self) -> f64 {
        self.time[self.time.len() - 1]
    }

    /// Maximal angle intervals with one deciding limit: `(phi_from, phi_to, limit)` [rad].
    pub fn arcs(&self) -> Vec<(f64, f64, Active)> {
        let mut out: Vec<(f64, f64, Active)> = Vec::new();
        for (i, &a) in self.active.iter().enumerate() {
            match out.last_mut() {
                Some(last) if last.2 == a => last.1 = self.phi[i + 1],
                _ => out.push((self.phi[i], self.phi[i + 1], a)),
            }
        }
        out
    }
}

/// Why no motion meets every limit.
#[derive(Debug, Clone, PartialEq)]
pub struct Infeasible {
    /// Where the corridor closes [rad].
    pub phi: f64,
    /// The cause, in words, with the limit and the figures that decide it.
    pub reason: String,
}

/// A planning result: the corridor and the least latch speed always, the motion when one
/// meets every limit.
#[derive(Debug, Clone, PartialEq)]
pub struct Planned {
    pub corridor: Corridor,
    /// Infimum of the latch speed over motions within every limit but the latch's
    /// [rad/s]; `None` when no motion reaches the latch at all.
    pub least_latch_speed: Option<f64>,
    pub outcome: Result<TimeOptimal, Infeasible>,
}

/// The nodes of the phase plane at the angles `phi`, with the speed limits of `limits`.
pub fn nodes(dynamics: &Dynamics, limits: &Limits, phi: &[f64]) -> Vec<Node> {
    phi.iter()
        .map(|&phi| {
            let (inertia, inertia_rate) = dynamics.inertia.eval(phi);
            let rate = dynamics.elastic.eval(phi).1 + dynamics.gravity.eval(phi).1;
            let g = dynamics.force_per_moment(phi);
            let mut x_max = f64::INFINITY;
            if let Some(v) = limits.max_speed {
                x_max = x_max.min(v * v);
            }
            if let Some(v) = limits.max_cable_speed {
                x_max = x_max.min((v * g) * (v * g));
            }
            Node {
                phi,
                inertia,
                inertia_rate,
                potential_rate: rate,
                force_per_moment: g,
                x_max,
            }
        })
        .collect()
}

/// Plans the time-optimal motion from rest at `grid.phi_start` to the latch at
/// `grid.phi_end`. Errors are for a grid too coarse for the inertia's variation (`grid`)
/// and bad limits; infeasible limits are an answer ([`Planned::outcome`]).
///
/// ```
/// use meshdeploy_model::dynamics::Dynamics;
/// use meshdeploy_model::elastic::ElasticCurve;
/// use meshdeploy_model::gravity::Gravity;
/// use meshdeploy_model::inertia::{Inertia, Kinetics};
/// use meshdeploy_model::plan::{Grid, Limits, plan_min_time};
/// use meshdeploy_model::truss::{Truss, TrussParams};
/// use nalgebra::Vector3;
///
/// let truss = Truss::new(TrussParams::paper_18_bay())?;
/// let dynamics = Dynamics {
///     inertia: Inertia::new(&truss, Kinetics::RigidRod),
///     gravity: Gravity::new(&truss, Vector3::zeros()),
///     elastic: ElasticCurve::None,
///     xi: 0.0,
///     diagonals: 1.0,
///     truss,
/// };
/// // A drive that can brake, limited only in acceleration: bang-bang, T = 2 sqrt(dphi/a).
/// let a = 1e-3;
/// let limits = Limits {
///     max_force: 1e9, min_force: -1e9, latch_speed: Some(0.0),
///     max_speed: None, max_accel: Some(a), max_cable_speed: None,
/// };
/// let grid = Grid { phi_start: 1f64.to_radians(), phi_end: 90f64.to_radians(), cells: 2001 };
/// let plan = plan_min_time(&dynamics, &limits, &grid)?;
/// let exact = 2.0 * ((grid.phi_end - grid.phi_start) / a).sqrt();
/// let duration = plan.outcome.expect("feasible").duration();
/// assert!((duration - exact).abs() < 1e-5 * exact);
/// # Ok::<(), meshdeploy_model::ModelError>(())
/// ```
pub fn plan_min_time(
    dynamics: &Dynamics,
    limits: &Limits,
    grid: &Grid,
) -> Result<Planned, ModelError> {
    plan(dynamics, limits, grid, None)
}

/// Plans the motion within the limits closest to a reference (least squares of the speed
/// over the angle; see [`closest`]), no longer than `target.max_duration` when given. The
/// errors and the infeasible answers are those of [`plan_min_time`], and a duration limit
/// below the time-optimal motion's is infeasible too.
pub fn plan_closest(
    dynamics: &Dynamics,
    limits: &Limits,
    grid: &Grid,
    target: &Closest<'_>,
) -> Result<Planned, ModelError> {
    plan(dynamics, limits, grid, Some(target))
}

fn plan(
    dynamics: &Dynamics,
    limits: &Limits,
    grid: &Grid,
    closest: Option<&Closest<'_>>,
) -> Result<Planned, ModelError> {
    limits.validate()?;
    let increasing =
        grid.phi_start.is_finite() && grid.phi_end.is_finite() && grid.phi_start < grid.phi_end;
    if grid.cells < 2 || !increasing {
        return Err(ModelError::new(
            "grid",
            format!(
                "needs at least 2 cells over an increasing angle range, got {} over [{}, {}] rad",
                grid.cells, grid.phi_start, grid.phi_end
            ),
        ));
    }
    let nodes = nodes(dynamics, limits, &grid.angles());
    let bounds = Bounds {
        min_force: limits.min_force,
        max_force: limits.max_force,
        max_accel: limits.max_accel.unwrap_or(f64::INFINITY),
        damping: dynamics.damping_coefficient(),
    };
    let cells: Vec<Cell<'_>> = nodes
        .windows(2)
        .map(|w| Cell {
            h: w[1].phi - w[0].phi,
            to: &w[1],
            bounds: &bounds,
        })
        .collect();
    if let Some(c) = cells.iter().find(|c| c.a() <= 0.0) {
        return Err(ModelError::new(
            "grid",
            format!(
                "is too coarse: the inertia changes faster than the grid resolves at {:.4} deg; \
                 use more points",
                c.to.phi.to_degrees()
            ),
        ));
    }
    let corridor = corridor(&nodes, &cells, limits.latch_speed);
    let least_latch_speed = corridor.reachable[nodes.len() - 1].min().map(f64::sqrt);
    let fastest = time_optimal(&nodes, &cells, &corridor, limits)
        .map_err(|closes| explain(dynamics, &nodes, &corridor, limits, closes));
    let outcome = match (fastest, closest) {
        (Ok(fastest), Some(target)) => {
            closest::closest(&nodes, &cells, &corridor, limits, target, &fastest)
        }
        (outcome, _) => outcome,
    };
    Ok(Planned {
        corridor,
        least_latch_speed,
        outcome,
    })
}

/// The reachable and controllable sets on every node.
fn corridor(nodes: &[Node], cells: &[Cell<'_>], latch_speed: Option<f64>) -> Corridor {
    let n = nodes.len();
    let mut reachable = Vec::with_capacity(n);
    reachable.push(SpeedSet::interval(0.0, 0.0));
    for cell in cells {
        let next = cell.image(&reachable[reachable.len() - 1]);
        reachable.push(next);
    }
    let latch = latch_speed.map_or(f64::INFINITY, |v| v * v);
    let mut controllable = vec![SpeedSet::empty(); n];
    controllable[n - 1] = SpeedSet::interval(0.0, nodes[n - 1].x_max.min(latch));
    for i in (0..n - 1).rev() {
        controllable[i] = cells[i].preimage(&controllable[i + 1]);
    }
    Corridor {
        phi: nodes.iter().map(|n| n.phi).collect(),
        reachable,
        controllable,
    }
}

/// Relative tolerance of set membership and of a limit being at its bound.
const SET_TOLERANCE: f64 = 1e-9;

/// The greedy forward pass within the controllable sets; `Err(i)`: the corridor closes at
/// node `i`, or the motion stalls there (two nodes at rest in a row).
fn time_optimal(
    nodes: &[Node],
    cells: &[Cell<'_>],
    corridor: &Corridor,
    limits: &Limits,
) -> Result<TimeOptimal, usize> {
    let n = nodes.len();
    let k0 = &corridor.controllable[0];
    if k0.min().is_none_or(|lo| lo > 0.0) {
        return Err(corridor.closes_at().unwrap_or(0));
    }
    let mut x = vec![0.0; n];
    for (i, cell) in cells.iter().enumerate() {
        let (lo, hi) = (cell.y_lo(x[i]), cell.y_hi(x[i]).ok_or(i)?);
        let k = &corridor.controllable[i + 1];
        let slack = SET_TOLERANCE
            * hi.max(k.max().unwrap_or(0.0).min(hi))
                .max(f64::MIN_POSITIVE);
        let y = k
            .greatest_within(lo, hi)
            .or_else(|| {
                k.nearest(hi)
                    .filter(|y| *y >= lo - slack && *y <= hi + slack)
            })
            .ok_or(i + 1)?;
        if x[i] == 0.0 && y == 0.0 {
            return Err(i + 1);
        }
        x[i + 1] = y;
    }
    Ok(motion_on_grid(nodes, cells, limits, &x))
}

/// The motion through the squared speeds `x` of the grid nodes: the node times (constant
/// acceleration in each cell), the forces at the cells' ends and the deciding limits.
fn motion_on_grid(nodes: &[Node], cells: &[Cell<'_>], limits: &Limits, x: &[f64]) -> TimeOptimal {
    let n = nodes.len();
    let mut time = vec![0.0; n];
    let mut force = vec![0.0; n];
    let mut active = Vec::with_capacity(n - 1);
    for (i, cell) in cells.iter().enumerate() {
        let y = x[i + 1];
        time[i + 1] = time[i] + 2.0 * cell.h / (x[i].sqrt() + y.sqrt());
        force[i + 1] = cell.force(x[i], y);
        active.push(classify(cell, x[i], y, limits));
    }
    // At rest at the start: inertia and potential only.
    force[0] = nodes[0].force_per_moment
        * (nodes[0].inertia * cells[0].accel(0.0, x[1]) + nodes[0].potential_rate);
    TimeOptimal {
        phi: nodes.iter().map(|n| n.phi).collect(),
        speed: x.iter().map(|v| v.sqrt()).collect(),
        time,
        force,
        active,
    }
}

/// Which limit decides the cell from `x` to `y`.
fn classify(cell: &Cell<'_>, x: f64, y: f64, limits: &Limits) -> Active {
    let f = cell.force(x, y);
    let near = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-7 * scale;
    // The force's own rounding: its inertia term is a difference of two terms of order
    // M x / h, large in the small cells at the ends.
    let span = (limits.max_force - limits.min_force).abs()
        + 1e-6 * cell.to.force_per_moment * cell.a() * x.max(y);
    if near(f, limits.max_force, span) {
        return Active::MaxForce;
    }
    if near(f, limits.min_force, span) {
        return Active::MinForce;
    }
    if let Some(a) = limits.max_accel {
        let u = cell.accel(x, y);
        if near(u, a, a) {
            return Active::MaxAccel;
        }
        if near(u, -a, a) {
            return Active::MaxDecel;
        }
    }
    if cell.to.x_max.is_finite() && near(y, cell.to.x_max, cell.to.x_max) {
        let by_speed = limits.max_speed.is_some_and(|v| near(y, v * v, y));
        return if by_speed {
            Active::MaxSpeed
        } else {
            Active::MaxCableSpeed
        };
    }
    Active::None
}

/// The reason the corridor closes at node `closes` (or the motion stalls there).
fn explain(
    dynamics: &Dynamics,
    nodes: &[Node],
    corridor: &Corridor,
    limits: &Limits,
    closes: usize,
) -> Infeasible {
    let deg = f64::to_degrees;
    let last = nodes.len() - 1;
    // Nothing gets past some angle at all.
    if let Some(i) = corridor.reachable.iter().position(SpeedSet::is_empty) {
        let hold = |n: &Node| n.force_per_moment * n.potential_rate;
        let stop = &nodes[i - 1];
        let reason = match nodes.iter().find(|n| hold(n) > limits.max_force) {
            Some(first) if first.phi <= nodes[i].phi => format!(
                "holding the truss at {:.3} deg needs {:.6} N against the net and gravity, \
                 more than max_force ({} N): no motion gets past {:.3} deg",
                deg(first.phi),
                hold(first),
                limits.max_force,
                deg(stop.phi)
            ),
            _ => format!(
                "no motion within the limits gets past {:.3} deg",
                deg(stop.phi)
            ),
        };
        return Infeasible {
            phi: stop.phi,
            reason,
        };
    }
    let least = corridor.reachable[last].min().map_or(0.0, f64::sqrt);
    if let Some(latch) = limits.latch_speed {
        let release = released_energy(dynamics, nodes);
        let why = match release {
            Some((from, to, joules)) => format!(
                "the net and gravity release {joules:.6} J between {:.3} and {:.3} deg",
                deg(from),
                deg(to)
            ),
            None => {
                let (m0, m1) = (nodes[0].inertia, nodes[last].inertia);
                format!("the inertia changes from {m0:.6} to {m1:.6} kg m^2 over the deployment")
            }
        };
        if least > latch * (1.0 + SET_TOLERANCE) {
            return Infeasible {
                phi: nodes[last].phi,
                reason: format!(
                    "{why}: with force >= {} N the truss reaches {:.3} deg at {:.6} deg/s at \
                     least; latch_speed_deg is {:.6} deg/s",
                    limits.min_force,
                    deg(nodes[last].phi),
                    deg(least),
                    deg(latch)
                ),
            };
        }
        return Infeasible {
            phi: nodes[closes.min(last)].phi,
            reason: format!(
                "{why}: with force >= {} N no motion of finite duration latches at {:.6} deg/s \
                 or less (slower and slower motions approach {:.6} deg/s only as their \
                 duration grows without bound)",
                limits.min_force,
                deg(latch),
                deg(least)
            ),
        };
    }
    Infeasible {
        phi: nodes[closes.min(last)].phi,
        reason: format!(
            "no motion within the limits reaches {:.3} deg in finite time",
            deg(nodes[last].phi)
        ),
    }
}

/// The largest drop of the potential energy `E_c + E_g` along the deployment: `(from,
/// to, energy [J])`, when positive. Where it falls, it speeds up a truss that a cable
/// cannot hold back.
fn released_energy(dynamics: &Dynamics, nodes: &[Node]) -> Option<(f64, f64, f64)> {
    let mut best = (0, 0, 0.0);
    let mut peak = 0;
    let potential: Vec<f64> = nodes.iter().map(|n| dynamics.potential(n.phi)).collect();
    for (j, &e) in potential.iter().enumerate() {
        if e > potential[peak] {
            peak = j;
        }
        if potential[peak] - e > best.2 {
            best = (peak, j, potential[peak] - e);
        }
    }
    let scale = potential.iter().map(|e| e.abs()).fold(0.0, f64::max);
    (best.2 > 1e-12 * scale.max(1e-300)).then(|| (nodes[best.0].phi, nodes[best.1].phi, best.2))
}

#[cfg(test)]
mod tests;
