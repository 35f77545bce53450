//! What really happens when the predesigned motion needs the cable to push.
//!
//! The motor reels the cable in on schedule, so the truss can never fall behind the
//! schedule `phi_s(t)`, but the cable cannot hold it back either. Two regimes alternate:
//!
//! - **tracking**: `phi = phi_s(t)`, the cable carries the predesigned force, as long as that
//!   force is >= 0;
//! - **slack**: where the required force would be negative the cable goes slack and the
//!   truss runs ahead under gravity, net energy and damping alone (Eq. 30 with `Q_phi = 0`),
//!   integrated by the adaptive Dormand-Prince method of [`super::ode`], until the schedule
//!   catches up (`phi = phi_s(t)` again: the cable snaps taut, bringing the speed to the
//!   schedule's by an impulse if the truss is slower) or the truss latches (`phi` reaches the
//!   end angle, generally earlier than planned and with a speed the plan did not have).
//!
//! A step of the elastic energy (a polynomial not zero at its onset) is crossed with energy
//! conservation: the speed drops (or rises) by the step; a truss too slow to climb it
//! bounces back. This quantifies the paper's remark that "the actual deployment may be
//! faster" (Sect. 4.3).
//!
//! ## Reference
//! Paper Sects. 4.3, 4.4; `docs/model.md`, "Feasibility" and "Actual motion".

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};

use super::dynamics::Dynamics;
use super::elastic::Discontinuity;
use super::motion::Motion;
use super::ode::{self, OdeError, State, Step, Stop, Tolerances};

/// Bounce height [rad] below which a truss pushed against a step of E_c is at rest there:
/// a nanoradian, far below anything the output resolves.
const REST_HEIGHT: f64 = 1e-9;
/// Bounces against one step after which the truss is taken to rest there [-]: a bound on
/// the work of a rattle whose heights shrink too slowly to reach [`REST_HEIGHT`].
const MAX_BOUNCES: usize = 10_000;

/// Lag behind the schedule [rad] at which the cable counts as taut again. The margin arms
/// the catch-up event from the start of a slack phase, where the truss is exactly on
/// schedule, so that round-off there cannot fire it.
const CATCH_UP_MARGIN: f64 = 1e-8;

/// Changes of regime (tracking, slack, a step of E_c crossed) after which the simulation
/// gives up [-]: a guard against a degenerate ping-pong between the regimes.
const MAX_REGIME_CHANGES: usize = 1_000_000;

/// Fewest probes of the schedule over the whole motion when searching for a time [-]: at
/// least as fine as the output grid and never coarser than 1/2000 of the motion, so that
/// short negative dips of the cable force are not stepped over.
const MIN_PROBES: usize = 2001;

/// Bisections that refine a bracketed time at most [-]: more than the 52 halvings that
/// reach adjacent doubles.
const MAX_BISECTIONS: usize = 100;

/// Event of the slack integration: the schedule catches up with the truss.
const CATCH_UP_EVENT: usize = 0;
/// Event of the slack integration: the truss reaches the end angle and latches.
const LATCH_EVENT: usize = 1;
/// First of the slack integration's events for the steps of E_c: `2 + 2k` when the truss
/// crosses step `k` downward, `3 + 2k` upward (an event fires when its function falls
/// through 0).
const FIRST_STEP_EVENT: usize = 2;

/// The actual motion at one output time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActualSample {
    /// phi [rad].
    pub phi: f64,
    /// dphi/dt [rad/s].
    pub phi_dot: f64,
    /// phi - phi_s(t) [rad], >= 0.
    pub lead: f64,
    /// Cable force [N]: the predesigned one while tracking, 0 while slack or latched.
    pub cable_force: f64,
    /// Cable slack (truss ahead of schedule).
    pub slack: bool,
    /// Latched (phi reached the end angle).
    pub latched: bool,
}

