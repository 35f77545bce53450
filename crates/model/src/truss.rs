//! Ring-truss kinematics (Sect. 2 of the reference, Eq. 1).
//!
//! `n` parallelograms (bays), `n >= 4` and even, `theta = 2 pi / n`. Batten `A1 B1` is
//! fixed, `B1` is the origin and `y` runs along the battens (`A_j = B_j + R1 e_y`, `A` the
//! top end). With `u_m = (cos m theta, 0, -sin m theta)`:
//!
//! ```text
//! B_j(phi) = R2 sin(phi) * sum_{k=2..j} u_{k-2} + [j even] R2 cos(phi) e_y
//! ```
//!
//! Every node is therefore of the form `r = sin(phi) P + cos(phi) Q + C` with constant
//! vectors `P` (in the x-z plane), `Q` and `C` (along `y`). The inertia and gravity models
//! exploit that to evaluate in closed form with a handful of precomputed constants.
//!
//! ## Reference
//! See `docs/model.md`, "Geometry" and "Bodies of a bay".

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::ModelError;

/// Masses of the truss parts, one of each per bay [kg].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Masses {
    /// Batten `A_j B_j`, m1 [kg], from 0 to 1e4.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 1e4))]
    pub batten: f64,
    /// Each of the two longerons of a bay, m2 [kg], from 0 to 1e4.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 1e4))]
    pub longeron: f64,
    /// Telescoping diagonal, m3 [kg], from 0 to 1e4.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 1e4))]
    pub diagonal: f64,
    /// Three-dimensional hinge at the top node `A_j`, m_t [kg], from 0 to 1e4.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 1e4))]
    pub hinge_3d: f64,
    /// Five-dimensional hinge at the bottom node `B_j`, m_f [kg], from 0 to 1e4.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 1e4))]
    pub hinge_5d: f64,
    /// Sleeve at the diagonal's midpoint, m_d [kg], from 0 to 1e4.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 1e4))]
    pub sleeve: f64,
}

/// Parameters of the ring truss, as a job gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TrussParams {
    /// Number of parallelograms n: even, from 4 to 10000.
    #[cfg_attr(
        feature = "openapi",
        schema(minimum = 4, maximum = 10_000, multiple_of = 2)
    )]
    pub bays: usize,
    /// Batten length R1 [m], from 1e-3 to 1e3.
    #[cfg_attr(feature = "openapi", schema(minimum = 1e-3, maximum = 1e3))]
    pub batten_length: f64,
    /// Longeron length R2 [m], from 1e-3 to 1e3.
    #[cfg_attr(feature = "openapi", schema(minimum = 1e-3, maximum = 1e3))]
    pub longeron_length: f64,
    /// Masses per bay [kg].
    pub masses: Masses,
}

impl TrussParams {
    /// The paper's Table 1 truss: 18 bays, R1 = 1.6 m, R2 = 0.8335 m.
    pub fn paper_18_bay() -> Self {
        Self {
            bays: 18,
            batten_length: 1.6,
            longeron_length: 0.8335,
            masses: Masses {
                batten: 0.168,
                longeron: 0.0875,
                diagonal: 0.24,
                hinge_3d: 0.36,
                hinge_5d: 0.48,
                sleeve: 0.1,
            },
        }
    }

    /// Checks every field against its physical range ([`MAX_BAYS`], [`LENGTH_RANGE`],
    /// [`MAX_PART_MASS`]); errors name the field by its JSON path below `truss`.
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.bays < 4 || !self.bays.is_multiple_of(2) || self.bays > MAX_BAYS {
            return Err(ModelError::new(
                "bays",
                format!(
                    "must be an even number from 4 to {MAX_BAYS}, got {}",
                    self.bays
                ),
            ));
        }
        length("batten_length", self.batten_length)?;
        length("longeron_length", self.longeron_length)?;
        let m = &self.masses;
        for (name, v) in [
            ("masses.batten", m.batten),
            ("masses.longeron", m.longeron),
            ("masses.diagonal", m.diagonal),
            ("masses.hinge_3d", m.hinge_3d),
            ("masses.hinge_5d", m.hinge_5d),
            ("masses.sleeve", m.sleeve),
        ] {
            if !(0.0..=MAX_PART_MASS).contains(&v) {
                return Err(ModelError::new(
                    name,
                    format!("must be a mass from 0 to {MAX_PART_MASS} kg, got {v:?}"),
                ));
            }
        }
        Ok(())
    }
}

