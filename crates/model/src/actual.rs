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

use std::sync::atomic::{AtomicBool, Ordering};

use super::dynamics::Dynamics;
use super::motion::Motion;
use super::ode::{self, OdeError, State, Step, Stop, Tolerances};

/// Bounce height [rad] below which a truss pushed against a step of E_c is at rest there.
const REST_HEIGHT: f64 = 1e-9;
/// Bounces against one step after which the truss is taken to rest there.
const MAX_BOUNCES: usize = 10_000;

/// Lag behind the schedule [rad] at which the cable counts as taut again.
const CATCH_UP_MARGIN: f64 = 1e-8;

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

/// Result of the actual-motion simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct ActualMotion {
    /// One sample per output time.
    pub samples: Vec<ActualSample>,
    /// Latching time [s].
    pub latch_time: f64,
    /// Angular speed at latching [rad/s].
    pub latch_phi_dot: f64,
    /// Kinetic energy at latching [J].
    pub latch_kinetic_energy: f64,
    /// Largest lead over the schedule [rad] and when.
    pub max_lead: f64,
    pub max_lead_time: f64,
    /// Intervals `(start, end)` [s] with the cable slack.
    pub slack_intervals: Vec<(f64, f64)>,
    /// Snaps of the cable.
    pub snaps: Vec<Snap>,
    /// Intervals `(start, end, phi)` in which the truss rests against a step of E_c that
    /// it cannot climb without the cable.
    pub held: Vec<(f64, f64, f64)>,
    /// Accepted integrator steps.
    pub steps: usize,
}

/// Integrates the free motion (cable slack, Eq. 30 with `Q_phi = 0`) like
/// [`ode::integrate`], but restarts the integrator wherever `phi` crosses a breakpoint of
/// the elastic curve (a table knot, where `E_c''` jumps), so that the method keeps its order
/// there. `events` and `on_step` are as for [`ode::integrate`]; `cancel` is checked at
/// every restart.
#[expect(clippy::too_many_arguments, reason = "mirrors ode::integrate")]
pub fn integrate_free<G, S>(
    d: &Dynamics,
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
    let jumps: Vec<f64> = d.elastic.discontinuities().iter().map(|j| j.phi).collect();
    let knots: Vec<f64> = d
        .elastic
        .breakpoints()
        .into_iter()
        .filter(|k| !jumps.contains(k))
        .collect();
    let f = |_t: f64, y: &State| [y[1], d.free_acceleration(y[0], y[1])];
    let (mut t, mut y) = (t0, y0);
    let mut h = h0;
    loop {
        if cancel.load(Ordering::Relaxed) {
            return Err(OdeError::Cancelled);
        }
        // The knots bracketing phi (a knot phi sits on is not an event of this segment).
        let below = knots.partition_point(|&k| k < y[0]);
        let lo = below.checked_sub(1).map_or(f64::NEG_INFINITY, |i| knots[i]);
        let above = knots.partition_point(|&k| k <= y[0]);
        let hi = knots.get(above).copied().unwrap_or(f64::INFINITY);
        let mut last_h = h;
        let (stop, te) = ode::integrate(
            f,
            t,
            y,
            t_end,
            h,
            tol,
            n_events + 2,
            |t, y, g| {
                events(t, y, &mut g[..n_events]);
                g[n_events] = y[0] - lo;
                g[n_events + 1] = hi - y[0];
            },
            |s| {
                last_h = s.h;
                on_step(s)
            },
        )?;
        match stop {
            Stop::Event {
                index,
                t: tk,
                y: yk,
            } if index >= n_events => {
                t = tk;
                y = yk;
                h = last_h;
            }
            other => return Ok((other, te)),
        }
    }
}

/// Simulates the actual motion and samples it at `times` (increasing, within the motion).
/// `cancel` is checked at every change of regime and every restart of the integrator.
pub fn simulate(
    dynamics: &Dynamics,
    motion: &Motion,
    times: &[f64],
    tol: &Tolerances,
    cancel: &AtomicBool,
) -> Result<ActualMotion, OdeError> {
    let sim = Simulation {
        dynamics,
        motion,
        times,
        tol,
        cancel,
    };
    sim.run()
}

struct Simulation<'a> {
    dynamics: &'a Dynamics,
    motion: &'a Motion,
    times: &'a [f64],
    tol: &'a Tolerances,
    cancel: &'a AtomicBool,
}

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Tracking,
    Slack,
}

