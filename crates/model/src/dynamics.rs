//! The Lagrange equation of the deployment and the driving force (Sect. 3.3, Eqs. 28-31).
//!
//! With `T = 1/2 M(phi) phidot^2`, `E = E_c(phi) + E_g(phi)` and the Rayleigh function
//! `Psi = 2 n xi phidot^2` of the 4n hinges, Eq. 30 reads
//!
//! ```text
//! Q_phi = M phiddot + 1/2 M' phidot^2 + dE_c/dphi + dE_g/dphi + 4 n xi phidot
//! ```
//!
//! and the force in a cable that shortens `k` diagonals at once (Eq. 31 is `k = 1`) is
//! `F = Q_phi / (k |dL_d/dphi|)`, `dL_d/dphi = -R1 R2 sin(phi) / L_d`. A cable pulls only:
//! a motion needing `F < 0` is "ideal but not feasible".
//!
//! ## Reference
//! Paper Eqs. 28-31; `docs/model.md`, "Dissipation and the equation of
//! motion".

use super::elastic::ElasticCurve;
use super::gravity::Gravity;
use super::inertia::Inertia;
use super::truss::Truss;

/// Everything of the equation of motion at one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Forces {
    /// Generalised inertia M [kg m^2].
    pub inertia: f64,
    /// dM/dphi [kg m^2/rad].
    pub inertia_rate: f64,
    /// Kinetic energy T [J].
    pub kinetic_energy: f64,
    /// Elastic energy E_c [J].
    pub elastic_energy: f64,
    /// dE_c/dphi [J/rad].
    pub elastic_rate: f64,
    /// Gravity energy E_g [J], zero when deployed.
    pub gravity_energy: f64,
    /// dE_g/dphi [J/rad].
    pub gravity_rate: f64,
    /// Damping moment 4 n xi phidot [N m]; dissipated power is this times phidot.
    pub damping_moment: f64,
    /// Generalised moment Q_phi [N m].
    pub generalized_moment: f64,
    /// Driving cable force [N].
    pub driving_force: f64,
}

/// The one-degree-of-freedom deployment model.
#[derive(Debug, Clone)]
pub struct Dynamics {
    pub truss: Truss,
    pub inertia: Inertia,
    pub gravity: Gravity,
    pub elastic: ElasticCurve,
    /// Hinge damping coefficient xi [N m s/rad].
    pub xi: f64,
    /// Diagonals shortened by the cable at once, k >= 1.
    pub diagonals: f64,
}

impl Dynamics {
    /// `4 n xi` [N m s/rad].
    pub fn damping_coefficient(&self) -> f64 {
        4.0 * self.truss.bays() as f64 * self.xi
    }

    /// Cable force per unit generalised moment, `1 / (k |dL_d/dphi|)` [1/m].
    #[inline]
    pub fn force_per_moment(&self, phi: f64) -> f64 {
        1.0 / (self.diagonals * self.truss.diagonal_length_rate(phi).abs())
    }

    /// Inverse dynamics: the moment and cable force a motion state needs.
    #[inline]
    pub fn forces(&self, phi: f64, phi_dot: f64, phi_ddot: f64) -> Forces {
        let (s, c) = phi.sin_cos();
        let (m, dm) = self.inertia.eval_sc(s, c);
        let (ec, dec) = self.elastic.eval(phi);
        let (eg, deg) = self.gravity.eval_sc(s, c);
        let damping_moment = self.damping_coefficient() * phi_dot;
        let q = m * phi_ddot + 0.5 * dm * phi_dot * phi_dot + dec + deg + damping_moment;
        Forces {
            inertia: m,
            inertia_rate: dm,
            kinetic_energy: 0.5 * m * phi_dot * phi_dot,
            elastic_energy: ec,
            elastic_rate: dec,
            gravity_energy: eg,
            gravity_rate: deg,
            damping_moment,
            generalized_moment: q,
            driving_force: q * self.force_per_moment_sc(s, c),
        }
    }

    /// `1 / (k |dL_d/dphi|) = L_d / (k R1 R2 sin(phi))` from `sin(phi)`, `cos(phi)`.
    #[inline]
    fn force_per_moment_sc(&self, s: f64, c: f64) -> f64 {
        let (r1, r2) = (self.truss.r1(), self.truss.r2());
        let ld = (r1 * r1 + r2 * r2 + 2.0 * r1 * r2 * c).sqrt();
        ld / (self.diagonals * r1 * r2 * s.abs())
    }

    /// Drive power `Q_phi phidot` and dissipated power `4 n xi phidot^2` [W].
    #[inline]
    pub fn powers(&self, phi: f64, phi_dot: f64, phi_ddot: f64) -> (f64, f64) {
        let (s, c) = phi.sin_cos();
        let (m, dm) = self.inertia.eval_sc(s, c);
        let (_, dec) = self.elastic.eval(phi);
        let (_, deg) = self.gravity.eval_sc(s, c);
        let damping = self.damping_coefficient() * phi_dot;
        let q = m * phi_ddot + 0.5 * dm * phi_dot * phi_dot + dec + deg + damping;
        (q * phi_dot, damping * phi_dot)
    }

    /// Angular acceleration with the cable slack (no drive): Eq. 30 with `Q_phi = 0`.
    #[inline]
    pub fn free_acceleration(&self, phi: f64, phi_dot: f64) -> f64 {
        let (m, dm) = self.inertia.eval(phi);
        let (_, dec) = self.elastic.eval(phi);
        let (_, deg) = self.gravity.eval(phi);
        -(0.5 * dm * phi_dot * phi_dot + dec + deg + self.damping_coefficient() * phi_dot) / m
    }

    /// Angular acceleration with the cable at `force` [N]: Eq. 30 solved for `phiddot`
    /// with `Q_phi = force k |dL_d/dphi|` (zero force is [`Self::free_acceleration`]).
    #[inline]
    pub fn acceleration_under(&self, phi: f64, phi_dot: f64, force: f64) -> f64 {
        if force == 0.0 {
            return self.free_acceleration(phi, phi_dot);
        }
        let (s, c) = phi.sin_cos();
        let (m, dm) = self.inertia.eval_sc(s, c);
        let (_, dec) = self.elastic.eval(phi);
        let (_, deg) = self.gravity.eval_sc(s, c);
        let q0 = 0.5 * dm * phi_dot * phi_dot + dec + deg + self.damping_coefficient() * phi_dot;
        (force / self.force_per_moment_sc(s, c) - q0) / m
    }

    /// Potential energy `E_c + E_g` [J].
    pub fn potential(&self, phi: f64) -> f64 {
        self.elastic.eval(phi).0 + self.gravity.eval(phi).0
    }
}

/// The paper's 18-bay truss with rigid rods, no net, no gravity and hinge damping `xi`
/// [N m s/rad]: the bare dynamics the tests of the motions and the planner start from.
#[cfg(test)]
pub(crate) fn paper_truss_dynamics(xi: f64) -> Dynamics {
    let truss = Truss::new(crate::truss::TrussParams::paper_18_bay()).expect("the paper's truss");
    Dynamics {
        inertia: Inertia::new(&truss, crate::inertia::Kinetics::RigidRod),
        gravity: Gravity::new(&truss, nalgebra::Vector3::zeros()),
        elastic: ElasticCurve::None,
        xi,
        diagonals: 1.0,
        truss,
    }
}