/// The cable snapping taut on a truss slower than the schedule.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Snap {
    /// Time [s].
    pub t: f64,
    /// Angle [rad].
    pub phi: f64,
    /// Speed jump phidot_s - phidot [rad/s], >= 0.
    pub speed_jump: f64,
    /// Impulse along the cable [N s].
    pub cable_impulse: f64,
}

/// An interval with the cable slack: when, and the truss's actual angles at its ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlackInterval {
    /// [s].
    pub t_start: f64,
    /// [s].
    pub t_end: f64,
    /// Actual angle where the cable goes slack [rad] (the schedule's, which the truss
    /// tracked until then).
    pub phi_start: f64,
    /// Actual angle where it is taut again, latches or comes to rest against a step of
    /// `E_c` [rad].
    pub phi_end: f64,
}

/// Result of the actual-motion simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct ActualMotion {
    /// One sample per output time.
    pub samples: Vec<ActualSample>,
    /// Latching time [s] (the end of the schedule if the truss never runs ahead).
    pub latch_time: f64,
    /// Angular speed at latching [rad/s].
    pub latch_phi_dot: f64,
    /// Kinetic energy at latching [J].
    pub latch_kinetic_energy: f64,
    /// Largest lead over the schedule [rad], >= 0.
    pub max_lead: f64,
    /// When the lead is largest [s].
    pub max_lead_time: f64,
    /// Intervals with the cable slack.
    pub slack_intervals: Vec<SlackInterval>,
    /// Snaps of the cable.
    pub snaps: Vec<Snap>,
    /// Intervals `(start, end, phi)` in which the truss rests against a step of E_c that
    /// it cannot climb without the cable.
    pub held: Vec<(f64, f64, f64)>,
    /// Accepted integrator steps.
    pub steps: usize,
}

/// Integrates the motion with the cable at a constant `force` [N] (0: slack, Eq. 30 with
/// `Q_phi = 0`; a planned arc along a force limit otherwise) like [`ode::integrate`], but
/// restarts the integrator wherever `phi` crosses a breakpoint of
/// the elastic curve (a table knot, where `E_c''` jumps), so that the method keeps its order
/// there. `events` and `on_step` are as for [`ode::integrate`]; `cancel` is checked at
/// every restart. Steps of `E_c` (its discontinuities) are not breakpoints here: the
/// caller handles them with events of its own.
///
/// # Example
///
/// The paper's truss under gravity, without net or damping, falls from rest at 0.3 rad;
/// when it passes 1.2 rad its kinetic energy is the gravity energy it has lost:
///
/// ```
/// use std::sync::atomic::AtomicBool;
///
/// use meshdeploy_model::actual::integrate_at_force;
/// use meshdeploy_model::dynamics::Dynamics;
/// use meshdeploy_model::elastic::ElasticCurve;
/// use meshdeploy_model::gravity::Gravity;
/// use meshdeploy_model::inertia::{Inertia, Kinetics};
/// use meshdeploy_model::ode::{Stop, Tolerances};
/// use meshdeploy_model::truss::{Truss, TrussParams};
/// use nalgebra::Vector3;
///
/// let truss = Truss::new(TrussParams::paper_18_bay())?;
/// let dynamics = Dynamics {
///     inertia: Inertia::new(&truss, Kinetics::RigidRod),
///     gravity: Gravity::new(&truss, Vector3::new(0.0, -9.8, 0.0)),
///     elastic: ElasticCurve::None,
///     xi: 0.0,
///     diagonals: 1.0,
///     truss,
/// };
/// let passes = |_t: f64, y: &[f64; 2], g: &mut [f64]| g[0] = 1.2 - y[0];
/// let (stop, _) = integrate_at_force(
///     &dynamics, 0.0, 0.0, [0.3, 0.0], 1e3, 1e-2, &Tolerances::default(), 1, passes, |_| {},
///     &AtomicBool::new(false),
/// )
/// .expect("a smooth fall integrates");
/// let Stop::Event { index: 0, y, .. } = stop else { panic!("it passes 1.2 rad: {stop:?}") };
/// let kinetic = 0.5 * dynamics.inertia.eval(y[0]).0 * y[1] * y[1];
/// let lost = dynamics.potential(0.3) - dynamics.potential(y[0]);
/// assert!((kinetic - lost).abs() < 1e-8 * lost, "{kinetic} J against {lost} J");
/// # Ok::<(), meshdeploy_model::ModelError>(())
/// ```
#[expect(clippy::too_many_arguments, reason = "mirrors ode::integrate")]
pub fn integrate_at_force<G, S>(
    d: &Dynamics,
    force: f64,
    t0: f64,
    y0: State,
    t_end: f64,
    h0: f64,
    tol: &Tolerances,
    n_events: usize,
    mut events: G,
    mut on_step: S,
    cancel: &AtomicBool,
) -> Result<(Stop, f64), OdeError>
where
    G: FnMut(f64, &State, &mut [f64]),
    S: FnMut(&Step),
{
    let knots = smooth_knots(d);
    let motion = |_t: f64, y: &State| [y[1], d.acceleration_under(y[0], y[1], force)];
    let (mut t, mut y) = (t0, y0);
    let mut h = h0;
    loop {
        if cancel.load(Ordering::Relaxed) {
            return Err(OdeError::Cancelled);
        }
        let (below, above) = knots_around(&knots, y[0]);
        let mut last_h = h;
        let (stop, t_stop) = ode::integrate(
            motion,
            t,
            y,
            t_end,
            h,
            tol,
            n_events + 2,
            |t, y, g| {
                events(t, y, &mut g[..n_events]);
                g[n_events] = y[0] - below;
                g[n_events + 1] = above - y[0];
            },
            |s| {
                last_h = s.h;
                on_step(s)
            },
        )?;
        match stop {
            Stop::Event {
                index,
                t: t_knot,
                y: y_knot,
            } if index >= n_events => {
                t = t_knot;
                y = y_knot;
                h = last_h;
            }
            other => return Ok((other, t_stop)),
        }
    }
}