/// Most bays of a truss [-]: far beyond any ring truss built (tens of bays), and small
/// enough that every per-bay quantity stays cheap.
pub const MAX_BAYS: usize = 10_000;

/// Range of the batten and longeron lengths [m]: a millimetre to a kilometre.
pub const LENGTH_RANGE: (f64, f64) = (1e-3, 1e3);

/// Largest mass of one part of a bay [kg].
pub const MAX_PART_MASS: f64 = 1e4;

fn length(field: &str, v: f64) -> Result<(), ModelError> {
    let (lo, hi) = LENGTH_RANGE;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ModelError::new(
            field,
            format!("must be a length from {lo} to {hi} m, got {v:?}"),
        ))
    }
}

/// Which end of a batten a node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum End {
    /// `A_j`, the end at `+R1 e_y`.
    Top,
    /// `B_j`, the end on the plan polygon.
    Bottom,
}

/// A batten end: batten `j` (1-based, `1..=n`) and which end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NodeRef {
    pub batten: usize,
    pub end: End,
}

/// Constant vectors of a node, `r(phi) = sin(phi) p + cos(phi) q + c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeForm {
    pub p: Vector3<f64>,
    pub q: Vector3<f64>,
    pub c: Vector3<f64>,
}

impl NodeForm {
    /// Position r(phi) [m].
    pub fn position(&self, phi: f64) -> Vector3<f64> {
        let (s, co) = phi.sin_cos();
        self.p * s + self.q * co + self.c
    }
    /// dr/dphi [m/rad].
    pub fn velocity(&self, phi: f64) -> Vector3<f64> {
        let (s, co) = phi.sin_cos();
        self.p * co - self.q * s
    }
    /// d2r/dphi2 [m/rad^2].
    pub fn acceleration(&self, phi: f64) -> Vector3<f64> {
        let (s, co) = phi.sin_cos();
        -self.p * s - self.q * co
    }
    fn mid(&self, other: &NodeForm) -> NodeForm {
        NodeForm {
            p: (self.p + other.p) * 0.5,
            q: (self.q + other.q) * 0.5,
            c: (self.c + other.c) * 0.5,
        }
    }
    fn diff(&self, other: &NodeForm) -> NodeForm {
        NodeForm {
            p: other.p - self.p,
            q: other.q - self.q,
            c: other.c - self.c,
        }
    }
}

/// The parts of a bay (`docs/model.md`, "Bodies of a bay").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyKind {
    Batten,
    TopLongeron,
    BottomLongeron,
    Diagonal,
    Hinge3d,
    Hinge5d,
    Sleeve,
}

impl BodyKind {
    /// Whether the body is a homogeneous rod between its two nodes (else a point mass at
    /// their midpoint, which for hinges is the node itself).
    pub fn is_rod(self) -> bool {
        matches!(
            self,
            Self::Batten | Self::TopLongeron | Self::BottomLongeron | Self::Diagonal
        )
    }
}

/// One body: a rod between `a` and `b`, or a point mass at their midpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub kind: BodyKind,
    pub bay: usize,
    pub mass: f64,
    pub a: NodeRef,
    pub b: NodeRef,
}

/// The truss geometry for any even `n`.
#[derive(Debug, Clone)]
pub struct Truss {
    params: TrussParams,
    /// `a_j = sum_{k=2..j} cos((k-2) theta)` (Eq. 43), index j-1.
    a: Vec<f64>,
    /// `b_j = sum_{k=2..j} sin((k-2) theta)` (Eq. 44), index j-1.
    b: Vec<f64>,
}

