//! The physical ranges of a job's numbers beyond the truss's and the motion's (those sit
//! with their types): far wider than any antenna needs, and narrow enough that nothing
//! computed from accepted values can overflow.

use crate::ModelError;

/// Largest coordinate of a net node, rest length or generator length [m].
pub const MAX_NET_LENGTH: f64 = 1e4;

/// Largest spring constant of a net element [N/m].
pub const MAX_STIFFNESS: f64 = 1e12;

/// Largest tension a net is designed to [N].
pub const MAX_TENSION: f64 = 1e9;

/// Largest magnitude of an elastic energy, of its derivative, and of a polynomial
/// coefficient [J, J/rad, J/rad^i].
pub const MAX_ENERGY: f64 = 1e12;

/// Most coefficients of an elastic polynomial.
pub const MAX_COEFFICIENTS: usize = 64;

/// `value` when it lies in `[lo, hi]`, else an error at `path` stating the range in
/// `unit`.
pub fn within(path: &str, value: f64, (lo, hi): (f64, f64), unit: &str) -> Result<f64, ModelError> {
    if (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(ModelError::new(
            path,
            format!("must be from {lo} to {hi} {unit}, got {value:?}"),
        ))
    }
}

/// The first value of `values` outside `[lo, hi]`, as an error at `path[i]`.
pub fn all_within(
    path: &str,
    values: &[f64],
    range: (f64, f64),
    unit: &str,
) -> Result<(), ModelError> {
    for (i, &v) in values.iter().enumerate() {
        within(&format!("{path}[{i}]"), v, range, unit)?;
    }
    Ok(())
}