/// The breakpoints of the elastic curve where `E_c` is continuous [rad], increasing.
fn smooth_knots(d: &Dynamics) -> Vec<f64> {
    let steps: Vec<f64> = d.elastic.discontinuities().iter().map(|j| j.phi).collect();
    d.elastic
        .breakpoints()
        .into_iter()
        .filter(|k| !steps.contains(k))
        .collect()
}

/// The nearest knots below and above `phi` [rad] (infinite where there is none); a knot
/// `phi` sits on is neither, as the integration starting there must not stop at once.
fn knots_around(knots: &[f64], phi: f64) -> (f64, f64) {
    let below = knots.partition_point(|&k| k < phi);
    let lower = below.checked_sub(1).map_or(f64::NEG_INFINITY, |i| knots[i]);
    let above = knots.partition_point(|&k| k <= phi);
    let upper = knots.get(above).copied().unwrap_or(f64::INFINITY);
    (lower, upper)
}

/// Simulates the actual motion and samples it at `times` [s] (increasing, within the
/// motion). The truss tracks the schedule while the predesigned cable force is
/// non-negative, runs free while the cable is slack, re-engages when the schedule catches
/// up (with a snap if the truss is slower), crosses or rests against the steps of `E_c`,
/// and latches at the end angle. A predesigned force above `-slack_tolerance` [N] counts
/// as non-negative (a planned arc held at zero force is zero only to rounding). `cancel`
/// is checked at every change of regime and every restart of the integrator.
///
/// # Example
///
/// Gravity alone on a very slow schedule: the cable goes slack at once, the truss falls
/// freely from the start angle and latches with the kinetic energy of its fall,
/// `1/2 M(pi/2) w^2 = E_g(phi_s) - E_g(pi/2)`:
///
/// ```
/// use std::sync::atomic::AtomicBool;
///
/// use meshdeploy_model::actual::simulate;
/// use meshdeploy_model::dynamics::Dynamics;
/// use meshdeploy_model::elastic::ElasticCurve;
/// use meshdeploy_model::gravity::Gravity;
/// use meshdeploy_model::inertia::{Inertia, Kinetics};
/// use meshdeploy_model::motion::{Motion, ThreeStage};
/// use meshdeploy_model::ode::Tolerances;
/// use meshdeploy_model::truss::{Truss, TrussParams};
/// use nalgebra::Vector3;
///
/// let truss = Truss::new(TrussParams::paper_18_bay())?;
/// let dynamics = Dynamics {
///     inertia: Inertia::new(&truss, Kinetics::RigidRod),
///     gravity: Gravity::new(&truss, Vector3::new(0.0, -9.8, 0.0)),
///     elastic: ElasticCurve::None,
///     xi: 0.0,
///     diagonals: 1.0,
///     truss,
/// };
/// let motion = Motion::ThreeStage(ThreeStage::new(10_000.0, 1.0, 90.0, 0.2)?);
/// let times: Vec<f64> = (0..=100).map(|i| 100.0 * i as f64).collect();
/// let cancel = AtomicBool::new(false);
/// let actual = simulate(&dynamics, &motion, &times, &Tolerances::default(), 0.0, &cancel)
///     .expect("a free fall integrates");
///
/// let fall = dynamics.gravity.eval(1f64.to_radians()).0
///     - dynamics.gravity.eval(std::f64::consts::FRAC_PI_2).0;
/// assert!((actual.latch_kinetic_energy - fall).abs() < 1e-7 * fall);
/// assert!(actual.latch_time < 1_000.0);
/// assert_eq!(actual.slack_intervals.len(), 1);
/// assert_eq!(actual.samples.len(), times.len());
/// assert!(actual.samples.last().unwrap().latched);
/// # Ok::<(), meshdeploy_model::ModelError>(())
/// ```
pub fn simulate(
    dynamics: &Dynamics,
    motion: &Motion,
    times: &[f64],
    tol: &Tolerances,
    slack_tolerance: f64,
    cancel: &AtomicBool,
) -> Result<ActualMotion, OdeError> {
    let simulation = Simulation {
        dynamics,
        motion,
        times,
        tol,
        slack_tolerance,
        cancel,
        steps: dynamics.elastic.discontinuities(),
    };
    simulation.run()
}

