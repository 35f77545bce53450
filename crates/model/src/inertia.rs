//! Generalised inertia of the truss: `T = 1/2 M(phi) phidot^2` (Sect. 3.1, Eqs. 7-15).
//!
//! Every velocity in the truss is `phidot` times a node derivative `dr/dphi`, so
//!
//! ```text
//! M(phi) = sum_points m |dr/dphi|^2 + sum_rods [ m |dc/dphi|^2 + J w^2 ],   J = m L^2 / 12
//! ```
//!
//! with `c` a body's centroid and `w phidot` a rod's angular speed. Following the model
//! notes, `w = |d(b-a)/dphi x e| / L`: only the part of the relative velocity of the ends
//! perpendicular to the rod is rotation (the paper's Eq. 11 also counts the telescoping
//! diagonal's shortening as rotation). Hence `J w^2 = m/12 (|d'|^2 - (d'.d)^2/|d|^2)` with
//! `d = b - a`, `d' = dd/dphi`.
//!
//! Since every node is `r = sin(phi) p + cos(phi) q + c` with `p` in the x-z plane and `q`,
//! `c` along y ([`super::truss`]), all `|.|^2` terms are `A cos^2 + B sin^2` with constant
//! `A = |p|^2` and `B = |q|^2` (the cross term `p.q` vanishes), and the axial term of a rod is
//! `s^2/D` with `s = d.d' = (|dp|^2 - |dq|^2) sin cos - (dc.dq) sin` and
//! `D = |d|^2 = |dp|^2 sin^2 + |dq|^2 cos^2 + |dc|^2 + 2 (dc.dq) cos`. `M` and `dM/dphi`
//! are therefore exact closed forms in a few precomputed constants, O(1) per evaluation
//! whatever the number of bays. The "lumped mass" model of earlier work puts each rod's mass
//! at its centroid and drops the `J w^2` terms (the paper's curve B, Fig. 11).
//!
//! ## Reference
//! Paper Sect. 3.1; `docs/model.md`, "Kinetic energy".

use super::truss::{Body, Truss};

/// Which kinetic energy model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kinetics {
    /// Rods as homogeneous rigid bodies (translation + rotation).
    RigidRod,
    /// Rod masses at their centroids, no rotation.
    LumpedMass,
}

/// `w * s^2 / D` for rods whose length changes (the telescoping diagonals). Rods of
/// constant length have `s = 0` and contribute nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxialTerm {
    /// Sum of `m / 12` of the rods sharing these constants [kg].
    weight: f64,
    /// `|dp|^2 - |dq|^2` [m^2].
    alpha: f64,
    /// `dc . dq` [m^2].
    beta: f64,
    /// `|dp|^2`, `|dq|^2`, `|dc|^2` [m^2].
    pp: f64,
    qq: f64,
    cc: f64,
}

impl AxialTerm {
    fn same_shape(&self, o: &AxialTerm) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()));
        close(self.alpha, o.alpha)
            && close(self.beta, o.beta)
            && close(self.pp, o.pp)
            && close(self.qq, o.qq)
            && close(self.cc, o.cc)
    }

    /// `(w s^2/D, d/dphi(w s^2/D))`.
    #[inline]
    fn eval(&self, sin: f64, cos: f64) -> (f64, f64) {
        let s = self.alpha * sin * cos - self.beta * sin;
        let ds = self.alpha * (cos * cos - sin * sin) - self.beta * cos;
        let d = self.pp * sin * sin + self.qq * cos * cos + self.cc + 2.0 * self.beta * cos;
        // dD/dphi = 2 d.d' = 2 s.
        let v = s * s / d;
        let dv = 2.0 * s * (ds * d - s * s) / (d * d);
        (self.weight * v, self.weight * dv)
    }
}

/// `M(phi)` and `dM/dphi` in closed form.
#[derive(Debug, Clone, PartialEq)]
pub struct Inertia {
    /// Coefficient of cos^2(phi) [kg m^2].
    c_cos2: f64,
    /// Coefficient of sin^2(phi) [kg m^2].
    c_sin2: f64,
    /// Subtracted axial parts of telescoping rods (rigid-rod model only).
    axial: Vec<AxialTerm>,
}

