//! Elastic energy of the cable net as a function of the deployment angle, `E_c(phi)` [J].
//!
//! Three forms:
//! - none: `E_c = 0`;
//! - a polynomial above an onset angle, `E_c = sum c_i phi^i` for `phi > phi0`, zero
//!   below: the form of the paper's Eq. 33 (whose derivative is Eq. 40). A polynomial that
//!   is not zero at its onset makes `E_c` jump there; [`ElasticCurve::discontinuities`]
//!   reports the jump so that the dynamics can account for it as impulsive work;
//! - a table `(phi_k, E_k, E'_k)` interpolated by a C1 cubic Hermite curve. When the
//!   derivatives are not given they are estimated by second-order finite differences. The
//!   cable-net solver produces such a table with exact derivatives (the envelope result of
//!   `docs/model.md`, "Cable net"), so it serves both user tables and nets.

use std::f64::consts::TAU;

use super::ModelError;
use super::ranges::{MAX_COEFFICIENTS, MAX_ENERGY, all_within, within};

/// A cubic Hermite curve through `(phi_k, E_k)` with slopes `E'_k`: C1, exact for cubics on
/// every interval. Outside the table it is extended linearly with the end slope.
#[derive(Debug, Clone, PartialEq)]
pub struct HermiteCurve {
    phi: Vec<f64>,
    energy: Vec<f64>,
    derivative: Vec<f64>,
}

impl HermiteCurve {
    /// Builds the curve. `phi` must be strictly increasing with at least two points;
    /// `derivative`, when given, has the same length. Error paths: `phi`, `energy`,
    /// `derivative`.
    pub fn new(
        phi: Vec<f64>,
        energy: Vec<f64>,
        derivative: Option<Vec<f64>>,
    ) -> Result<Self, ModelError> {
        if phi.len() < 2 {
            return Err(ModelError::new("phi", "needs at least two angles"));
        }
        if energy.len() != phi.len() {
            return Err(ModelError::new(
                "energy",
                format!("has {} values for {} angles", energy.len(), phi.len()),
            ));
        }
        all_within("phi", &phi, (-TAU, TAU), "rad")?;
        all_within("energy", &energy, (-MAX_ENERGY, MAX_ENERGY), "J")?;
        if let Some(i) = phi.windows(2).position(|w| w[1] <= w[0]) {
            return Err(ModelError::new(
                format!("phi[{}]", i + 1),
                "angles must be strictly increasing",
            ));
        }
        let derivative = match derivative {
            Some(d) => {
                if d.len() != phi.len() {
                    return Err(ModelError::new(
                        "derivative",
                        format!("has {} values for {} angles", d.len(), phi.len()),
                    ));
                }
                all_within("derivative", &d, (-MAX_ENERGY, MAX_ENERGY), "J/rad")?;
                d
            }
            None => estimate_slopes(&phi, &energy),
        };
        Ok(Self {
            phi,
            energy,
            derivative,
        })
    }

    /// Angles of the table [rad].
    pub fn angles(&self) -> &[f64] {
        &self.phi
    }
    /// Energies of the table [J].
    pub fn energies(&self) -> &[f64] {
        &self.energy
    }
    /// Slopes of the table [J/rad].
    pub fn slopes(&self) -> &[f64] {
        &self.derivative
    }

    /// `(E, dE/dphi)` at `phi`.
    pub fn eval(&self, phi: f64) -> (f64, f64) {
        let n = self.phi.len();
        if phi <= self.phi[0] {
            let d = self.derivative[0];
            return (self.energy[0] + d * (phi - self.phi[0]), d);
        }
        if phi >= self.phi[n - 1] {
            let d = self.derivative[n - 1];
            return (self.energy[n - 1] + d * (phi - self.phi[n - 1]), d);
        }
        // partition_point: first index with phi_k > phi; the interval is [k-1, k].
        let k = self.phi.partition_point(|&x| x <= phi).clamp(1, n - 1);
        let (x0, x1) = (self.phi[k - 1], self.phi[k]);
        let h = x1 - x0;
        let s = (phi - x0) / h;
        let (y0, y1) = (self.energy[k - 1], self.energy[k]);
        let (m0, m1) = (self.derivative[k - 1] * h, self.derivative[k] * h);
        let s2 = s * s;
        let s3 = s2 * s;
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        let e = h00 * y0 + h10 * m0 + h01 * y1 + h11 * m1;
        let de = ((6.0 * s2 - 6.0 * s) * y0
            + (3.0 * s2 - 4.0 * s + 1.0) * m0
            + (-6.0 * s2 + 6.0 * s) * y1
            + (3.0 * s2 - 2.0 * s) * m1)
            / h;
        (e, de)
    }
}

