//! Gravity potential of the truss, measured from the deployed configuration (Sect. 3.2).
//!
//! `E_g(phi) = sum_bodies m (-g) . (r_c(phi) - r_c(pi/2))`. With every centroid of the form
//! `r_c = sin(phi) p + cos(phi) q + c` this is
//!
//! ```text
//! E_g(phi) = -g . [ P (sin(phi) - 1) + Q cos(phi) ],   P = sum m p_c,  Q = sum m q_c
//! ```
//!
//! For `g = -g e_y` it reduces to the paper's Eq. 26,
//! `n [ (m_t + m_f + m_d + m1 + m3)/2 + m2 ] g R2 cos(phi)`; other directions (a ground
//! test with the ring axis horizontal) follow from the same sums.
//!
//! ## Reference
//! Paper Eq. 26; `docs/model.md`, "Gravity".

use nalgebra::Vector3;

use super::truss::Truss;

/// `E_g` and its derivative in closed form.
#[derive(Debug, Clone, PartialEq)]
pub struct Gravity {
    /// `-g . P` [J].
    sin_coef: f64,
    /// `-g . Q` [J].
    cos_coef: f64,
}

impl Gravity {
    /// `g` is the gravity vector in the truss frame [m/s^2].
    pub fn new(truss: &Truss, g: Vector3<f64>) -> Self {
        let (mut p, mut q) = (Vector3::zeros(), Vector3::zeros());
        for body in truss.bodies() {
            let c = truss.centroid_form(&body);
            p += c.p * body.mass;
            q += c.q * body.mass;
        }
        Self {
            sin_coef: -g.dot(&p),
            cos_coef: -g.dot(&q),
        }
    }

    /// `(E_g, dE_g/dphi)` [J, J/rad].
    #[inline]
    pub fn eval(&self, phi: f64) -> (f64, f64) {
        let (s, c) = phi.sin_cos();
        self.eval_sc(s, c)
    }

    /// [`Self::eval`] from `sin(phi)`, `cos(phi)`.
    #[inline]
    pub fn eval_sc(&self, s: f64, c: f64) -> (f64, f64) {
        (
            self.sin_coef * (s - 1.0) + self.cos_coef * c,
            self.sin_coef * c - self.cos_coef * s,
        )
    }
}
