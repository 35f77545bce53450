//! Speed over angle: the form of a planned motion.
//!
//! A table of angles `phi_k` and speeds `v_k`; each cell between two nodes is one of
//!
//! - **constant acceleration** `(v_{k+1}^2 - v_k^2) / (2 (phi_{k+1} - phi_k))`, taking
//!   `2 (phi_{k+1} - phi_k) / (v_k + v_{k+1})`: exact for arcs at an acceleration or speed
//!   limit and for the cells a planner chooses freely;
//! - **held at a cable force** `F`: the solution of the equation of motion with the cable at
//!   `F`, integrated from `(phi_k, v_k)` until it reaches `phi_{k+1}` (adaptive
//!   Dormand-Prince with dense output, [`crate::actual::integrate_at_force`]). Its
//!   acceleration at every time is the equation's own at the integrated state, so the
//!   inverse dynamics gives back `F` to rounding everywhere in the cell, not only at its
//!   ends: the arcs of a plan along its force limits. The table's `v_{k+1}` is checked
//!   against the integrated end speed (within [`HELD_SPEED_TOLERANCE`]) and the integrated
//!   one is kept.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use super::{DEG, MotionState};
use crate::actual::integrate_at_force;
use crate::dynamics::Dynamics;
use crate::ode::{Step, Stop, Tolerances};
use crate::{ModelError, check_finite};

/// Relative difference [-] allowed between a held cell's integrated end speed and the
/// table's (of the larger of the cell's two speeds): a table written by the planner agrees
/// to the integrator's tolerance, far inside this.
pub const HELD_SPEED_TOLERANCE: f64 = 1e-6;

/// Largest magnitude of a held cell's force [N].
pub const MAX_FORCE: f64 = 1e12;

/// Largest speed in a table [deg/s].
pub const MAX_SPEED_DEG: f64 = 1e6;

/// A held cell may take at most this many times the duration of the same cell at constant
/// acceleration [-] before the table counts as inconsistent (the truss stalls in it).
const HELD_DURATION_FACTOR: f64 = 100.0;

/// Speed over angle, each cell at constant acceleration or held at a cable force.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseTable {
    /// Angles [rad].
    phi: Vec<f64>,
    /// Speeds [rad/s].
    speed: Vec<f64>,
    /// Time of each node [s], from 0.
    t: Vec<f64>,
    /// The held cells, when there are any.
    held: Option<Held>,
}

/// The cells of a table held at a cable force, with their integrated arcs.
#[derive(Debug, Clone)]
struct Held {
    /// The equation of motion the arcs solve.
    dynamics: Arc<Dynamics>,
    /// Per cell: the cable force [N], `None` at constant acceleration.
    force: Vec<Option<f64>>,
    /// Per cell: the accepted integrator steps of a held cell (empty otherwise), in the
    /// table's time.
    steps: Vec<Vec<Step>>,
}

impl PartialEq for Held {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.dynamics, &other.dynamics)
            && self.force == other.force
            && self.steps == other.steps
    }
}

impl PhaseTable {
    /// `phi_deg` [deg] strictly increasing in (0, 90], at least two; `speed_deg` [deg/s]
    /// finite and >= 0, never zero at two nodes in a row (the cell between would take for
    /// ever). Error paths: `phi_deg[i]`, `speed_deg[i]`, `speed_deg`.
    pub fn new(phi_deg: &[f64], speed_deg: &[f64]) -> Result<Self, ModelError> {
        Self::checked(phi_deg, speed_deg, None)
    }

    /// The table's checks with held cells, those cells standing at constant
    /// acceleration: its angles and speeds before the dynamics that hold them are known.
    /// Error paths as for [`Self::with_forces`] but for a held cell's end speed.
    pub fn checked(
        phi_deg: &[f64],
        speed_deg: &[f64],
        force_n: Option<&[Option<f64>]>,
    ) -> Result<Self, ModelError> {
        check_table(phi_deg, speed_deg, force_n)?;
        Ok(Self::from_radians(
            phi_deg.iter().map(|p| p * DEG).collect(),
            speed_deg.iter().map(|v| v * DEG).collect(),
        ))
    }