/// Second-order finite-difference slopes on a non-uniform grid (one-sided at the ends).
fn estimate_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n == 2 {
        let d = (y[1] - y[0]) / (x[1] - x[0]);
        return vec![d, d];
    }
    let mut d = vec![0.0; n];
    for i in 1..n - 1 {
        let (h0, h1) = (x[i] - x[i - 1], x[i + 1] - x[i]);
        d[i] = -h1 / (h0 * (h0 + h1)) * y[i - 1]
            + (h1 - h0) / (h0 * h1) * y[i]
            + h0 / (h1 * (h0 + h1)) * y[i + 1];
    }
    let (h0, h1) = (x[1] - x[0], x[2] - x[1]);
    d[0] = -(2.0 * h0 + h1) / (h0 * (h0 + h1)) * y[0] + (h0 + h1) / (h0 * h1) * y[1]
        - h0 / (h1 * (h0 + h1)) * y[2];
    let (h0, h1) = (x[n - 2] - x[n - 3], x[n - 1] - x[n - 2]);
    d[n - 1] = h1 / (h0 * (h0 + h1)) * y[n - 3] - (h0 + h1) / (h0 * h1) * y[n - 2]
        + (2.0 * h1 + h0) / (h1 * (h0 + h1)) * y[n - 1];
    d
}

/// `E_c = sum c_i phi^i` above `onset`, zero at and below it (Eq. 33 form).
#[derive(Debug, Clone, PartialEq)]
pub struct OnsetPolynomial {
    coefficients: Vec<f64>,
    onset: f64,
}

impl OnsetPolynomial {
    /// Error paths: `coefficients`, `onset`.
    pub fn new(coefficients: Vec<f64>, onset: f64) -> Result<Self, ModelError> {
        if coefficients.is_empty() {
            return Err(ModelError::new("coefficients", "needs at least one value"));
        }
        if coefficients.len() > MAX_COEFFICIENTS {
            return Err(ModelError::new(
                "coefficients",
                format!(
                    "has {} values; at most {MAX_COEFFICIENTS}",
                    coefficients.len()
                ),
            ));
        }
        all_within(
            "coefficients",
            &coefficients,
            (-MAX_ENERGY, MAX_ENERGY),
            "J/rad^i",
        )?;
        within("onset", onset, (-1e3, 1e3), "rad")?;
        Ok(Self {
            coefficients,
            onset,
        })
    }

    /// The polynomial itself, `(p, p')`, by Horner's rule.
    fn raw(&self, phi: f64) -> (f64, f64) {
        let mut p = 0.0;
        let mut dp = 0.0;
        for &c in self.coefficients.iter().rev() {
            dp = dp * phi + p;
            p = p * phi + c;
        }
        (p, dp)
    }

    pub fn eval(&self, phi: f64) -> (f64, f64) {
        if phi > self.onset {
            self.raw(phi)
        } else {
            (0.0, 0.0)
        }
    }

    /// Energy jump at the onset, `p(phi0)` [J].
    pub fn onset_jump(&self) -> f64 {
        self.raw(self.onset).0
    }

    pub fn onset(&self) -> f64 {
        self.onset
    }
}

/// A step of `E_c` at angle `phi`: `E(phi+) - E(phi-) = jump` [J].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Discontinuity {
    pub phi: f64,
    pub jump: f64,
}

/// The elastic energy curve the dynamics use.
#[derive(Debug, Clone, PartialEq)]
pub enum ElasticCurve {
    None,
    Polynomial(OnsetPolynomial),
    Table(HermiteCurve),
}

