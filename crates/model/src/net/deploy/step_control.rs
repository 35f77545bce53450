//! The continuation's step control: the interpolation error of a cubic Hermite piece, the
//! verdict on a step (accepted, or too coarse and by how much to shorten it) and the next
//! step's length.
//!
//! On each interval the cubic Hermite piece has a constant third derivative
//! `c3 = 6 (E'_0 + E'_1)/h^2 + 12 (E_0 - E_1)/h^3`. Its interpolation error is
//! `h^4 |E''''| / 384` at its middle, and `E''''` is estimated by the change of `c3` from
//! the previous accepted interval (the neighbour estimate), or on the first interval by the
//! trapezoid defect `h^3 |c3| / 12`; with [`ErrorEstimate::Quintic`](super::ErrorEstimate::Quintic) by
//! [`quintic_defect`] where both ends have `E''`.

use super::super::solver::Equilibrium;

/// Samples of [`quintic_defect`] over the interval: its largest value lies within
/// `1/DEFECT_SAMPLES` of one of them, and at most a relative 1 % above it.
const DEFECT_SAMPLES: usize = 40;

/// Energies below this fraction of the largest are rounding (tensions at the solver's
/// residual) [-]: the onset cut of the step control does not apply to them.
const ROUNDING_ENERGY: f64 = 1e-12;

/// A step's error estimate may at most shrink the next step to this fraction [-] ...
const SHRINK_MIN: f64 = 0.2;
/// ... and grow it to this multiple [-].
const GROW_MAX: f64 = 2.0;
/// A step rejected for its error estimate is shortened to at most this fraction [-].
const REJECT_SHRINK_MAX: f64 = 0.5;
/// Safety factor of the step-size rule `0.9 (tol/err)^(1/4)` [-].
const SAFETY: f64 = 0.9;

/// A fully slack state carries only rounding-level tensions: its energy and slope are
/// zero (so the Hermite curve is exactly zero where the net is slack).
pub(super) fn zero_if_slack(mut state: Equilibrium, elements: usize) -> Equilibrium {
    if state.slack == elements {
        state.energy = 0.0;
        state.derivative = 0.0;
    }
    state
}

/// Which state changes a step may not jump over without refinement: 0 fully slack, 1
/// partly slack, 2 fully taut.
fn regime(slack: usize, elements: usize) -> u8 {
    if slack == elements {
        0
    } else if slack > 0 {
        1
    } else {
        2
    }
}

/// The largest difference on `[0, h]` between the quintic Hermite interpolant of `(E, E',
/// E'')` at both ends and the cubic one of `(E, E')`: the cubic's error where the quintic
/// is exact, so an estimate from this interval's own data. The difference vanishes with its
/// slope at both ends, `h^2 s^2 (1 - s)^2 ((1 - s) a + s b)` with `s` in `[0, 1]`, where `2a`
/// and `2b` are the gaps between the true `E''` and the cubic's at the two ends.
/// `None` when an `E''` is not finite (no tangent).
pub(super) fn quintic_defect(h: f64, e: [f64; 2], d1: [f64; 2], d2: [f64; 2]) -> Option<f64> {
    if !(d2[0].is_finite() && d2[1].is_finite()) {
        return None;
    }
    let slope = (e[1] - e[0]) / h;
    let cubic0 = (6.0 * slope - 4.0 * d1[0] - 2.0 * d1[1]) / h;
    let cubic1 = (-6.0 * slope + 2.0 * d1[0] + 4.0 * d1[1]) / h;
    let a = 0.5 * (d2[0] - cubic0);
    let b = 0.5 * (d2[1] - cubic1);
    let largest = (1..DEFECT_SAMPLES)
        .map(|i| {
            let t = i as f64 / DEFECT_SAMPLES as f64;
            (t * t * (1.0 - t) * (1.0 - t) * ((1.0 - t) * a + t * b)).abs()
        })
        .fold(0.0, f64::max);
    Some(largest * h * h)
}

/// The two ends of a step, for [`judge`]: from `prev` at the higher angle down to `state`
/// over `h`, with the energies' second derivatives (NaN where unknown).
pub(super) struct Piece<'a> {
    pub prev: &'a Equilibrium,
    pub state: &'a Equilibrium,
    pub h: f64,
    pub prev_second_derivative: f64,
    pub state_second_derivative: f64,
}