    /// A table with held cells: `force_n[k]` [N] is the cable force of the cell from node
    /// `k` to `k + 1`, `None` for constant acceleration; the held cells are integrated on
    /// `dynamics`. Error paths as for [`Self::new`], and `force_n`, `force_n[k]`, and
    /// `speed_deg[k + 1]` where a held cell does not end at the table's speed.
    pub fn with_forces(
        phi_deg: &[f64],
        speed_deg: &[f64],
        force_n: &[Option<f64>],
        dynamics: Arc<Dynamics>,
    ) -> Result<Self, ModelError> {
        check_table(phi_deg, speed_deg, Some(force_n))?;
        Self::held_from_radians(
            phi_deg.iter().map(|p| p * DEG).collect(),
            speed_deg.iter().map(|v| v * DEG).collect(),
            force_n.to_vec(),
            dynamics,
        )
    }

    /// From angles [rad] and speeds [rad/s] already checked, every cell at constant
    /// acceleration.
    pub fn from_radians(phi: Vec<f64>, speed: Vec<f64>) -> Self {
        let mut t = Vec::with_capacity(phi.len());
        t.push(0.0);
        for k in 1..phi.len() {
            t.push(t[k - 1] + uniform_duration(&phi, &speed, k - 1));
        }
        Self {
            phi,
            speed,
            t,
            held: None,
        }
    }

    /// From angles [rad], speeds [rad/s] and cell forces [N] already checked (the
    /// planner's output): the held cells integrated on `dynamics`.
    pub fn held_from_radians(
        phi: Vec<f64>,
        mut speed: Vec<f64>,
        force: Vec<Option<f64>>,
        dynamics: Arc<Dynamics>,
    ) -> Result<Self, ModelError> {
        if force.iter().all(Option::is_none) {
            return Ok(Self::from_radians(phi, speed));
        }
        let n = phi.len();
        let mut t = vec![0.0; n];
        let mut steps = vec![Vec::new(); n - 1];
        for k in 0..n - 1 {
            let Some(f) = force[k] else {
                t[k + 1] = t[k] + uniform_duration(&phi, &speed, k);
                continue;
            };
            let arc = held_arc(
                &dynamics,
                f,
                (phi[k], speed[k], t[k]),
                (phi[k + 1], speed[k + 1]),
            )
            .map_err(|why| ModelError::new(format!("force_n[{k}]"), why))?;
            let scale = speed[k].max(speed[k + 1]);
            if (arc.speed - speed[k + 1]).abs() > HELD_SPEED_TOLERANCE * scale {
                return Err(ModelError::new(
                    format!("speed_deg[{}]", k + 1),
                    format!(
                        "is {} deg/s, but the cell held at force_n[{k}] = {f} N from {} deg/s \
                         at {} deg reaches {} deg at {} deg/s",
                        speed[k + 1] / DEG,
                        speed[k] / DEG,
                        phi[k] / DEG,
                        phi[k + 1] / DEG,
                        arc.speed / DEG
                    ),
                ));
            }
            speed[k + 1] = arc.speed;
            t[k + 1] = arc.t;
            steps[k] = arc.steps;
        }
        Ok(Self {
            phi,
            speed,
            t,
            held: Some(Held {
                dynamics,
                force,
                steps,
            }),
        })
    }

    /// Node angles [rad].
    pub fn angles(&self) -> &[f64] {
        &self.phi
    }

    /// Node speeds [rad/s] (a held cell's end speed as integrated).
    pub fn speeds(&self) -> &[f64] {
        &self.speed
    }

    /// Node times [s].
    pub fn times(&self) -> &[f64] {
        &self.t
    }

    /// The cable force of each cell [N] (`None` at constant acceleration); `None` when no
    /// cell is held.
    pub fn forces(&self) -> Option<&[Option<f64>]> {
        self.held.as_ref().map(|h| h.force.as_slice())
    }