impl Truss {
    /// Builds the geometry after validating the parameters.
    pub fn new(params: TrussParams) -> Result<Self, ModelError> {
        params.validate()?;
        let n = params.bays;
        let theta = std::f64::consts::TAU / n as f64;
        let mut a = Vec::with_capacity(n);
        let mut b = Vec::with_capacity(n);
        let (mut sa, mut sb) = (0.0, 0.0);
        for j in 1..=n {
            a.push(sa);
            b.push(sb);
            // Next batten adds u_{j-1}.
            let (s, c) = ((j - 1) as f64 * theta).sin_cos();
            sa += c;
            sb += s;
        }
        Ok(Self { params, a, b })
    }

    pub fn params(&self) -> &TrussParams {
        &self.params
    }
    /// Number of bays n.
    pub fn bays(&self) -> usize {
        self.params.bays
    }
    /// Batten length R1 [m].
    pub fn r1(&self) -> f64 {
        self.params.batten_length
    }
    /// Longeron length R2 [m].
    pub fn r2(&self) -> f64 {
        self.params.longeron_length
    }

    /// Wraps a 1-based batten index: `n + 1 -> 1`.
    fn wrap(&self, j: usize) -> usize {
        (j - 1) % self.bays() + 1
    }

    /// Constant vectors of batten end `node` (1-based batten, wraps past n).
    pub fn node_form(&self, node: NodeRef) -> NodeForm {
        let j = self.wrap(node.batten);
        let r2 = self.r2();
        let even = if j.is_multiple_of(2) { 1.0 } else { 0.0 };
        let p = Vector3::new(r2 * self.a[j - 1], 0.0, -r2 * self.b[j - 1]);
        let q = Vector3::new(0.0, even * r2, 0.0);
        let c = match node.end {
            End::Top => Vector3::new(0.0, self.r1(), 0.0),
            End::Bottom => Vector3::zeros(),
        };
        NodeForm { p, q, c }
    }

    /// Position of batten end `end` of batten `batten` (1-based) at angle `phi` [m].
    pub fn node_position(&self, batten: usize, end: End, phi: f64) -> Vector3<f64> {
        self.node_form(NodeRef { batten, end }).position(phi)
    }

    /// d/dphi of that position [m/rad].
    pub fn node_velocity(&self, batten: usize, end: End, phi: f64) -> Vector3<f64> {
        self.node_form(NodeRef { batten, end }).velocity(phi)
    }

    /// Diagonal length `L_d = sqrt(R1^2 + R2^2 + 2 R1 R2 cos phi)` [m].
    pub fn diagonal_length(&self, phi: f64) -> f64 {
        let (r1, r2) = (self.r1(), self.r2());
        (r1 * r1 + r2 * r2 + 2.0 * r1 * r2 * phi.cos()).sqrt()
    }

    /// `dL_d/dphi = -R1 R2 sin(phi) / L_d` [m/rad] (negative: the diagonal shortens).
    pub fn diagonal_length_rate(&self, phi: f64) -> f64 {
        -self.r1() * self.r2() * phi.sin() / self.diagonal_length(phi)
    }

    /// Every body of the truss, bay by bay (`docs/model.md`, "Bodies of a bay").
    pub fn bodies(&self) -> Vec<Body> {
        let n = self.bays();
        let m = &self.params.masses;
        let top = |j| NodeRef {
            batten: j,
            end: End::Top,
        };
        let bottom = |j| NodeRef {
            batten: j,
            end: End::Bottom,
        };
        let mut out = Vec::with_capacity(7 * n);
        for j in 1..=n {
            let next = j % n + 1;
            let (da, db) = if j % 2 == 1 {
                (bottom(j), top(next))
            } else {
                (top(j), bottom(next))
            };
            let mut push = |kind, mass, a, b| {
                out.push(Body {
                    kind,
                    bay: j,
                    mass,
                    a,
                    b,
                })
            };
            push(BodyKind::Batten, m.batten, top(j), bottom(j));
            push(BodyKind::TopLongeron, m.longeron, top(j), top(next));
            push(
                BodyKind::BottomLongeron,
                m.longeron,
                bottom(j),
                bottom(next),
            );
            push(BodyKind::Diagonal, m.diagonal, da, db);
            push(BodyKind::Hinge3d, m.hinge_3d, top(j), top(j));
            push(BodyKind::Hinge5d, m.hinge_5d, bottom(j), bottom(j));
            push(BodyKind::Sleeve, m.sleeve, da, db);
        }
        out
    }

