//! Where a run samples its motion (`sampling`): evenly in time (the default), evenly in
//! angle, or adaptively, denser where the force or the speed changes fast.
//!
//! Even time samples suit a motion of even pace; a motion that finishes fast (a planned
//! one, switching between limits) gets few samples where it matters. Angle samples follow
//! the deployment; adaptive samples spread the samples evenly along the curve of time,
//! angle, speed and force, each scaled by its range, so a fast change of any of them draws
//! samples to it.

use serde::{Deserialize, Serialize};

use meshdeploy_model::dynamics::Dynamics;
use meshdeploy_model::motion::Motion;

/// How the output samples are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// Evenly in time (default).
    #[default]
    Time,
    /// Evenly in angle, between the motion's first and last angle (at the first time the
    /// motion reaches each; a motion that turns back is sampled on its way up).
    Angle,
    /// Evenly along the curve of time, angle, speed and driving force, each scaled by its
    /// range: dense where any of them changes fast.
    Adaptive,
}

impl Sampling {
    /// Whether this is the default (left out of a job's canonical form, so that the
    /// parameter hash of a job that does not name it stays the same).
    pub fn is_default(&self) -> bool {
        *self == Self::Time
    }
}

/// Pre-samples of [`Sampling::Adaptive`] per output sample.
const ADAPTIVE_OVERSAMPLING: usize = 8;

/// The `n >= 2` sample times of `motion`, increasing, from its first to its last time.
pub fn sample_times(sampling: Sampling, motion: &Motion, model: &Dynamics, n: usize) -> Vec<f64> {
    let (t0, t1) = (motion.t_start(), motion.t_end());
    let even = |n: usize| -> Vec<f64> {
        let dt = (t1 - t0) / (n - 1) as f64;
        (0..n)
            .map(|i| if i + 1 == n { t1 } else { t0 + dt * i as f64 })
            .collect()
    };
    match sampling {
        Sampling::Time => even(n),
        Sampling::Angle => angle_times(motion, n),
        Sampling::Adaptive => equidistributed(motion, model, n),
    }
}

/// First times at which the motion reaches `n` even angles from its start to its end.
fn angle_times(motion: &Motion, n: usize) -> Vec<f64> {
    let (t0, t1) = (motion.t_start(), motion.t_end());
    let (a0, a1) = (motion.eval(t0).phi, motion.eval(t1).phi);
    let step = (t1 - t0) / (n - 1) as f64;
    let mut out = Vec::with_capacity(n);
    out.push(t0);
    for i in 1..n - 1 {
        let target = a0 + (a1 - a0) * i as f64 / (n - 1) as f64;
        let from = out[out.len() - 1];
        out.push(first_time_at(motion, from, t1, step, target));
    }
    out.push(t1);
    out
}

/// First time in `[from, to]` with `phi >= target`: bracketed by steps of `step`, then
/// bisected; `to` if none.
fn first_time_at(motion: &Motion, from: f64, to: f64, step: f64, target: f64) -> f64 {
    let mut a = from;
    while a < to {
        let b = (a + step).min(to);
        if motion.eval(b).phi >= target {
            let (mut lo, mut hi) = (a, b);
            for _ in 0..52 {
                let mid = 0.5 * (lo + hi);
                if motion.eval(mid).phi >= target {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return hi;
        }
        a = b;
    }
    to
}

/// `n` times spread evenly along the scaled curve of (t, phi, phidot, force) over
/// [`ADAPTIVE_OVERSAMPLING`] even pre-samples per sample. The pre-samples are evaluated in
/// three passes (their ranges, the curve's length, the placing) rather than kept, so that
/// the memory stays that of the output at any number of samples.
fn equidistributed(motion: &Motion, model: &Dynamics, n: usize) -> Vec<f64> {
    let (t0, t1) = (motion.t_start(), motion.t_end());
    let m = (n - 1) * ADAPTIVE_OVERSAMPLING + 1;
    let dt = (t1 - t0) / (m - 1) as f64;
    let time = |j: usize| if j + 1 == m { t1 } else { t0 + dt * j as f64 };
    let point = |j: usize| {
        let t = time(j);
        let s = motion.eval(t);
        let f = model.forces(s.phi, s.phi_dot, s.phi_ddot).driving_force;
        [t, s.phi, s.phi_dot, if f.is_finite() { f } else { 0.0 }]
    };
    let mut lo = [f64::INFINITY; 4];
    let mut hi = [f64::NEG_INFINITY; 4];
    for j in 0..m {
        let p = point(j);
        for k in 0..4 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let scale: [f64; 4] = std::array::from_fn(|k| {
        if hi[k] > lo[k] {
            1.0 / (hi[k] - lo[k])
        } else {
            0.0
        }
    });
    let step = |a: &[f64; 4], b: &[f64; 4]| {
        (0..4)
            .map(|k| ((b[k] - a[k]) * scale[k]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut total = 0.0;
    let mut prev = point(0);
    for j in 1..m {
        let p = point(j);
        total += step(&prev, &p);
        prev = p;
    }
    let mut out = Vec::with_capacity(n);
    out.push(t0);
    // The pre-sample segment [j, j + 1] and the curve's length at its ends.
    let (mut j, mut a, mut b) = (0, point(0), point(1));
    let (mut l0, mut l1) = (0.0, step(&a, &b));
    for i in 1..n - 1 {
        let target = total * i as f64 / (n - 1) as f64;
        while j + 2 < m && l1 < target {
            j += 1;
            a = b;
            b = point(j + 1);
            l0 = l1;
            l1 += step(&a, &b);
        }
        let w = if l1 > l0 {
            (target - l0) / (l1 - l0)
        } else {
            0.0
        };
        let t = time(j) + w * (time(j + 1) - time(j));
        // Strictly increasing, even where the curve has no length.
        let floor = out[out.len() - 1];
        out.push(if t > floor { t } else { floor.next_up() });
    }
    out.push(t1);
    out
}