    /// The times [s] at which the motion passes the angles `phi` [rad] (clamped to the
    /// table's).
    pub fn times_at(&self, phi: &[f64]) -> Vec<f64> {
        phi.iter().map(|&p| self.time_at(p)).collect()
    }

    fn time_at(&self, p: f64) -> f64 {
        let n = self.phi.len();
        if p <= self.phi[0] {
            return 0.0;
        }
        if p >= self.phi[n - 1] {
            return self.t_end();
        }
        let k = self.phi.partition_point(|&x| x <= p).clamp(1, n - 1) - 1;
        if let Some(held) = &self.held
            && held.force[k].is_some()
        {
            return passing(&held.steps[k], p).0;
        }
        // phi_k + v0 tau + u tau^2 / 2 = p, without cancellation.
        let (v0, v1) = (self.speed[k], self.speed[k + 1]);
        let d = p - self.phi[k];
        let u = (v1 * v1 - v0 * v0) / (2.0 * (self.phi[k + 1] - self.phi[k]));
        let root = (v0 * v0 + 2.0 * u * d).max(0.0).sqrt();
        self.t[k] + 2.0 * d / (v0 + root)
    }

    pub(super) fn start_angle(&self) -> f64 {
        self.phi[0]
    }

    pub(super) fn end_angle(&self) -> f64 {
        self.phi[self.phi.len() - 1]
    }

    pub(super) fn t_end(&self) -> f64 {
        self.t[self.t.len() - 1]
    }

    /// The node times and, in held cells, the integrator's step boundaries [s].
    pub(super) fn breakpoints(&self) -> Vec<f64> {
        let mut out = self.t.clone();
        if let Some(held) = &self.held {
            out.extend(held.steps.iter().flatten().skip(1).map(|s| s.t0));
            out.sort_by(f64::total_cmp);
        }
        out
    }

    pub fn eval(&self, t: f64) -> MotionState {
        let n = self.t.len();
        let t = t.clamp(0.0, self.t[n - 1]);
        let k = (self.t.partition_point(|&x| x <= t).clamp(1, n - 1)) - 1;
        if let Some(held) = &self.held
            && let Some(f) = held.force[k]
        {
            let steps = &held.steps[k];
            let j = steps.partition_point(|s| s.t0 <= t).clamp(1, steps.len()) - 1;
            let step = &steps[j];
            let [phi, phi_dot] = step.at(t.min(step.t_last));
            return MotionState {
                phi,
                phi_dot,
                phi_ddot: held.dynamics.acceleration_under(phi, phi_dot, f),
            };
        }
        let (v0, v1) = (self.speed[k], self.speed[k + 1]);
        let u = (v1 * v1 - v0 * v0) / (2.0 * (self.phi[k + 1] - self.phi[k]));
        let tau = t - self.t[k];
        MotionState {
            phi: self.phi[k] + v0 * tau + 0.5 * u * tau * tau,
            phi_dot: v0 + u * tau,
            phi_ddot: u,
        }
    }
}