/// The inputs of one simulation of the actual motion.
struct Simulation<'a> {
    /// The equation of motion.
    dynamics: &'a Dynamics,
    /// The schedule `phi_s(t)` the motor reels the cable in on.
    motion: &'a Motion,
    /// Output times [s], increasing.
    times: &'a [f64],
    /// Tolerances of the slack integration.
    tol: &'a Tolerances,
    /// The cable goes slack where the schedule needs a force below `-slack_tolerance` [N]
    /// (a motion held at zero force needs zero only to rounding).
    slack_tolerance: f64,
    /// Set to stop the simulation at its next check.
    cancel: &'a AtomicBool,
    /// The steps of `E_c`.
    steps: Vec<Discontinuity>,
}

/// Whether the cable carries the schedule or is slack.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Regime {
    /// `phi = phi_s(t)`; the cable carries the predesigned force.
    Tracking,
    /// The truss runs free, ahead of the schedule.
    Slack,
}

/// Where the simulation stands between two phases.
#[derive(Debug, Clone, Copy)]
struct Cursor {
    /// Time [s].
    t: f64,
    /// The regime from `t` on.
    regime: Regime,
    /// State `(phi, phidot)` at `t` while slack.
    y: State,
    /// Start of the current slack interval [s].
    slack_start: f64,
    /// Successive bounces against one step of `E_c`.
    bounces: usize,
}