impl ElasticCurve {
    /// `(E_c, dE_c/dphi)` at `phi` [J, J/rad].
    #[inline]
    pub fn eval(&self, phi: f64) -> (f64, f64) {
        match self {
            Self::None => (0.0, 0.0),
            Self::Polynomial(p) => p.eval(phi),
            Self::Table(t) => t.eval(phi),
        }
    }

    /// Angles where `E_c` jumps (only a polynomial not zero at its onset).
    pub fn discontinuities(&self) -> Vec<Discontinuity> {
        match self {
            Self::Polynomial(p) if p.onset_jump() != 0.0 => vec![Discontinuity {
                phi: p.onset(),
                jump: p.onset_jump(),
            }],
            _ => Vec::new(),
        }
    }

    /// Angles where `E_c` is not smooth (quadrature splits its intervals there).
    pub fn breakpoints(&self) -> Vec<f64> {
        match self {
            Self::None => Vec::new(),
            Self::Polynomial(p) => vec![p.onset()],
            Self::Table(t) => t.angles().to_vec(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hermite_reproduces_a_cubic_with_exact_slopes() {
        let f = |x: f64| 2.0 - x + 0.5 * x * x - 0.3 * x * x * x;
        let df = |x: f64| -1.0 + x - 0.9 * x * x;
        let xs: Vec<f64> = vec![0.0, 0.3, 0.45, 1.0, 1.6];
        let c = HermiteCurve::new(
            xs.clone(),
            xs.iter().map(|&x| f(x)).collect(),
            Some(xs.iter().map(|&x| df(x)).collect()),
        )
        .unwrap();
        for i in 0..=100 {
            let x = 1.6 * i as f64 / 100.0;
            let (e, d) = c.eval(x);
            assert!((e - f(x)).abs() < 1e-13, "{x}");
            assert!((d - df(x)).abs() < 1e-12, "{x}");
        }
    }

    #[test]
    fn estimated_slopes_are_exact_for_quadratics() {
        let f = |x: f64| 1.0 + 3.0 * x - 2.0 * x * x;
        let xs = vec![0.0, 0.1, 0.35, 0.4, 0.9];
        let c = HermiteCurve::new(xs.clone(), xs.iter().map(|&x| f(x)).collect(), None).unwrap();
        for (x, d) in xs.iter().zip(c.slopes()) {
            assert!((d - (3.0 - 4.0 * x)).abs() < 1e-11);
        }
    }

    #[test]
    fn polynomial_matches_eq_33_and_its_printed_derivative_eq_40() {
        let p = OnsetPolynomial::new(
            vec![
                768_694.98,
                -2_044_332.781,
                2_036_621.286,
                -900_821.57,
                149_273.485,
            ],
            1.415,
        )
        .unwrap();
        let phi: f64 = 1.5;
        let (_, d) = p.eval(phi);
        let eq40 = -2_044_332.781 + 4_073_242.57 * phi - 2_702_464.71 * phi.powi(2)
            + 597_093.94 * phi.powi(3);
        assert!((d - eq40).abs() < 1e-2, "{d} vs {eq40}");
        assert_eq!(p.eval(1.4), (0.0, 0.0));
        let jump = ElasticCurve::Polynomial(p).discontinuities();
        assert_eq!(jump.len(), 1);
        assert!((jump[0].jump - 0.195).abs() < 1e-3);
    }

    #[test]
    fn rejects_bad_tables() {
        assert_eq!(
            HermiteCurve::new(vec![0.0, 0.0], vec![1.0, 1.0], None)
                .unwrap_err()
                .path,
            "phi[1]"
        );
        assert_eq!(
            HermiteCurve::new(vec![0.0, 1.0], vec![1.0, f64::NAN], None)
                .unwrap_err()
                .path,
            "energy[1]"
        );
        assert_eq!(
            HermiteCurve::new(vec![0.0, 1.0], vec![1.0], None)
                .unwrap_err()
                .path,
            "energy"
        );
    }
}
