//! An adaptive, error-controlled Runge-Kutta integrator with dense output and event
//! location, for the one-degree-of-freedom deployment equation (state `[phi, phidot]`).
//!
//! Dormand-Prince 5(4) (FSAL, seven stages), local error estimated by the embedded
//! fourth-order solution and controlled in a mixed absolute/relative RMS norm; step sizes
//! chosen by the standard controller `h_new = h * clamp(0.9 err^(-1/5), 0.2, 5)`. Dense
//! output is Hairer's fourth-order continuous extension, used to locate events (sign
//! changes of user functions) to near round-off by the Illinois variant of regula falsi.
//!
//! ## Reference
//! Dormand & Prince, J. Comput. Appl. Math. 6 (1980); Hairer, Norsett & Wanner, *Solving
//! Ordinary Differential Equations I*, Sect. II.4-II.6 (the `dopri5` code).

/// The state `[phi, phidot]`.
pub type State = [f64; 2];

/// Tolerances and limits of the integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    /// Relative tolerance, > 0. Default 1e-10.
    pub rtol: f64,
    /// Absolute tolerance (rad, rad/s), > 0. Default 1e-12.
    pub atol: f64,
    /// Largest number of steps before giving up. Default 10 million.
    pub max_steps: usize,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            rtol: 1e-10,
            atol: 1e-12,
            max_steps: 10_000_000,
        }
    }
}

/// One accepted step with its continuous extension.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub t0: f64,
    pub h: f64,
    /// Last time the step stands for: `t0 + h`, or the event time where an event cut it.
    pub t_last: f64,
    r: [[f64; 2]; 5],
}

impl Step {
    /// End time of the step.
    pub fn t1(&self) -> f64 {
        self.t0 + self.h
    }
    /// The state at `t` in `[t0, t0 + h]` (fourth-order dense output).
    pub fn at(&self, t: f64) -> State {
        let th = (t - self.t0) / self.h;
        let th1 = 1.0 - th;
        let r = &self.r;
        let f =
            |i: usize| r[0][i] + th * (r[1][i] + th1 * (r[2][i] + th * (r[3][i] + th1 * r[4][i])));
        [f(0), f(1)]
    }
}

const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];
const D: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

/// Why an integration stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stop {
    /// Reached the final time.
    End,
    /// Event `index` fired at time `t` with state `y`.
    Event { index: usize, t: f64, y: State },
}

/// Errors of the integrator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OdeError {
    #[error("step size underflow at t = {t} s: the equation is too stiff or singular there")]
    StepUnderflow { t: f64 },
    #[error("more than {0} steps")]
    TooManySteps(usize),
    #[error("non-finite state at t = {t} s")]
    NonFinite { t: f64 },
    /// The caller's cancellation flag was set.
    #[error("cancelled")]
    Cancelled,
}

/// Integrates `y' = f(t, y)` from `(t0, y0)` towards `t_end`, stopping at the first event:
/// `events(t, y, out)` writes the event functions into `out`, and event `i` fires when
/// `out[i]` goes from > 0 to <= 0 (events start armed only where they are > 0). Every
/// accepted step is passed to `on_step` (for dense sampling).
#[expect(
    clippy::too_many_arguments,
    reason = "an integrator call: system, initial value, span, tolerances, events, sink"
)]
pub fn integrate<F, G, S>(
    f: F,
    t0: f64,
    y0: State,
    t_end: f64,
    h0: f64,
    tol: &Tolerances,
    n_events: usize,
    mut events: G,
    mut on_step: S,
) -> Result<(Stop, f64), OdeError>
where
    F: Fn(f64, &State) -> State,
    G: FnMut(f64, &State, &mut [f64]),
    S: FnMut(&Step),
{
    let mut t = t0;
    let mut y = y0;
    let mut k = [[0.0; 2]; 7];
    k[0] = f(t, &y);
    let span = t_end - t0;
    let mut h = h0.min(span).max(span * 1e-14);
    let mut g_prev = vec![0.0; n_events];
    let mut g_new = vec![0.0; n_events];
    events(t, &y, &mut g_prev);
    let mut armed: Vec<bool> = g_prev.iter().map(|g| *g > 0.0).collect();
    let mut steps = 0;
    while t < t_end {
        steps += 1;
        if steps > tol.max_steps {
            return Err(OdeError::TooManySteps(tol.max_steps));
        }
        let last = t + h >= t_end;
        if last {
            h = t_end - t;
        }
        let y1 = stages(&f, t, &y, h, &mut k);
        let mut err = 0.0;
        for i in 0..2 {
            let e: f64 = (0..7).map(|s| E[s] * k[s][i]).sum::<f64>() * h;
            let sc = tol.atol + tol.rtol * y[i].abs().max(y1[i].abs());
            err += (e / sc) * (e / sc);
        }
        let err = (err / 2.0).sqrt();
        if !err.is_finite() || !y1[0].is_finite() || !y1[1].is_finite() {
            h *= 0.2;
            if h < 1e-14 * t.abs().max(span) {
                return Err(OdeError::NonFinite { t });
            }
            continue;
        }
        if err > 1.0 {
            h *= (0.9 * err.powf(-0.2)).max(0.2);
            if h < 1e-14 * t.abs().max(span) {
                return Err(OdeError::StepUnderflow { t });
            }
            continue;
        }
        // Accepted: dense output coefficients.
        let mut r = [[0.0; 2]; 5];
        for i in 0..2 {
            r[0][i] = y[i];
            r[1][i] = y1[i] - y[i];
            r[2][i] = h * k[0][i] - r[1][i];
            r[3][i] = r[1][i] - h * k[6][i] - r[2][i];
            r[4][i] = h * (0..7).map(|s| D[s] * k[s][i]).sum::<f64>();
        }
        let step = Step {
            t0: t,
            h,
            t_last: t + h,
            r,
        };
        events(t + h, &y1, &mut g_new);
        let mut first: Option<(usize, f64)> = None;
        for i in 0..n_events {
            if armed[i] && g_new[i] <= 0.0 {
                let te = locate(&step, &mut events, i, n_events, g_prev[i]);
                if first.is_none_or(|(_, tf)| te < tf) {
                    first = Some((i, te));
                }
            }
        }
        if let Some((index, te)) = first {
            on_step(&Step { t_last: te, ..step });
            // The state at the event from a full-order step of the exact length rather
            // than from the (lower-order) dense output, so restarts lose no accuracy.
            let mut ke = k;
            let ye = if te > t {
                stages(&f, t, &y, te - t, &mut ke)
            } else {
                y
            };
            return Ok((
                Stop::Event {
                    index,
                    t: te,
                    y: ye,
                },
                te,
            ));
        }
        on_step(&step);
        for i in 0..n_events {
            if g_new[i] > 0.0 {
                armed[i] = true;
            }
        }
        std::mem::swap(&mut g_prev, &mut g_new);
        t += h;
        y = y1;
        k[0] = k[6];
        if last {
            break;
        }
        h *= (0.9 * err.max(1e-10).powf(-0.2)).min(5.0);
    }
    Ok((Stop::End, t))
}