/// Where the held arc of `steps` passes the angle `phi` (clamped to the arc): the time
/// [s] and the speed [rad/s] there, bisected on the dense output to adjacent doubles.
pub(crate) fn passing(steps: &[Step], phi: f64) -> (f64, f64) {
    let j = steps
        .partition_point(|s| s.at(s.t0)[0] <= phi)
        .clamp(1, steps.len())
        - 1;
    let step = &steps[j];
    let (mut lo, mut hi) = (step.t0, step.t_last);
    if step.at(hi)[0] <= phi {
        return (hi, step.at(hi)[1]);
    }
    loop {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if step.at(mid)[0] < phi {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (hi, step.at(hi)[1])
}

/// The duration of cell `k` at constant acceleration [s].
fn uniform_duration(phi: &[f64], speed: &[f64], k: usize) -> f64 {
    2.0 * (phi[k + 1] - phi[k]) / (speed[k + 1] + speed[k])
}

/// A held cell integrated to its end.
pub(crate) struct HeldArc {
    /// Time at the end [s].
    pub t: f64,
    /// Speed at the end [rad/s].
    pub speed: f64,
    /// The accepted steps, the last one cut at the end.
    pub steps: Vec<Step>,
}

/// Integrates the motion with the cable at `force` from `(phi, speed, t)` [rad, rad/s, s]
/// until it reaches `phi_to`, where it is expected at about `speed_to` [rad/s]; the error
/// says why it does not get there.
pub(crate) fn held_arc(
    dynamics: &Dynamics,
    force: f64,
    (phi, speed, t): (f64, f64, f64),
    (phi_to, speed_to): (f64, f64),
) -> Result<HeldArc, String> {
    // The cell's duration at constant acceleration bounds its first step and its length.
    let estimate = 2.0 * (phi_to - phi) / (speed + speed_to);
    if !(estimate.is_finite() && estimate > 0.0) {
        return Err(format!(
            "the cell from {} to {} deg at {} and {} deg/s has no finite duration",
            phi / DEG,
            phi_to / DEG,
            speed / DEG,
            speed_to / DEG
        ));
    }
    let mut steps = Vec::new();
    let arrive = |_t: f64, y: &[f64; 2], g: &mut [f64]| {
        g[0] = phi_to - y[0];
        g[1] = y[1];
    };
    let (stop, _) = integrate_at_force(
        dynamics,
        force,
        t,
        [phi, speed],
        t + HELD_DURATION_FACTOR * estimate,
        1e-3 * estimate,
        &Tolerances::default(),
        2,
        arrive,
        |s| steps.push(*s),
        &AtomicBool::new(false),
    )
    .map_err(|e| format!("the arc from {} deg does not integrate: {e}", phi / DEG))?;
    match stop {
        Stop::Event { index: 0, t, y } => Ok(HeldArc {
            t,
            speed: y[1],
            steps,
        }),
        Stop::Event { y, .. } => Err(format!(
            "the truss comes to rest at {} deg before {} deg with the cable at {force} N",
            y[0] / DEG,
            phi_to / DEG
        )),
        Stop::End => Err(format!(
            "the arc from {} deg does not reach {} deg with the cable at {force} N within \
             {HELD_DURATION_FACTOR} times the cell's duration at constant acceleration \
             ({estimate} s): the table's speeds do not fit the force",
            phi / DEG,
            phi_to / DEG
        )),
    }
}

/// Checks a table given in degrees, with its cell forces when it has any.
fn check_table(
    phi_deg: &[f64],
    speed_deg: &[f64],
    force_n: Option<&[Option<f64>]>,
) -> Result<(), ModelError> {
    if phi_deg.len() < 2 {
        return Err(ModelError::new("phi_deg", "needs at least two angles"));
    }
    if speed_deg.len() != phi_deg.len() {
        return Err(ModelError::new(
            "speed_deg",
            format!(
                "has {} speeds for {} angles",
                speed_deg.len(),
                phi_deg.len()
            ),
        ));
    }
    check_finite("phi_deg", phi_deg)?;
    check_finite("speed_deg", speed_deg)?;
    if let Some(force) = force_n {
        if force.len() != phi_deg.len() - 1 {
            return Err(ModelError::new(
                "force_n",
                format!(
                    "has {} forces for {} cells (one per cell between two angles)",
                    force.len(),
                    phi_deg.len() - 1
                ),
            ));
        }
        if let Some(k) = force
            .iter()
            .position(|f| f.is_some_and(|f| !(-MAX_FORCE..=MAX_FORCE).contains(&f)))
        {
            return Err(ModelError::new(
                format!("force_n[{k}]"),
                format!("must be a force from -{MAX_FORCE} to {MAX_FORCE} N, or null"),
            ));
        }
    }
    let held = |k: usize| force_n.is_some_and(|f| f[k].is_some());
    for (i, &p) in phi_deg.iter().enumerate() {
        if p <= 0.0 || p > 90.0 {
            return Err(ModelError::new(
                format!("phi_deg[{i}]"),
                format!("must be in (0, 90] deg, got {p}"),
            ));
        }
        if i > 0 && p <= phi_deg[i - 1] {
            return Err(ModelError::new(
                format!("phi_deg[{i}]"),
                format!(
                    "angles must be strictly increasing, got {p} after {}",
                    phi_deg[i - 1]
                ),
            ));
        }
    }
    for (i, &v) in speed_deg.iter().enumerate() {
        if !(0.0..=MAX_SPEED_DEG).contains(&v) {
            return Err(ModelError::new(
                format!("speed_deg[{i}]"),
                format!("must be a speed from 0 to {MAX_SPEED_DEG} deg/s, got {v}"),
            ));
        }
        if i > 0 && v == 0.0 && speed_deg[i - 1] == 0.0 && !held(i - 1) {
            return Err(ModelError::new(
                format!("speed_deg[{i}]"),
                "is zero after a zero speed: the cell between would take for ever",
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_dynamics(xi: f64) -> Arc<Dynamics> {
        Arc::new(crate::dynamics::paper_truss_dynamics(xi))
    }

    /// Without damping, net or gravity a cable at force `F` does the work `F` times the
    /// cable reeled in: `1/2 M(phi_1) v_1^2 = 1/2 M(phi_0) v_0^2 + F (L_d(phi_0) -
    /// L_d(phi_1))`. A held cell ends at that speed, its inverse dynamics gives back `F`
    /// at every time, and the node times match the cell's own.
    #[test]
    fn a_held_cell_does_the_work_of_its_force() {
        let d = paper_dynamics(0.0);
        let (f, phi0, phi1, v0) = (2.0, 10f64.to_radians(), 60f64.to_radians(), 0.01);
        let energy = |phi: f64, v: f64| 0.5 * d.inertia.eval(phi).0 * v * v;
        let work = f * (d.truss.diagonal_length(phi0) - d.truss.diagonal_length(phi1));
        let v1 = ((energy(phi0, v0) + work) / (0.5 * d.inertia.eval(phi1).0)).sqrt();
        let table = PhaseTable::with_forces(
            &[10.0, 60.0, 70.0],
            &[v0 / DEG, v1 / DEG, v1 / DEG],
            &[Some(f), None],
            Arc::clone(&d),
        )
        .expect("a consistent table");
        assert!(
            (table.speeds()[1] - v1).abs() < 1e-9 * v1,
            "{} against {v1}",
            table.speeds()[1]
        );
        let t1 = table.times()[1];
        for i in 0..200 {
            let s = table.eval(t1 * i as f64 / 200.0);
            let force = d.forces(s.phi, s.phi_dot, s.phi_ddot).driving_force;
            assert!((force - f).abs() < 1e-12 * f, "{force} N at step {i}");
        }
        // The time at an angle inverts the angle at a time.
        let t = t1 * 0.37;
        let phi = table.eval(t).phi;
        assert!((table.times_at(&[phi])[0] - t).abs() < 1e-9 * t1);
        // After the held cell, constant acceleration (here none) from its end speed.
        let s = table.eval(table.times()[2]);
        assert!((s.phi - 70f64.to_radians()).abs() < 1e-12 && s.phi_ddot.abs() < 1e-9);
    }

    #[test]
    fn inconsistent_held_cells_name_their_field() {
        let d = paper_dynamics(1.0);
        let path = |phi: &[f64], v: &[f64], f: &[Option<f64>]| {
            PhaseTable::with_forces(phi, v, f, Arc::clone(&d))
                .unwrap_err()
                .path
        };
        assert_eq!(path(&[1.0, 2.0], &[0.0, 1.0], &[]), "force_n");
        assert_eq!(
            path(&[1.0, 2.0], &[0.0, 1.0], &[Some(f64::NAN)]),
            "force_n[0]"
        );
        // Far too slow for 2 N.
        assert_eq!(
            path(&[1.0, 2.0, 3.0], &[0.0, 1e-3, 1e-3], &[Some(2.0), None]),
            "speed_deg[1]"
        );
        // No force: the damped truss stops before the cell's end.
        assert_eq!(path(&[10.0, 80.0], &[0.1, 0.1], &[Some(0.0)]), "force_n[0]");
    }
}
