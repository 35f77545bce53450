//! Predesigned deployment motions `phi(t)` with `phidot`, `phiddot` (Sect. 4.1, Eq. 32).
//!
//! - [`ThreeStage`]: the paper's Eq. 32 generalised. Over a ramp of length
//!   `tau = ramp_fraction * T` the speed follows the quintic smoothstep
//!   `S(s) = 10 s^3 - 15 s^4 + 6 s^5`, then stays at the cruise speed
//!   `v = (phi_end - phi_start) / (T - tau)`, then ramps down symmetrically; speed and
//!   acceleration are continuous and the truss starts and latches at rest. With
//!   `ramp_fraction = 0.2` this is Eq. 32 exactly (`phi_0 = -v`).
//! - [`Spline`]: a C2 cubic spline through a table `(t_k, phi_k)`; each end natural
//!   (`phiddot = 0`) or at a given speed (at rest: `phidot = 0`).
//! - [`PhaseTable`]: speed over angle, `phidot(phi_k)`, each cell at constant acceleration
//!   or held at a cable force (the equation of motion integrated along it): the form of a
//!   planned motion ([`crate::plan`]), which switches between limits (bang-bang) where a
//!   smooth spline in time could not follow.
//!
//! ## Reference
//! Paper Eq. 32; `docs/model.md`, "Predesigned motion".

pub(crate) mod phase;

pub use phase::PhaseTable;

use super::{ModelError, check_finite};

/// The motion's state at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    /// phi [rad].
    pub phi: f64,
    /// dphi/dt [rad/s].
    pub phi_dot: f64,
    /// d2phi/dt2 [rad/s^2].
    pub phi_ddot: f64,
}

/// Eq. 32 generalised.
#[derive(Debug, Clone, PartialEq)]
pub struct ThreeStage {
    duration: f64,
    phi_start: f64,
    phi_end: f64,
    tau: f64,
    speed: f64,
}

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Range of a motion's duration [s]: a millisecond to some thirty years.
pub const DURATION_RANGE: (f64, f64) = (1e-3, 1e9);

/// Largest magnitude of a tabulated time [s].
pub const MAX_TIME: f64 = 1e9;

impl ThreeStage {
    /// `duration` [s] > 0; angles [deg] with `0 < start < end <= 90`; `0 < ramp_fraction <=
    /// 0.5`. Error paths: `duration`, `start_deg`, `end_deg`, `ramp_fraction`.
    pub fn new(
        duration: f64,
        start_deg: f64,
        end_deg: f64,
        ramp_fraction: f64,
    ) -> Result<Self, ModelError> {
        let (shortest, longest) = DURATION_RANGE;
        if !(shortest..=longest).contains(&duration) {
            return Err(ModelError::new(
                "duration",
                format!("must be a time from {shortest} to {longest} s, got {duration:?}"),
            ));
        }
        if !start_deg.is_finite() || start_deg <= 0.0 {
            return Err(ModelError::new(
                "start_deg",
                format!("must be > 0 deg (the driving force is singular at 0), got {start_deg}"),
            ));
        }
        if !end_deg.is_finite() || end_deg > 90.0 {
            return Err(ModelError::new(
                "end_deg",
                format!("must be <= 90 deg (the deployed angle), got {end_deg}"),
            ));
        }
        if start_deg >= end_deg {
            return Err(ModelError::new(
                "start_deg",
                format!("must be below end_deg ({end_deg}), got {start_deg}"),
            ));
        }
        if !ramp_fraction.is_finite() || ramp_fraction <= 0.0 || ramp_fraction > 0.5 {
            return Err(ModelError::new(
                "ramp_fraction",
                format!("must be in (0, 0.5], got {ramp_fraction}"),
            ));
        }
        let tau = ramp_fraction * duration;
        let (phi_start, phi_end) = (start_deg * DEG, end_deg * DEG);
        Ok(Self {
            duration,
            phi_start,
            phi_end,
            tau,
            speed: (phi_end - phi_start) / (duration - tau),
        })
    }

    /// Cruise speed v [rad/s] (the paper's `-phi_0`).
    pub fn cruise_speed(&self) -> f64 {
        self.speed
    }