impl Inertia {
    /// Precomputes the constants of `M` for `truss` under `model`.
    pub fn new(truss: &Truss, model: Kinetics) -> Self {
        let mut out = Self {
            c_cos2: 0.0,
            c_sin2: 0.0,
            axial: Vec::new(),
        };
        for body in truss.bodies() {
            out.add_body(truss, &body, model);
        }
        out
    }

    fn add_body(&mut self, truss: &Truss, body: &Body, model: Kinetics) {
        let m = body.mass;
        let c = truss.centroid_form(body);
        // |dc/dphi|^2 = cos^2 |p|^2 + sin^2 |q|^2.
        self.c_cos2 += m * c.p.norm_squared();
        self.c_sin2 += m * c.q.norm_squared();
        if !(body.kind.is_rod() && model == Kinetics::RigidRod) {
            return;
        }
        let d = truss.span_form(body);
        let w = m / 12.0;
        // |d'|^2 = cos^2 |dp|^2 + sin^2 |dq|^2.
        self.c_cos2 += w * d.p.norm_squared();
        self.c_sin2 += w * d.q.norm_squared();
        let term = AxialTerm {
            weight: w,
            alpha: d.p.norm_squared() - d.q.norm_squared(),
            beta: d.c.dot(&d.q),
            pp: d.p.norm_squared(),
            qq: d.q.norm_squared(),
            cc: d.c.norm_squared(),
        };
        let scale = term.pp + term.qq + term.cc;
        if term.alpha.abs() <= 1e-14 * scale && term.beta.abs() <= 1e-14 * scale {
            return; // constant length: no axial part
        }
        if w == 0.0 {
            return;
        }
        match self.axial.iter_mut().find(|t| t.same_shape(&term)) {
            Some(t) => t.weight += w,
            None => self.axial.push(term),
        }
    }

    /// `(M, dM/dphi)` at `phi` [kg m^2, kg m^2/rad].
    #[inline]
    pub fn eval(&self, phi: f64) -> (f64, f64) {
        let (s, c) = phi.sin_cos();
        self.eval_sc(s, c)
    }

    /// [`Self::eval`] from `sin(phi)`, `cos(phi)`.
    #[inline]
    pub fn eval_sc(&self, s: f64, c: f64) -> (f64, f64) {
        let mut m = self.c_cos2 * c * c + self.c_sin2 * s * s;
        let mut dm = 2.0 * s * c * (self.c_sin2 - self.c_cos2);
        for t in &self.axial {
            let (v, dv) = t.eval(s, c);
            m -= v;
            dm -= dv;
        }
        (m, dm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::truss::TrussParams;

    #[test]
    fn a_single_bay_quantity_by_hand() {
        // Point masses only (rods massless): M = sum m |dr/dphi|^2 over hinges and sleeves.
        let mut p = TrussParams::paper_18_bay();
        p.bays = 4;
        p.masses.batten = 0.0;
        p.masses.longeron = 0.0;
        p.masses.diagonal = 0.0;
        p.masses.sleeve = 0.0;
        p.masses.hinge_5d = 0.0;
        p.masses.hinge_3d = 2.0;
        let t = Truss::new(p).unwrap();
        let phi: f64 = 0.8;
        // Square plan: B_2 = R2 (sin, cos, 0), B_3 = R2 (sin, 0, -sin), B_4 = R2 (0, cos, -sin).
        let r2 = t.r2();
        let (s, c) = phi.sin_cos();
        let v2 = r2 * r2 * (c * c + s * s);
        let v3 = r2 * r2 * (2.0 * c * c);
        let v4 = r2 * r2 * (s * s + c * c);
        let want = 2.0 * (v2 + v3 + v4);
        let (m, _) = Inertia::new(&t, Kinetics::RigidRod).eval(phi);
        assert!((m - want).abs() < 1e-12 * want);
    }
}