/// The step control's verdict on a piece.
pub(super) struct Verdict {
    /// The piece's third derivative `c3` [J/rad^3], for the next piece's estimate.
    pub c3: f64,
    /// The error estimate [J] and its tolerance [J].
    pub error: f64,
    pub tolerance: f64,
    /// The step crosses a change between partly slack and fully taut.
    pub event: bool,
    /// The step runs from a fully slack state up to one whose Hermite piece would go
    /// negative (beyond the onset of tension).
    pub onset_too_coarse: bool,
    /// Too coarse, for any of the three reasons.
    pub too_coarse: bool,
}

/// Judges `piece`, `last_piece` the previous accepted piece's `(c3, h)`, `e_ref` the
/// largest energy so far [J], on a net of `elements` elements.
pub(super) fn judge(
    piece: &Piece<'_>,
    last_piece: Option<(f64, f64)>,
    e_ref: f64,
    energy_tolerance: f64,
    event_resolution: f64,
    elements: usize,
) -> Verdict {
    let Piece { prev, state, h, .. } = *piece;
    // The piece runs from phi_new (energy state) to phi (energy prev).
    let c3 = 6.0 * (prev.derivative + state.derivative) / (h * h)
        + 12.0 * (state.energy - prev.energy) / (h * h * h);
    let neighbour = match last_piece {
        Some((c3_prev, h_prev)) => h.powi(4) * (c3 - c3_prev).abs() / (192.0 * (h + h_prev)),
        None => h.powi(3) * c3.abs() / 12.0,
    };
    // (The quintic estimate falls back on the neighbour one where an end has no E''.)
    let error = quintic_defect(
        h,
        [state.energy, prev.energy],
        [state.derivative, prev.derivative],
        [piece.state_second_derivative, piece.prev_second_derivative],
    )
    .unwrap_or(neighbour);
    let tolerance = energy_tolerance * e_ref;
    // Only the fully taut angle is bisected: the states just above the onset of tension
    // are the solver's hardest (nearly slack, many elements at their kink), and the
    // energy control already refines the steps where E_c rises from zero.
    let (r0, r1) = (regime(prev.slack, elements), regime(state.slack, elements));
    let event = r0 != r1 && r0.min(r1) > 0;
    // The piece from a fully slack angle (E = E' = 0) up to a taut one is
    // `E_1 s^2 (3 - 2 s) + h E'_1 s^2 (s - 1)`, `s` in [0, 1]: non-negative if and only if
    // `h E'_1 <= 3 E_1`. Near the onset `E ~ c (phi - phi_on)^2`, so the step is cut to
    // `2.8 E_1 / E'_1`, just below the onset that this quadratic predicts (where the
    // net should be slack, and the solve is cheap).
    // (Not from a state whose energy is at rounding level: its few "taut" elements carry
    // tensions at the solver's residual, and the cut would shrink the step to nothing.)
    let onset_too_coarse = r1 == 0
        && r0 > 0
        && prev.energy > ROUNDING_ENERGY * e_ref
        && h * prev.derivative > 3.0 * prev.energy;
    let too_coarse = error > tolerance || (event && h > event_resolution) || onset_too_coarse;
    Verdict {
        c3,
        error,
        tolerance,
        event,
        onset_too_coarse,
        too_coarse,
    }
}

impl Verdict {
    /// The factor a rejected step is shortened by: to just below the predicted onset, by
    /// the error rule, or halved (an event).
    pub(super) fn shrink(&self, prev: &Equilibrium, h: f64) -> f64 {
        if self.onset_too_coarse {
            (2.8 * prev.energy / (prev.derivative * h)).clamp(0.01, 0.9)
        } else if self.error > self.tolerance {
            (SAFETY * (self.tolerance / self.error).powf(0.25)).clamp(SHRINK_MIN, REJECT_SHRINK_MAX)
        } else {
            0.5
        }
    }

    /// The factor the next step grows by after an accepted one.
    pub(super) fn grow(&self) -> f64 {
        if self.error > 0.0 {
            (SAFETY * (self.tolerance / self.error).powf(0.25)).clamp(SHRINK_MIN, GROW_MAX)
        } else {
            GROW_MAX
        }
    }
}