    pub fn eval(&self, t: f64) -> MotionState {
        let t = t.clamp(0.0, self.duration);
        let (v, tau) = (self.speed, self.tau);
        // S(s), its integral I(s) and derivative S'(s).
        let smooth = |s: f64| {
            let s2 = s * s;
            let s3 = s2 * s;
            (
                s3 * (10.0 - 15.0 * s + 6.0 * s2),
                s2 * s2 * (2.5 - 3.0 * s + s2),
                s2 * (30.0 - 60.0 * s + 30.0 * s2),
            )
        };
        if t < tau {
            let (sv, si, sd) = smooth(t / tau);
            MotionState {
                phi: self.phi_start + v * tau * si,
                phi_dot: v * sv,
                phi_ddot: v * sd / tau,
            }
        } else if t < self.duration - tau {
            MotionState {
                phi: self.phi_start + v * (t - 0.5 * tau),
                phi_dot: v,
                phi_ddot: 0.0,
            }
        } else {
            let u = (t - (self.duration - tau)) / tau;
            let (sv, si, sd) = smooth(u);
            MotionState {
                phi: self.phi_start + v * (self.duration - 1.5 * tau) + v * tau * (u - si),
                phi_dot: v * (1.0 - sv),
                phi_ddot: -v * sd / tau,
            }
        }
    }
}

/// A C2 cubic spline motion through tabulated angles.
#[derive(Debug, Clone, PartialEq)]
pub struct Spline {
    t: Vec<f64>,
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
}

impl Spline {
    /// `t` [s] strictly increasing (>= 2 points), `phi_deg` [deg] in (0, 90]; `start` and
    /// `end` are the end conditions. Error paths: `t[i]`, `phi_deg[i]`, `phi_deg`.
    pub fn new(
        t: Vec<f64>,
        phi_deg: Vec<f64>,
        start: SplineEnd,
        end: SplineEnd,
    ) -> Result<Self, ModelError> {
        if t.len() < 2 {
            return Err(ModelError::new("t", "needs at least two times"));
        }
        if phi_deg.len() != t.len() {
            return Err(ModelError::new(
                "phi_deg",
                format!("has {} angles for {} times", phi_deg.len(), t.len()),
            ));
        }
        check_finite("t", &t)?;
        check_finite("phi_deg", &phi_deg)?;
        if let Some(i) = t.iter().position(|v| v.abs() > MAX_TIME) {
            return Err(ModelError::new(
                format!("t[{i}]"),
                format!(
                    "must be a time from -{MAX_TIME} to {MAX_TIME} s, got {:?}",
                    t[i]
                ),
            ));
        }
        let span = t[t.len() - 1] - t[0];
        if span < DURATION_RANGE.0 {
            return Err(ModelError::new(
                "t",
                format!(
                    "spans {span:?} s; a motion takes at least {} s",
                    DURATION_RANGE.0
                ),
            ));
        }
        if let Some(i) = t.windows(2).position(|w| w[1] <= w[0]) {
            return Err(ModelError::new(
                format!("t[{}]", i + 1),
                format!(
                    "times must be strictly increasing, got {} after {}",
                    t[i + 1],
                    t[i]
                ),
            ));
        }
        for (i, &p) in phi_deg.iter().enumerate() {
            if p <= 0.0 || p > 90.0 {
                return Err(ModelError::new(
                    format!("phi_deg[{i}]"),
                    format!("must be in (0, 90] deg, got {p}"),
                ));
            }
        }
        let y: Vec<f64> = phi_deg.iter().map(|p| p * DEG).collect();
        let m = second_derivatives(&t, &y, start, end);
        let s = Self { t, y, m };
        let (lo, hi) = s.angle_range();
        if lo <= 0.0 || hi > 90.0 * DEG + 1e-12 {
            return Err(ModelError::new(
                "phi_deg",
                format!(
                    "the fitted spline leaves (0, 90] deg (it spans {:.4} to {:.4} deg): add \
                     points or use \"ends\": \"rest\"",
                    lo / DEG,
                    hi / DEG
                ),
            ));
        }
        Ok(s)
    }

    fn interval(&self, t: f64) -> usize {
        let n = self.t.len();
        (self.t.partition_point(|&x| x <= t).clamp(1, n - 1)) - 1
    }