/// The truss reaching the end angle.
#[derive(Debug, Clone, Copy)]
struct Latch {
    /// Time [s].
    t: f64,
    /// Angular speed [rad/s].
    phi_dot: f64,
}

/// What a phase leaves: go on from the cursor, or the motion is over (latched, or tracked
/// to the end of the schedule when `None`).
type Flow = ControlFlow<Option<Latch>>;

impl Simulation<'_> {
    fn run(&self) -> Result<ActualMotion, OdeError> {
        let mut out = self.empty_result();
        let mut cursor = Cursor {
            t: self.motion.t_start(),
            regime: Regime::Tracking,
            y: [0.0, 0.0],
            slack_start: self.motion.t_start(),
            bounces: 0,
        };
        let mut changes = 0usize;
        let latch = loop {
            changes += 1;
            if self.cancel.load(Ordering::Relaxed) {
                return Err(OdeError::Cancelled);
            }
            if changes > MAX_REGIME_CHANGES {
                return Err(OdeError::TooManySteps(changes));
            }
            let flow = match cursor.regime {
                Regime::Tracking => self.track(&mut cursor, &mut out),
                Regime::Slack => self.run_slack(&mut cursor, &mut out)?,
            };
            if let ControlFlow::Break(latch) = flow {
                break latch;
            }
        };
        self.finish(&mut out, latch);
        Ok(out)
    }

    /// The result before anything happens: latching at the end of the schedule.
    fn empty_result(&self) -> ActualMotion {
        let t_end = self.motion.t_end();
        ActualMotion {
            samples: Vec::with_capacity(self.times.len()),
            latch_time: t_end,
            latch_phi_dot: self.motion.eval(t_end).phi_dot,
            latch_kinetic_energy: 0.0,
            max_lead: 0.0,
            max_lead_time: self.motion.t_start(),
            slack_intervals: Vec::new(),
            snaps: Vec::new(),
            held: Vec::new(),
            steps: 0,
        }
    }

    /// Tracks the schedule from the cursor until the cable would have to push (then the
    /// cursor goes slack there) or to the end of the schedule.
    fn track(&self, cursor: &mut Cursor, out: &mut ActualMotion) -> Flow {
        let until = self.next_slack(cursor.t);
        let stop = until.unwrap_or(self.motion.t_end());
        self.fill_tracking(&mut out.samples, stop, until.is_none());
        let Some(t_slack) = until else {
            return ControlFlow::Break(None);
        };
        let state = self.motion.eval(t_slack);
        *cursor = Cursor {
            t: t_slack,
            regime: Regime::Slack,
            y: [state.phi, state.phi_dot],
            slack_start: t_slack,
            bounces: cursor.bounces,
        };
        ControlFlow::Continue(())
    }

    /// Runs free from the cursor to the next event and handles it: the end of the
    /// schedule or the end angle (a latch), the schedule catching up (re-engagement), or a
    /// step of `E_c`.
    fn run_slack(&self, cursor: &mut Cursor, out: &mut ActualMotion) -> Result<Flow, OdeError> {
        let t_end = self.motion.t_end();
        let flow = match self.integrate_slack(cursor, out)? {
            Stop::End => {
                // The schedule ends at the latch angle, so running to its end without a
                // latch event is a latch at t_end.
                let phi_end = self.motion.end_angle();
                out.slack_intervals
                    .push(self.slack_interval(cursor, t_end, phi_end));
                let phi_dot = self.motion.eval(t_end).phi_dot.max(0.0);
                ControlFlow::Break(Some(Latch { t: t_end, phi_dot }))
            }
            Stop::Event {
                index: LATCH_EVENT,
                t,
                y,
            } => {
                out.slack_intervals
                    .push(self.slack_interval(cursor, t, y[0]));
                ControlFlow::Break(Some(Latch { t, phi_dot: y[1] }))
            }
            Stop::Event {
                index: CATCH_UP_EVENT,
                t,
                y,
            } => self.re_engage(t, y, cursor, out),
            Stop::Event { index, t, y } => self.meet_step(index, t, y, cursor, out),
        };
        Ok(flow)
    }

    /// Integrates the free motion from the cursor until an event: the samples of the
    /// output times it passes, the accepted steps and the largest lead go into `out`.
    fn integrate_slack(&self, cursor: &Cursor, out: &mut ActualMotion) -> Result<Stop, OdeError> {
        let motion = self.motion;
        let t_end = motion.t_end();
        let latch_phi = motion.end_angle();
        let steps = &self.steps;
        let events = |t: f64, y: &State, g: &mut [f64]| {
            g[CATCH_UP_EVENT] = y[0] - motion.eval(t).phi + CATCH_UP_MARGIN;
            g[LATCH_EVENT] = latch_phi - y[0];
            for (k, step) in steps.iter().enumerate() {
                g[FIRST_STEP_EVENT + 2 * k] = y[0] - step.phi;
                g[FIRST_STEP_EVENT + 1 + 2 * k] = step.phi - y[0];
            }
        };
        let h0 = ((t_end - motion.t_start()) * 1e-4).max(1e-9);
        let mut sampler = SlackSampler {
            motion,
            times: self.times,
            samples: &mut out.samples,
            max_lead: out.max_lead,
            max_lead_time: out.max_lead_time,
            steps: 0,
        };
        let (stop, _) = integrate_at_force(
            self.dynamics,
            0.0,
            cursor.t,
            cursor.y,
            t_end,
            h0,
            self.tol,
            FIRST_STEP_EVENT + 2 * steps.len(),
            events,
            |step| sampler.observe(step),
            self.cancel,
        )?;
        let (max_lead, max_lead_time, steps) =
            (sampler.max_lead, sampler.max_lead_time, sampler.steps);
        out.steps += steps;
        out.max_lead = max_lead;
        out.max_lead_time = max_lead_time;
        Ok(stop)
    }

    /// The schedule catches up at time `t` with the truss in state `y`: the cable is taut
    /// again, with a snap if the truss is slower than the schedule.
    fn re_engage(&self, t: f64, y: State, cursor: &mut Cursor, out: &mut ActualMotion) -> Flow {
        out.slack_intervals
            .push(self.slack_interval(cursor, t, y[0]));
        let schedule = self.motion.eval(t);
        if y[1] < schedule.phi_dot {
            let (inertia, _) = self.dynamics.inertia.eval(schedule.phi);
            let speed_jump = schedule.phi_dot - y[1];
            out.snaps.push(Snap {
                t,
                phi: schedule.phi,
                speed_jump,
                cable_impulse: inertia * speed_jump * self.dynamics.force_per_moment(schedule.phi),
            });
        }
        cursor.t = t;
        cursor.regime = Regime::Tracking;
        ControlFlow::Continue(())
    }

    /// The truss meets a step of `E_c` (slack event `index`) at time `t` in state `y`: it
    /// crosses with the speed energy conservation leaves it, or bounces back if too slow;
    /// a truss pushed against the step (by gravity, say) rattles with ever smaller bounces
    /// and, once a bounce is below [`REST_HEIGHT`], rests there.
    fn meet_step(
        &self,
        index: usize,
        t: f64,
        y: State,
        cursor: &mut Cursor,
        out: &mut ActualMotion,
    ) -> Flow {
        let dynamics = self.dynamics;
        let step = self.steps[(index - FIRST_STEP_EVENT) / 2];
        let upward = index % 2 == 1;
        let (inertia, _) = dynamics.inertia.eval(step.phi);
        let climb = if upward { step.jump } else { -step.jump };
        let speed_squared = y[1] * y[1] - 2.0 * climb / inertia;
        if speed_squared > 0.0 {
            cursor.bounces = 0;
            cursor.t = t;
            cursor.y = [step.phi, y[1].signum() * speed_squared.sqrt()];
            return ControlFlow::Continue(());
        }
        cursor.bounces += 1;
        let acceleration = dynamics.free_acceleration(step.phi, 0.0);
        let pushed = if upward {
            acceleration > 0.0
        } else {
            acceleration < 0.0
        };
        let height = y[1] * y[1] / (2.0 * acceleration.abs().max(1e-300));
        if pushed && (height < REST_HEIGHT || cursor.bounces > MAX_BOUNCES) {
            self.rest_against_step(t, step.phi, cursor, out)
        } else {
            cursor.t = t;
            cursor.y = [step.phi, -y[1]];
            ControlFlow::Continue(())
        }
    }

    /// The truss rests at the step at `phi` from time `t` until the schedule reaches it and
    /// the cable pulls it over (tracking again), or to the end of the schedule (latched
    /// there at rest).
    fn rest_against_step(
        &self,
        t: f64,
        phi: f64,
        cursor: &mut Cursor,
        out: &mut ActualMotion,
    ) -> Flow {
        let t_end = self.motion.t_end();
        let resume = self.schedule_reaches(t, phi);
        let until = resume.unwrap_or(t_end);
        out.held.push((t, until, phi));
        self.fill_held(&mut out.samples, until, phi);
        out.slack_intervals
            .push(self.slack_interval(cursor, until, phi));
        cursor.bounces = 0;
        match resume {
            Some(t_resume) => {
                cursor.t = t_resume;
                cursor.regime = Regime::Tracking;
                ControlFlow::Continue(())
            }
            None => ControlFlow::Break(Some(Latch {
                t: t_end,
                phi_dot: 0.0,
            })),
        }
    }

    /// Records the latch (if any), samples the latched truss at the remaining output times
    /// and computes the kinetic energy at latching.
    fn finish(&self, out: &mut ActualMotion, latch: Option<Latch>) {
        let latch_phi = self.motion.end_angle();
        if let Some(latch) = latch {
            out.latch_time = latch.t;
            out.latch_phi_dot = latch.phi_dot;
            while let Some(&t) = self.times.get(out.samples.len()) {
                out.samples.push(ActualSample {
                    phi: latch_phi,
                    phi_dot: 0.0,
                    lead: (latch_phi - self.motion.eval(t).phi).max(0.0),
                    cable_force: 0.0,
                    slack: false,
                    latched: true,
                });
            }
        } else if let Some(last) = out.samples.last_mut() {
            last.latched = true;
        }
        let (inertia, _) = self.dynamics.inertia.eval(latch_phi);
        out.latch_kinetic_energy = 0.5 * inertia * out.latch_phi_dot * out.latch_phi_dot;
    }

    /// The slack interval from the cursor's slack start to `t`, where the truss is at
    /// `phi_end`.
    fn slack_interval(&self, cursor: &Cursor, t: f64, phi_end: f64) -> SlackInterval {
        SlackInterval {
            t_start: cursor.slack_start,
            t_end: t,
            phi_start: self.motion.eval(cursor.slack_start).phi,
            phi_end,
        }
    }

    /// The cable force the schedule needs at time `t` [N].
    fn required_force(&self, t: f64) -> f64 {
        let state = self.motion.eval(t);
        self.dynamics
            .forces(state.phi, state.phi_dot, state.phi_ddot)
            .driving_force
    }

    /// First time in `[t, t_end]` where the schedule needs the cable to push.
    fn next_slack(&self, t: f64) -> Option<f64> {
        let pushes = |t: f64| self.required_force(t) < -self.slack_tolerance;
        if pushes(t) {
            return Some(t);
        }
        self.first_time_where(t, pushes)
    }

    /// First time after `from` at which the schedule reaches `phi`.
    fn schedule_reaches(&self, from: f64, phi: f64) -> Option<f64> {
        self.first_time_where(from, |t| self.motion.eval(t).phi >= phi)
    }

    /// First time in `(from, t_end]` where `holds` turns true: bracketed on a grid of at
    /// least [`MIN_PROBES`] points over the motion and refined by bisection, giving the
    /// bracket's upper end.
    fn first_time_where(&self, from: f64, holds: impl Fn(f64) -> bool) -> Option<f64> {
        let t_end = self.motion.t_end();
        let probes = self.times.len().max(MIN_PROBES);
        let dt = (t_end - self.motion.t_start()) / (probes - 1) as f64;
        let mut a = from;
        while a < t_end {
            let b = (a + dt).min(t_end);
            if holds(b) {
                return Some(bisect(a, b, &holds));
            }
            a = b;
        }
        None
    }

    /// Pushes samples of a truss held at `phi` (at rest against a step) up to `until`.
    fn fill_held(&self, samples: &mut Vec<ActualSample>, until: f64, phi: f64) {
        while let Some(&ti) = self.times.get(samples.len()) {
            if ti >= until {
                break;
            }
            samples.push(ActualSample {
                phi,
                phi_dot: 0.0,
                lead: (phi - self.motion.eval(ti).phi).max(0.0),
                cable_force: 0.0,
                slack: true,
                latched: false,
            });
        }
    }

    /// Pushes tracking samples for every output time up to `stop` (inclusive if `last`).
    fn fill_tracking(&self, samples: &mut Vec<ActualSample>, stop: f64, last: bool) {
        while let Some(&ti) = self.times.get(samples.len()) {
            if ti > stop || (!last && ti == stop) {
                break;
            }
            let s = self.motion.eval(ti);
            let f = self.dynamics.forces(s.phi, s.phi_dot, s.phi_ddot);
            samples.push(ActualSample {
                phi: s.phi,
                phi_dot: s.phi_dot,
                lead: 0.0,
                cable_force: f.driving_force.max(0.0),
                slack: false,
                latched: false,
            });
        }
    }
}