impl Simulation<'_> {
    fn moment(&self, t: f64) -> f64 {
        let s = self.motion.eval(t);
        self.dynamics
            .forces(s.phi, s.phi_dot, s.phi_ddot)
            .generalized_moment
    }

    /// First time in `[t, t_end]` where the predesigned moment is negative, bracketed on
    /// the output grid and refined by bisection.
    fn next_slack(&self, t: f64) -> Option<f64> {
        if self.moment(t) < 0.0 {
            return Some(t);
        }
        let t_end = self.motion.t_end();
        // Probe at least as finely as the output grid, and never coarser than 1/2000 of
        // the motion, so that short negative dips are not stepped over.
        let n = self.times.len().max(2001);
        let dt = (t_end - self.motion.t_start()) / (n - 1) as f64;
        let mut a = t;
        while a < t_end {
            let b = (a + dt).min(t_end);
            if self.moment(b) < 0.0 {
                let (mut lo, mut hi) = (a, b);
                for _ in 0..100 {
                    let mid = 0.5 * (lo + hi);
                    if mid <= lo || mid >= hi {
                        break;
                    }
                    if self.moment(mid) < 0.0 {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                return Some(hi);
            }
            a = b;
        }
        None
    }

    fn run(&self) -> Result<ActualMotion, OdeError> {
        let d = self.dynamics;
        let m = self.motion;
        let t_end = m.t_end();
        let latch_phi = m.end_angle();
        let jumps = d.elastic.discontinuities();
        let mut out = ActualMotion {
            samples: Vec::with_capacity(self.times.len()),
            latch_time: t_end,
            latch_phi_dot: m.eval(t_end).phi_dot,
            latch_kinetic_energy: 0.0,
            max_lead: 0.0,
            max_lead_time: m.t_start(),
            slack_intervals: Vec::new(),
            snaps: Vec::new(),
            held: Vec::new(),
            steps: 0,
        };
        let mut t = m.t_start();
        let mut mode = Mode::Tracking;
        let mut y: State = [0.0, 0.0];
        let mut slack_start = t;
        // Guard against a degenerate ping-pong between the regimes.
        let mut switches = 0usize;
        let mut bounces = 0usize;
        let latched = loop {
            switches += 1;
            if self.cancel.load(Ordering::Relaxed) {
                return Err(OdeError::Cancelled);
            }
            if switches > 1_000_000 {
                return Err(OdeError::TooManySteps(switches));
            }
            match mode {
                Mode::Tracking => {
                    let until = self.next_slack(t);
                    let stop = until.unwrap_or(t_end);
                    self.fill_tracking(&mut out.samples, stop, until.is_none());
                    match until {
                        None => break None,
                        Some(ts) => {
                            t = ts;
                            let s = m.eval(t);
                            y = [s.phi, s.phi_dot];
                            slack_start = t;
                            mode = Mode::Slack;
                        }
                    }
                }
                Mode::Slack => {
                    let n_events = 2 + 2 * jumps.len();
                    let events = |t: f64, y: &State, g: &mut [f64]| {
                        // Catch-up, with a 1e-8 rad margin so that the event is armed from
                        // the start and round-off at the start of a slack phase cannot
                        // trigger it.
                        g[0] = y[0] - m.eval(t).phi + CATCH_UP_MARGIN;
                        g[1] = latch_phi - y[0];
                        for (k, j) in jumps.iter().enumerate() {
                            g[2 + 2 * k] = y[0] - j.phi;
                            g[3 + 2 * k] = j.phi - y[0];
                        }
                    };
                    let h0 = ((t_end - m.t_start()) * 1e-4).max(1e-9);
                    let samples = &mut out.samples;
                    let times = self.times;
                    let (mut lead, mut lead_t) = (out.max_lead, out.max_lead_time);
                    let mut steps = 0usize;
                    let on_step = |s: &Step| {
                        steps += 1;
                        // The largest lead: probe the dense output inside the step.
                        for k in 0..=8 {
                            let tk = s.t0 + (s.t_last - s.t0) * k as f64 / 8.0;
                            let l = s.at(tk)[0] - m.eval(tk).phi;
                            if l > lead {
                                lead = l;
                                lead_t = tk;
                            }
                        }
                        while let Some(&ti) = times.get(samples.len()) {
                            if ti > s.t_last {
                                break;
                            }
                            let st = s.at(ti.max(s.t0));
                            samples.push(ActualSample {
                                phi: st[0],
                                phi_dot: st[1],
                                lead: (st[0] - m.eval(ti).phi).max(0.0),
                                cable_force: 0.0,
                                slack: true,
                                latched: false,
                            });
                        }
                    };
                    let (stop, _) = integrate_free(
                        d,
                        t,
                        y,
                        t_end,
                        h0,
                        self.tol,
                        n_events,
                        events,
                        on_step,
                        self.cancel,
                    )?;
                    out.steps += steps;
                    out.max_lead = lead;
                    out.max_lead_time = lead_t;
                    match stop {
                        Stop::End => {
                            // Ran to the end of the schedule without a latch event: the
                            // schedule ends at the latch angle, so this is a latch at t_end.
                            out.slack_intervals.push((slack_start, t_end));
                            let s = m.eval(t_end);
                            break Some((t_end, s.phi_dot.max(0.0)));
                        }
                        Stop::Event {
                            index: 1,
                            t: te,
                            y: ye,
                        } => {
                            out.slack_intervals.push((slack_start, te));
                            break Some((te, ye[1]));
                        }
                        Stop::Event {
                            index: 0,
                            t: te,
                            y: ye,
                        } => {
                            out.slack_intervals.push((slack_start, te));
                            let s = m.eval(te);
                            if ye[1] < s.phi_dot {
                                let (mi, _) = d.inertia.eval(s.phi);
                                let jump = s.phi_dot - ye[1];
                                out.snaps.push(crate::actual::Snap {
                                    t: te,
                                    phi: s.phi,
                                    speed_jump: jump,
                                    cable_impulse: mi * jump * d.force_per_moment(s.phi),
                                });
                            }
                            t = te;
                            mode = Mode::Tracking;
                        }
                        Stop::Event {
                            index,
                            t: te,
                            y: ye,
                        } => {
                            // Crossing a step of E_c: energy-conserving speed change.
                            let j = jumps[(index - 2) / 2];
                            let upward = index % 2 == 1;
                            let (mi, _) = d.inertia.eval(j.phi);
                            let climb = if upward { j.jump } else { -j.jump };
                            let w2 = ye[1] * ye[1] - 2.0 * climb / mi;
                            if w2 > 0.0 {
                                bounces = 0;
                                t = te;
                                y = [j.phi, ye[1].signum() * w2.sqrt()];
                                continue;
                            }
                            // Too slow to climb the step: it bounces back. A truss pushed
                            // against the step (gravity, say) rattles with ever smaller
                            // bounces; once a bounce is below a nanoradian it rests there
                            // until the schedule reaches the step and the cable pulls it
                            // over.
                            bounces += 1;
                            let a = d.free_acceleration(j.phi, 0.0);
                            let pushed = if upward { a > 0.0 } else { a < 0.0 };
                            let height = ye[1] * ye[1] / (2.0 * a.abs().max(1e-300));
                            if pushed && (height < REST_HEIGHT || bounces > MAX_BOUNCES) {
                                let resume = self.schedule_reaches(te, j.phi);
                                let until = resume.unwrap_or(t_end);
                                out.held.push((te, until, j.phi));
                                self.fill_held(&mut out.samples, until, j.phi);
                                out.slack_intervals.push((slack_start, until));
                                bounces = 0;
                                match resume {
                                    Some(tc) => {
                                        t = tc;
                                        mode = Mode::Tracking;
                                    }
                                    None => break Some((t_end, 0.0)),
                                }
                            } else {
                                t = te;
                                y = [j.phi, -ye[1]];
                            }
                        }
                    }
                }
            }
        };
        if let Some((tl, wl)) = latched {
            out.latch_time = tl;
            out.latch_phi_dot = wl;
            // Latched: the truss holds the end angle from here on.
            while let Some(&ti) = self.times.get(out.samples.len()) {
                out.samples.push(ActualSample {
                    phi: latch_phi,
                    phi_dot: 0.0,
                    lead: (latch_phi - m.eval(ti).phi).max(0.0),
                    cable_force: 0.0,
                    slack: false,
                    latched: true,
                });
            }
        } else if let Some(last) = out.samples.last_mut() {
            last.latched = true;
        }
        let (mi, _) = d.inertia.eval(latch_phi);
        out.latch_kinetic_energy = 0.5 * mi * out.latch_phi_dot * out.latch_phi_dot;
        Ok(out)
    }

    /// First time after `from` at which the schedule reaches `phi`.
    fn schedule_reaches(&self, from: f64, phi: f64) -> Option<f64> {
        let m = self.motion;
        let t_end = m.t_end();
        let n = self.times.len().max(2001);
        let dt = (t_end - m.t_start()) / (n - 1) as f64;
        let mut a = from;
        while a < t_end {
            let b = (a + dt).min(t_end);
            if m.eval(b).phi >= phi {
                let (mut lo, mut hi) = (a, b);
                for _ in 0..100 {
                    let mid = 0.5 * (lo + hi);
                    if mid <= lo || mid >= hi {
                        break;
                    }
                    if m.eval(mid).phi >= phi {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                return Some(hi);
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