    pub fn eval(&self, t: f64) -> MotionState {
        let n = self.t.len();
        let t = t.clamp(self.t[0], self.t[n - 1]);
        let i = self.interval(t);
        let h = self.t[i + 1] - self.t[i];
        let (a, b) = (self.t[i + 1] - t, t - self.t[i]);
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        let c0 = self.y[i] / h - m0 * h / 6.0;
        let c1 = self.y[i + 1] / h - m1 * h / 6.0;
        MotionState {
            phi: m0 * a * a * a / (6.0 * h) + m1 * b * b * b / (6.0 * h) + c0 * a + c1 * b,
            phi_dot: -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) - c0 + c1,
            phi_ddot: (m0 * a + m1 * b) / h,
        }
    }

    /// Least and greatest angle of the spline, exactly (knots and interior extrema).
    pub fn angle_range(&self) -> (f64, f64) {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..self.t.len() - 1 {
            let h = self.t[i + 1] - self.t[i];
            let (m0, m1) = (self.m[i], self.m[i + 1]);
            // phidot as a quadratic in x = t - t_i: qa x^2 + qb x + qc.
            let qa = (m1 - m0) / (2.0 * h);
            let qb = m0;
            let qc = -m0 * h / 2.0 + (self.y[i + 1] - self.y[i]) / h - (m1 - m0) * h / 6.0;
            let mut xs = vec![0.0, h];
            if qa.abs() > 1e-300 {
                let disc = qb * qb - 4.0 * qa * qc;
                if disc >= 0.0 {
                    let r = disc.sqrt();
                    xs.push((-qb + r) / (2.0 * qa));
                    xs.push((-qb - r) / (2.0 * qa));
                }
            } else if qb.abs() > 1e-300 {
                xs.push(-qc / qb);
            }
            for x in xs.into_iter().filter(|x| (0.0..=h).contains(x)) {
                let p = self.eval(self.t[i] + x).phi;
                lo = lo.min(p);
                hi = hi.max(p);
            }
        }
        (lo, hi)
    }
}

/// The condition at one end of a [`Spline`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SplineEnd {
    /// `phiddot = 0` there.
    Natural,
    /// `phidot` given there [rad/s] (0: at rest).
    Speed(f64),
}

/// Second derivatives of the interpolating cubic spline (tridiagonal system, Thomas).
fn second_derivatives(t: &[f64], y: &[f64], start: SplineEnd, end: SplineEnd) -> Vec<f64> {
    let n = t.len();
    let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let slope: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    // Rows: sub[i] m[i-1] + diag[i] m[i] + sup[i] m[i+1] = rhs[i].
    let mut sub = vec![0.0; n];
    let mut diag = vec![1.0; n];
    let mut sup = vec![0.0; n];
    let mut rhs = vec![0.0; n];
    for i in 1..n - 1 {
        sub[i] = h[i - 1];
        diag[i] = 2.0 * (h[i - 1] + h[i]);
        sup[i] = h[i];
        rhs[i] = 6.0 * (slope[i] - slope[i - 1]);
    }
    // A given end speed: the spline's slope there, 2 h m_0 + h m_1 = 6 (slope_0 - v_0) at
    // the start and h m_{n-2} + 2 h m_{n-1} = 6 (v_n - slope_{n-2}) at the end.
    if let SplineEnd::Speed(v) = start {
        diag[0] = 2.0 * h[0];
        sup[0] = h[0];
        rhs[0] = 6.0 * (slope[0] - v);
    }
    if let SplineEnd::Speed(v) = end {
        sub[n - 1] = h[n - 2];
        diag[n - 1] = 2.0 * h[n - 2];
        rhs[n - 1] = 6.0 * (v - slope[n - 2]);
    }
    // Forward sweep (diagonally dominant: no pivoting needed).
    for i in 1..n {
        let w = sub[i] / diag[i - 1];
        diag[i] -= w * sup[i - 1];
        rhs[i] -= w * rhs[i - 1];
    }
    let mut m = vec![0.0; n];
    m[n - 1] = rhs[n - 1] / diag[n - 1];
    for i in (0..n - 1).rev() {
        m[i] = (rhs[i] - sup[i] * m[i + 1]) / diag[i];
    }
    m
}

/// A predesigned motion.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    ThreeStage(ThreeStage),
    Spline(Spline),
    Phase(PhaseTable),
}