/// The six stages of one Dormand-Prince step from `(t, y)` of length `h` (with `k[0] =
/// f(t, y)` on entry); returns the fifth-order solution and leaves `k[6] = f(t + h, y1)`.
fn stages<F: Fn(f64, &State) -> State>(
    f: &F,
    t: f64,
    y: &State,
    h: f64,
    k: &mut [[f64; 2]; 7],
) -> State {
    for s in 1..7 {
        let mut yi = *y;
        for (j, kj) in k.iter().enumerate().take(s) {
            let a = A[s][j];
            if a != 0.0 {
                yi[0] += h * a * kj[0];
                yi[1] += h * a * kj[1];
            }
        }
        k[s] = f(t + C[s] * h, &yi);
    }
    // Row 7 of A is the fifth-order weights (FSAL): the last stage was evaluated at y1.
    let mut y1 = *y;
    for (j, kj) in k.iter().enumerate().take(6) {
        y1[0] += h * A[6][j] * kj[0];
        y1[1] += h * A[6][j] * kj[1];
    }
    y1
}

/// Root of event `i` inside `step` by the Illinois method on the dense output.
fn locate<G: FnMut(f64, &State, &mut [f64])>(
    step: &Step,
    events: &mut G,
    i: usize,
    n: usize,
    g0: f64,
) -> f64 {
    let mut buf = vec![0.0; n];
    let (mut a, mut b) = (step.t0, step.t1());
    let mut fa = g0;
    events(b, &step.at(b), &mut buf);
    let mut fb = buf[i];
    if fa <= 0.0 {
        return a;
    }
    let mut side = 0;
    for _ in 0..200 {
        if (b - a).abs() <= 4.0 * f64::EPSILON * b.abs().max(1.0) {
            break;
        }
        let c = if fa != fb {
            (a * fb - b * fa) / (fb - fa)
        } else {
            0.5 * (a + b)
        };
        let c = c.clamp(a.min(b), a.max(b));
        events(c, &step.at(c), &mut buf);
        let fc = buf[i];
        if fc > 0.0 {
            a = c;
            fa = fc;
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            b = c;
            fb = fc;
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
        if fc == 0.0 {
            break;
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn harmonic_oscillator_to_tolerance() {
        let tol = Tolerances::default();
        let f = |_t: f64, y: &State| [y[1], -4.0 * y[0]];
        let mut samples = Vec::new();
        let (stop, t) = integrate(
            f,
            0.0,
            [1.0, 0.0],
            10.0,
            0.01,
            &tol,
            0,
            |_, _, _| {},
            |s| samples.push(*s),
        )
        .unwrap();
        assert_eq!(stop, Stop::End);
        assert_eq!(t, 10.0);
        let last = samples.last().unwrap().at(10.0);
        assert!((last[0] - (20.0f64).cos()).abs() < 1e-8);
        // Dense output inside a step is accurate too.
        let s = samples[samples.len() / 2];
        let tm = s.t0 + 0.37 * s.h;
        assert!((s.at(tm)[0] - (2.0 * tm).cos()).abs() < 1e-8);
    }

    #[test]
    fn event_located_precisely() {
        // Free fall from 10 m: y = 10 - 4.9 t^2 reaches 0 at sqrt(10/4.9).
        let g = |_t: f64, y: &State| [y[1], -9.8];
        let (stop, _) = integrate(
            g,
            0.0,
            [10.0, 0.0],
            100.0,
            0.1,
            &Tolerances::default(),
            1,
            |_, y, out| out[0] = y[0],
            |_| {},
        )
        .unwrap();
        match stop {
            Stop::Event { index, t, y } => {
                assert_eq!(index, 0);
                assert!((t - (10.0f64 / 4.9).sqrt()).abs() < 1e-10);
                assert!(y[0].abs() < 1e-9);
            }
            Stop::End => panic!("the ground was not reached"),
        }
    }
}