/// The upper end of a bracket `(lo, hi]` of the first time where `holds` turns true, after
/// at most [`MAX_BISECTIONS`] halvings (fewer once the bracket is two adjacent doubles).
fn bisect(lo: f64, hi: f64, holds: impl Fn(f64) -> bool) -> f64 {
    let (mut lo, mut hi) = (lo, hi);
    for _ in 0..MAX_BISECTIONS {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if holds(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// Watches the slack integration's steps: samples the output times each step covers and
/// tracks the largest lead over the schedule.
struct SlackSampler<'a> {
    /// The schedule the lead is measured against.
    motion: &'a Motion,
    /// Output times [s], increasing.
    times: &'a [f64],
    /// The samples so far, one per output time already passed.
    samples: &'a mut Vec<ActualSample>,
    /// Largest lead so far [rad] and when [s].
    max_lead: f64,
    max_lead_time: f64,
    /// Accepted steps.
    steps: usize,
}

impl SlackSampler<'_> {
    /// Probes of the dense output inside each step for the largest lead [-].
    const LEAD_PROBES: usize = 8;

    /// Counts an accepted `step`, updates the largest lead from its dense output and
    /// samples the output times it covers.
    fn observe(&mut self, step: &Step) {
        self.steps += 1;
        for k in 0..=Self::LEAD_PROBES {
            let t = step.t0 + (step.t_last - step.t0) * k as f64 / Self::LEAD_PROBES as f64;
            let lead = step.at(t)[0] - self.motion.eval(t).phi;
            if lead > self.max_lead {
                self.max_lead = lead;
                self.max_lead_time = t;
            }
        }
        while let Some(&t) = self.times.get(self.samples.len()) {
            if t > step.t_last {
                break;
            }
            let state = step.at(t.max(step.t0));
            self.samples.push(ActualSample {
                phi: state[0],
                phi_dot: state[1],
                lead: (state[0] - self.motion.eval(t).phi).max(0.0),
                cable_force: 0.0,
                slack: true,
                latched: false,
            });
        }
    }
}