impl Motion {
    #[inline]
    pub fn eval(&self, t: f64) -> MotionState {
        match self {
            Self::ThreeStage(m) => m.eval(t),
            Self::Spline(m) => m.eval(t),
            Self::Phase(m) => m.eval(t),
        }
    }
    /// First time [s].
    pub fn t_start(&self) -> f64 {
        match self {
            Self::ThreeStage(_) => 0.0,
            Self::Spline(s) => s.t[0],
            Self::Phase(_) => 0.0,
        }
    }
    /// Last time [s].
    pub fn t_end(&self) -> f64 {
        match self {
            Self::ThreeStage(m) => m.duration,
            Self::Spline(s) => s.t[s.t.len() - 1],
            Self::Phase(p) => p.t_end(),
        }
    }
    /// The latching angle: where the motion ends [rad].
    pub fn end_angle(&self) -> f64 {
        match self {
            Self::ThreeStage(m) => m.phi_end,
            Self::Spline(s) => s.y[s.y.len() - 1],
            Self::Phase(p) => p.end_angle(),
        }
    }
    /// Least and greatest angle the motion visits [rad].
    pub fn angle_range(&self) -> (f64, f64) {
        match self {
            Self::ThreeStage(m) => (m.phi_start, m.phi_end),
            Self::Spline(s) => s.angle_range(),
            Self::Phase(p) => (p.start_angle(), p.end_angle()),
        }
    }
    /// Times where the motion's jerk jumps (stage boundaries, spline knots) [s].
    pub fn breakpoints(&self) -> Vec<f64> {
        match self {
            Self::ThreeStage(m) => vec![m.tau, m.duration - m.tau],
            Self::Spline(s) => s.t.clone(),
            Self::Phase(p) => p.breakpoints(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_stage_is_eq_32_for_the_paper() {
        let tt = 10_000.0;
        let m = ThreeStage::new(tt, 1.0, 90.0, 0.2).unwrap();
        let phi_s = std::f64::consts::PI / 180.0;
        let phi0 = -5.0 * std::f64::consts::PI / (8.0 * tt) + 5.0 * phi_s / (4.0 * tt);
        let t5 = tt / 5.0;
        let eq32 = |t: f64| {
            if t < t5 {
                -phi0
                    * (2.5 * t.powi(4) / t5.powi(3) - 3.0 * t.powi(5) / t5.powi(4)
                        + t.powi(6) / t5.powi(5))
                    + phi_s
            } else if t < 4.0 * t5 {
                -phi0 * t + tt * phi0 / 10.0 + phi_s
            } else {
                let u = t - 4.0 * t5;
                -phi0 * t
                    + phi0
                        * (2.5 * u.powi(4) / t5.powi(3) - 3.0 * u.powi(5) / t5.powi(4)
                            + u.powi(6) / t5.powi(5))
                    + tt * phi0 / 10.0
                    + phi_s
            }
        };
        for i in 0..=200 {
            let t = tt * i as f64 / 200.0;
            assert!((m.eval(t).phi - eq32(t)).abs() < 1e-12, "t = {t}");
        }
        assert!((m.eval(tt).phi - std::f64::consts::FRAC_PI_2).abs() < 1e-14);
        assert!(m.eval(tt).phi_dot.abs() < 1e-18 && m.eval(0.0).phi_dot == 0.0);
        assert!((m.cruise_speed() + phi0).abs() < 1e-18);
    }

    #[test]
    fn three_stage_derivatives_match_finite_differences() {
        let m = ThreeStage::new(180.0, 1.0, 90.0, 0.3).unwrap();
        let h = 1e-4;
        for i in 1..100 {
            let t = 180.0 * i as f64 / 100.0 + 0.37;
            let (a, b, c) = (m.eval(t - h), m.eval(t), m.eval(t + h));
            assert!(((c.phi - a.phi) / (2.0 * h) - b.phi_dot).abs() < 1e-9);
            assert!(((c.phi_dot - a.phi_dot) / (2.0 * h) - b.phi_ddot).abs() < 1e-9);
        }
    }

    #[test]
    fn spline_reproduces_knots_and_is_c2() {
        let t = vec![0.0, 10.0, 25.0, 40.0, 60.0];
        let p = vec![1.0, 10.0, 40.0, 70.0, 90.0];
        for rest in [false, true] {
            let end = if rest {
                SplineEnd::Speed(0.0)
            } else {
                SplineEnd::Natural
            };
            let s = Spline::new(t.clone(), p.clone(), end, end).unwrap();
            for (ti, pi) in t.iter().zip(&p) {
                assert!((s.eval(*ti).phi - pi * DEG).abs() < 1e-14);
            }
            for &k in &t[1..4] {
                let (l, r) = (s.eval(k - 1e-9), s.eval(k + 1e-9));
                assert!((l.phi_dot - r.phi_dot).abs() < 1e-9);
                assert!((l.phi_ddot - r.phi_ddot).abs() < 1e-7);
            }
            if rest {
                assert!(s.eval(0.0).phi_dot.abs() < 1e-14 && s.eval(60.0).phi_dot.abs() < 1e-14);
            } else {
                assert!(s.eval(0.0).phi_ddot.abs() < 1e-14);
            }
        }
    }

    #[test]
    fn each_end_takes_its_own_condition() {
        let (t, p) = (vec![0.0, 10.0, 25.0, 40.0], vec![1.0, 10.0, 40.0, 80.0]);
        let v = 2.5 * DEG;
        let s = Spline::new(t, p, SplineEnd::Speed(0.0), SplineEnd::Speed(v)).unwrap();
        assert!(s.eval(0.0).phi_dot.abs() < 1e-15);
        assert!((s.eval(40.0).phi_dot - v).abs() < 1e-14);
        let (t, p) = (vec![0.0, 10.0, 25.0, 40.0], vec![1.0, 10.0, 40.0, 80.0]);
        let s = Spline::new(t, p, SplineEnd::Speed(0.0), SplineEnd::Natural).unwrap();
        assert!(s.eval(0.0).phi_dot.abs() < 1e-15 && s.eval(40.0).phi_ddot.abs() < 1e-14);
    }

    #[test]
    fn a_straight_line_is_a_straight_line() {
        let natural = SplineEnd::Natural;
        let s = Spline::new(
            vec![0.0, 1.0, 3.0],
            vec![10.0, 20.0, 40.0],
            natural,
            natural,
        )
        .unwrap();
        let st = s.eval(2.2);
        assert!((st.phi - 32.0 * DEG).abs() < 1e-14);
        assert!((st.phi_dot - 10.0 * DEG).abs() < 1e-14);
        assert!(st.phi_ddot.abs() < 1e-14);
    }

    #[test]
    fn a_phase_table_keeps_constant_acceleration_in_each_cell() {
        // Accelerate at 0.2 deg/s^2 from rest over 10 deg, then brake to rest over 10 deg.
        let a = 0.2;
        let speeds: Vec<f64> = [0.0, 5.0, 10.0, 15.0, 20.0]
            .iter()
            .map(|p: &f64| (2.0 * a * p.min(20.0 - p)).sqrt())
            .collect();
        let m = PhaseTable::new(&[1.0, 6.0, 11.0, 16.0, 21.0], &speeds).unwrap();
        let half = (2.0 * 10.0 / a).sqrt();
        assert!((m.times()[4] - 2.0 * half).abs() < 1e-12);
        let s = m.eval(0.5 * half);
        assert!((s.phi - (1.0 + 0.5 * a * (0.5 * half).powi(2)) * DEG).abs() < 1e-14);
        assert!((s.phi_dot - a * 0.5 * half * DEG).abs() < 1e-14);
        assert!((s.phi_ddot - a * DEG).abs() < 1e-14);
        assert!((m.eval(1.5 * half).phi_ddot + a * DEG).abs() < 1e-14);
        assert!((m.eval(2.0 * half).phi - 21.0 * DEG).abs() < 1e-14);
        assert_eq!(
            PhaseTable::new(&[1.0, 2.0, 3.0], &[0.0, 0.0, 1.0])
                .unwrap_err()
                .path,
            "speed_deg[1]"
        );
        assert_eq!(
            PhaseTable::new(&[1.0, 1.0], &[0.0, 1.0]).unwrap_err().path,
            "phi_deg[1]"
        );
    }

    #[test]
    fn bad_motions_name_their_field() {
        assert_eq!(
            ThreeStage::new(0.0, 1.0, 90.0, 0.2).unwrap_err().path,
            "duration"
        );
        assert_eq!(
            ThreeStage::new(1.0, 0.0, 90.0, 0.2).unwrap_err().path,
            "start_deg"
        );
        assert_eq!(
            ThreeStage::new(1.0, 50.0, 40.0, 0.2).unwrap_err().path,
            "start_deg"
        );
        assert_eq!(
            ThreeStage::new(1.0, 1.0, 91.0, 0.2).unwrap_err().path,
            "end_deg"
        );
        assert_eq!(
            Spline::new(
                vec![0.0, 2.0, 1.0],
                vec![1.0, 2.0, 3.0],
                SplineEnd::Natural,
                SplineEnd::Natural
            )
            .unwrap_err()
            .path,
            "t[2]"
        );
        assert_eq!(
            Spline::new(
                vec![0.0, 1.0],
                vec![1.0, 95.0],
                SplineEnd::Natural,
                SplineEnd::Natural
            )
            .unwrap_err()
            .path,
            "phi_deg[1]"
        );
    }
}