    /// Constant vectors of a body's centroid.
    pub fn centroid_form(&self, body: &Body) -> NodeForm {
        self.node_form(body.a).mid(&self.node_form(body.b))
    }

    /// Constant vectors of a body's end-to-end vector `b - a`.
    pub fn span_form(&self, body: &Body) -> NodeForm {
        self.node_form(body.a).diff(&self.node_form(body.b))
    }

    /// Total truss mass [kg].
    pub fn total_mass(&self) -> f64 {
        self.bodies().iter().map(|b| b.mass).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truss(n: usize) -> Truss {
        let mut p = TrussParams::paper_18_bay();
        p.bays = n;
        Truss::new(p).unwrap()
    }

    #[test]
    fn rods_keep_their_lengths_and_the_ring_closes() {
        for n in [4, 6, 12, 18, 40] {
            let t = truss(n);
            for phi in [0.1, 0.7, 1.2, std::f64::consts::FRAC_PI_2] {
                for body in t.bodies() {
                    let pa = t.node_form(body.a).position(phi);
                    let pb = t.node_form(body.b).position(phi);
                    let len = (pb - pa).norm();
                    let want = match body.kind {
                        BodyKind::Batten => t.r1(),
                        BodyKind::TopLongeron | BodyKind::BottomLongeron => t.r2(),
                        BodyKind::Diagonal | BodyKind::Sleeve => t.diagonal_length(phi),
                        BodyKind::Hinge3d | BodyKind::Hinge5d => 0.0,
                    };
                    assert!((len - want).abs() < 1e-12, "{n} {phi} {body:?}");
                }
                // B_{n+1} wraps to B_1 = origin.
                let closing = t.node_position(n + 1, End::Bottom, phi);
                assert!(closing.norm() < 1e-12);
            }
        }
    }

    #[test]
    fn deployed_ring_has_the_notes_circumradius() {
        let t = truss(18);
        let phi = std::f64::consts::FRAC_PI_2;
        let centre: Vector3<f64> = (1..=18)
            .map(|j| t.node_position(j, End::Bottom, phi))
            .sum::<Vector3<f64>>()
            / 18.0;
        let want = t.r2() / (2.0 * (std::f64::consts::PI / 18.0).sin());
        for j in 1..=18 {
            let r = t.node_position(j, End::Bottom, phi) - centre;
            assert!((r.norm() - want).abs() < 1e-12);
        }
        // 4.8 m aperture for the paper's truss (`docs/model.md`, "Geometry").
        assert!((2.0 * want - 4.8).abs() < 0.01);
    }

    #[test]
    fn node_velocity_matches_central_difference() {
        let t = truss(12);
        let h = 1e-6;
        for j in 1..=12 {
            for end in [End::Top, End::Bottom] {
                let phi = 0.9;
                let fd = (t.node_position(j, end, phi + h) - t.node_position(j, end, phi - h))
                    / (2.0 * h);
                let v = t.node_velocity(j, end, phi);
                assert!((fd - v).norm() < 1e-8);
            }
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        let mut p = TrussParams::paper_18_bay();
        p.bays = 7;
        assert_eq!(p.validate().unwrap_err().path, "bays");
        p.bays = 2;
        assert_eq!(p.validate().unwrap_err().path, "bays");
        let mut p = TrussParams::paper_18_bay();
        p.longeron_length = -1.0;
        assert_eq!(p.validate().unwrap_err().path, "longeron_length");
        let mut p = TrussParams::paper_18_bay();
        p.masses.sleeve = f64::NAN;
        assert_eq!(p.validate().unwrap_err().path, "masses.sleeve");
    }
}
