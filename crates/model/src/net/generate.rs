//! Parametric AstroMesh-style nets: front net, rear net and tension ties.
//!
//! Each net is a triangulated (three-direction) hexagonal lattice. Lattice ring `k` has
//! `6k` nodes (ring 0 is the centre); rings `1..=R` are free nodes and ring `R+1` stands for
//! the rim. In the paper's family, `bays = 6 (R+1)`, ring `R+1` is the batten ends
//! themselves and lattice edges between two batten ends are left out; 18 bays with 2 rings
//! give 72 + 72 + 19 = 163 elements, 12 bays with 1 ring 30 + 30 + 7 = 67 (Tables 2 and 4).
//! For finer nets (`bays < 6 (R+1)`) each rim lattice node is replaced by the nearest
//! batten end in angle, so several edges of ring `R` fan into one batten end (duplicates
//! merged); a rim node halfway between two batten ends goes to the odd-numbered one, so
//! that the rim nodes of each fan are symmetric about its batten (always rounding up gave
//! one-sided fans, and every net with twice as many rim nodes as bays, 12 bays with 3 rings
//! say, form-found to a compressed front element). A ring count with `6 (R+1) < bays` cannot
//! serve every batten end and is rejected.
//!
//! Geometry (the truss frame at `phi = 90 deg`: tops at `y = R1`, bottoms at `y = 0`, on a
//! circle of radius `rho_rim = R2 / (2 sin(pi/n))` about the ring centre `c`, the mean of the
//! `B_j`): in plan, node `i` of lattice ring `k` is the blend `(1 - w) p_hex + w p_circle`,
//! `w = (k/(R+1))^p`, `p = 3 + R/10`, of its place in the regular triangular lattice of edge
//! `rho_rim/(R+1)` and of the point at radius `rho_rim k/(R+1)` and angle
//! `alpha_1 + s 2 pi i/(6k)` (`alpha_1` the angle of batten 1 about `c`, `s` the sense in
//! which the batten index grows): near-regular inside (near-uniform tensions), circular at
//! the rim, and ring `R+1` falls on the battens. The front net lies
//! on the paraboloid of focal length `F` about the ring axis, rim at the tops:
//! `y = R1 - D_f (1 - rho^2/rho_rim^2)`, `D_f = rho_rim^2/(4F)` (vertex toward the rear net).
//! The rear net is the shallower mirror image with its rim at the bottoms:
//! `y = D_r (1 - rho^2/rho_rim^2)` (vertex toward the front net). Default
//! `D_r = min(D_f/2, (R1 - D_f)/2)`. Each front free node is tied along `y` to the rear node
//! below it; the smallest tie, at the centre, is `R1 - D_f - D_r`, which must be positive.
//!
//! Target tensions for form finding: `front_tension` on front elements, `rear_tension` on
//! rear elements (default `front_tension D_f / D_r`, which balances the ties of two
//! uniformly tensioned nets of the same lattice), ties free.

use std::collections::{HashMap, HashSet};

use serde::{Deserialize, Serialize};

use super::file::{Attach, NetElement, NetFile, NetNode, NetTruss};
use crate::ModelError;
use crate::truss::{End, Truss};

/// Largest ring count the generator accepts (about 1.3e6 elements).
pub const MAX_RINGS: usize = 250;

/// Parameters of the generator (a job's `generate` object; the truss comes from the job).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateSpec {
    /// Rings of free nodes R inside the truss, `1..=250`. The paper's family has
    /// `bays = 6 (R+1)`; more rings than that give finer nets; `6 (R+1) < bays` is rejected.
    pub rings: usize,
    /// Focal length F of the front paraboloid [m], > 0, with `D_f = rho_rim^2/(4F) < R1`.
    pub focal_length: f64,
    /// Spring constant of every element k [N/m], > 0. Default 15000 (15 N/mm, the paper's).
    #[serde(default = "default_stiffness")]
    pub stiffness: f64,
    /// Target tension of the front elements [N], > 0. Default 20.
    #[serde(default = "default_front_tension")]
    pub front_tension: f64,
    /// Target tension of the rear elements [N], > 0. Default `front_tension D_f / D_r`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rear_tension: Option<f64>,
    /// Depth of the rear paraboloid D_r [m], > 0 and `< R1 - D_f`. Default
    /// `min(D_f/2, (R1 - D_f)/2)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rear_depth: Option<f64>,
}

fn default_stiffness() -> f64 {
    15_000.0
}
fn default_front_tension() -> f64 {
    20.0
}

impl GenerateSpec {
    /// The paper's topology for `bays` bays (`rings = bays/6 - 1`), F = 1.5 m, k = 15 N/mm.
    pub fn paper(bays: usize) -> Self {
        Self {
            rings: (bays / 6).saturating_sub(1).max(1),
            focal_length: 1.5,
            stiffness: default_stiffness(),
            front_tension: default_front_tension(),
            rear_tension: None,
            rear_depth: None,
        }
    }
}

/// The surface the front net is designed on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Paraboloid {
    /// Ring centre `(x, z)` [m].
    pub centre: [f64; 2],
    /// Rim height (`y` of the batten tops) [m].
    pub rim_height: f64,
    /// Rim radius [m].
    pub rim_radius: f64,
    /// Focal length [m].
    pub focal_length: f64,
}

impl Paraboloid {
    /// The front paraboloid of focal length `f` on a truss.
    pub fn front(truss: &Truss, f: f64) -> Self {
        let (c, rho) = centre_and_radius(truss);
        Self {
            centre: c,
            rim_height: truss.r1(),
            rim_radius: rho,
            focal_length: f,
        }
    }
    /// Height of the surface above `(x, z)` [m].
    pub fn height(&self, x: f64, z: f64) -> f64 {
        let (dx, dz) = (x - self.centre[0], z - self.centre[1]);
        self.rim_height - (self.rim_radius.powi(2) - dx * dx - dz * dz) / (4.0 * self.focal_length)
    }
}

/// Ring centre (mean of the `B_j` at 90 deg) in `(x, z)` and the rim radius.
fn centre_and_radius(truss: &Truss) -> ([f64; 2], f64) {
    let n = truss.bays();
    let phi = std::f64::consts::FRAC_PI_2;
    let (mut cx, mut cz) = (0.0, 0.0);
    for j in 1..=n {
        let b = truss.node_position(j, End::Bottom, phi);
        cx += b.x;
        cz += b.z;
    }
    let rho = truss.r2() / (2.0 * (std::f64::consts::PI / n as f64).sin());
    ([cx / n as f64, cz / n as f64], rho)
}

/// Axial hex directions; ring walks start at `k * DIRS[4]`.
const DIRS: [(i64, i64); 6] = [(1, 0), (1, -1), (0, -1), (-1, 0), (-1, 1), (0, 1)];

fn hex_ring(k: i64) -> Vec<(i64, i64)> {
    if k == 0 {
        return vec![(0, 0)];
    }
    let mut out = Vec::with_capacity(6 * k as usize);
    let mut h = (DIRS[4].0 * k, DIRS[4].1 * k);
    for d in DIRS {
        for _ in 0..k {
            out.push(h);
            h = (h.0 + d.0, h.1 + d.1);
        }
    }
    out
}

/// An end of a lattice edge: a free node (index) or the batten end of a rim node (batten).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum LatticeEnd {
    Free(usize),
    Rim(usize),
}

fn hex_distance(h: (i64, i64)) -> i64 {
    (h.0.abs() + h.1.abs() + (h.0 + h.1).abs()) / 2
}

/// Builds a generated net for a truss geometry: node positions, elements with groups and
/// target tensions, no rest lengths (form finding computes them). Error paths are relative
/// to the generate object (`rings`, `focal_length`, ...).
///
/// ```
/// use meshdeploy_model::net::{GenerateSpec, NetTruss, generate};
/// use meshdeploy_model::truss::{Truss, TrussParams};
///
/// // One ring of hexagons on a 12-bay truss of 4.8 m aperture.
/// let mut params = TrussParams::paper_18_bay();
/// params.bays = 12;
/// params.longeron_length = 4.8 * (std::f64::consts::PI / 12.0).sin();
/// let truss = Truss::new(params)?;
/// let spec = GenerateSpec::paper(12);
/// assert_eq!(spec.rings, 1);
/// let file = generate(&NetTruss::of(&truss), &spec)?;
///
/// // A rim node at both ends of every batten, 14 free nodes; 30 front elements, 30 rear,
/// // 7 ties between them.
/// let attached = file.nodes.iter().filter(|n| n.attach.is_some()).count();
/// assert_eq!((file.nodes.len(), attached, file.elements.len()), (38, 24, 67));
/// let in_group = |g: &str| file.elements.iter().filter(|e| e.group == g).count();
/// assert_eq!((in_group("front"), in_group("rear"), in_group("tie")), (30, 30, 7));
/// // No rest lengths yet (form finding sets them); the ties have no target tension.
/// assert!(file.elements.iter().all(|e| e.rest_length.is_none()));
/// assert!(
///     file.elements
///         .iter()
///         .all(|e| (e.group == "tie") == e.target_tension.is_none())
/// );
/// # Ok::<(), meshdeploy_model::ModelError>(())
/// ```
pub fn generate(geom: &NetTruss, spec: &GenerateSpec) -> Result<NetFile, ModelError> {
    let truss = geom.truss().map_err(|e| e.under("truss"))?;
    let n = geom.bays;
    let r = spec.rings;
    if r == 0 {
        return Err(ModelError::new("rings", "must be at least 1"));
    }
    if r > MAX_RINGS {
        return Err(ModelError::new(
            "rings",
            format!(
                "must be at most {MAX_RINGS} (about {:.1e} elements), got {r}",
                (21 * MAX_RINGS * MAX_RINGS) as f64
            ),
        ));
    }
    if 6 * (r + 1) < n {
        return Err(ModelError::new(
            "rings",
            format!(
                "{r} rings give {} rim positions, fewer than the {n} batten ends to serve; \
                 use at least {} rings for {n} bays",
                6 * (r + 1),
                n.div_ceil(6) - 1
            ),
        ));
    }
    let pos = |name: &str, v: f64, unit: &str| -> Result<f64, ModelError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(ModelError::new(
                name,
                format!("must be a finite value > 0 {unit}, got {v}"),
            ))
        }
    };
    let f = pos("focal_length", spec.focal_length, "m")?;
    let k = pos("stiffness", spec.stiffness, "N/m")?;
    let t_front = pos("front_tension", spec.front_tension, "N")?;
    let (centre, rho_rim) = centre_and_radius(&truss);
    let r1 = truss.r1();
    let d_front = rho_rim * rho_rim / (4.0 * f);
    if d_front >= r1 {
        return Err(ModelError::new(
            "focal_length",
            format!(
                "the front net would be {d_front:.4} m deep, not less than the batten length \
                 {r1} m; use a focal length above {:.4} m",
                rho_rim * rho_rim / (4.0 * r1)
            ),
        ));
    }
    let d_rear = match spec.rear_depth {
        Some(d) => pos("rear_depth", d, "m")?,
        None => (0.5 * d_front).min(0.5 * (r1 - d_front)),
    };
    let gap = r1 - d_front - d_rear;
    if gap <= 1e-3 * r1 {
        return Err(ModelError::new(
            "rear_depth",
            format!(
                "front ({d_front:.4} m deep) and rear ({d_rear:.4} m deep) nets would touch: \
                 they leave {gap:.4} m at the centre of a {r1} m deep truss; use a rear depth \
                 below {:.4} m",
                r1 - d_front - 1e-3 * r1
            ),
        ));
    }
    let t_rear = match spec.rear_tension {
        Some(t) => pos("rear_tension", t, "N")?,
        None => t_front * d_front / d_rear,
    };

    // Batten angles about the centre and the sense s in which the index grows.
    let angle = |j: usize| {
        let b = truss.node_position(j, End::Bottom, std::f64::consts::FRAC_PI_2);
        (b.z - centre[1]).atan2(b.x - centre[0])
    };
    let alpha1 = angle(1);
    let step = (angle(2) - alpha1).sin(); // sign of the turn from batten 1 to 2
    let s = if step >= 0.0 { 1.0 } else { -1.0 };
    let tau = std::f64::consts::TAU;

    // Lattice nodes of rings 0..=R+1 with (ring, index).
    let mut lattice: HashMap<(i64, i64), (usize, usize)> = HashMap::new();
    let mut free_order: Vec<(usize, usize)> = Vec::new();
    for ring in 0..=(r + 1) {
        for (i, h) in hex_ring(ring as i64).into_iter().enumerate() {
            lattice.insert(h, (ring, i));
            if ring <= r {
                free_order.push((ring, i));
            }
        }
    }
    let free_index: HashMap<(usize, usize), usize> = free_order
        .iter()
        .enumerate()
        .map(|(i, &ri)| (ri, i))
        .collect();
    let rim = 6 * (r + 1);
    // Batten of rim lattice node i (nearest in angle, halfway to the odd-numbered one;
    // exact in the paper's family).
    let batten_of = |i: usize| -> usize {
        let (q, rem) = (i * n / rim, i * n % rim);
        let nearest = match (2 * rem).cmp(&rim) {
            std::cmp::Ordering::Less => q,
            std::cmp::Ordering::Greater => q + 1,
            std::cmp::Ordering::Equal => q + q % 2,
        };
        nearest % n + 1
    };

    // Plan position of lattice node (ring, index): the regular triangular lattice (edge
    // rho_rim/(R+1)) blended into the circular rings, weight (ring/(R+1))^p, so the inside
    // is near-regular (near-uniform tension) and ring R+1 falls on the battens.
    let edge = rho_rim / (r + 1) as f64;
    // The blend exponent grows with the ring count so that the transition from hexagon to
    // circle stays within the outer rings (large nets form-find to all-positive tensions).
    let blend = 3.0 + r as f64 / 10.0;
    let corner0 = hex_ring(1)[0];
    let cart = |h: (i64, i64)| (h.0 as f64 + 0.5 * h.1 as f64, h.1 as f64 * 0.75f64.sqrt());
    let (c0x, c0y) = cart(corner0);
    let theta0 = c0y.atan2(c0x);
    let (c1x, c1y) = cart(hex_ring(1)[1]);
    let walk = if c0x * c1y - c0y * c1x >= 0.0 {
        1.0
    } else {
        -1.0
    };
    let rings: Vec<Vec<(i64, i64)>> = (0..=r + 1).map(|k| hex_ring(k as i64)).collect();
    let plan = |ring: usize, idx: usize| -> (f64, f64) {
        if ring == 0 {
            return (centre[0], centre[1]);
        }
        let (hx, hy) = cart(rings[ring][idx]);
        let rho_h = edge * (hx * hx + hy * hy).sqrt();
        let a_h = alpha1 + s * walk * (hy.atan2(hx) - theta0);
        let rho_c = edge * ring as f64;
        let a_c = alpha1 + s * tau * idx as f64 / (6 * ring) as f64;
        let w = (ring as f64 / (r + 1) as f64).powf(blend);
        let (xh, zh) = (rho_h * a_h.cos(), rho_h * a_h.sin());
        let (xc, zc) = (rho_c * a_c.cos(), rho_c * a_c.sin());
        (
            centre[0] + (1.0 - w) * xh + w * xc,
            centre[1] + (1.0 - w) * zh + w * zc,
        )
    };

    let mut nodes = Vec::new();
    for j in 1..=n {
        nodes.push(NetNode {
            id: j as u64,
            position: None,
            attach: Some(Attach {
                batten: j,
                end: End::Top,
            }),
        });
    }
    for j in 1..=n {
        nodes.push(NetNode {
            id: (n + j) as u64,
            position: None,
            attach: Some(Attach {
                batten: j,
                end: End::Bottom,
            }),
        });
    }
    let nfree = free_order.len();
    let front_id = |i: usize| (2 * n + 1 + i) as u64;
    let rear_id = |i: usize| (2 * n + 1 + nfree + i) as u64;
    let mut front_nodes = Vec::with_capacity(nfree);
    let mut rear_nodes = Vec::with_capacity(nfree);
    for (i, &(ring, idx)) in free_order.iter().enumerate() {
        let (x, z) = plan(ring, idx);
        let rho = ((x - centre[0]).powi(2) + (z - centre[1]).powi(2)).sqrt();
        let shape = 1.0 - (rho / rho_rim).powi(2);
        front_nodes.push(NetNode {
            id: front_id(i),
            position: Some([x, r1 - d_front * shape, z]),
            attach: None,
        });
        rear_nodes.push(NetNode {
            id: rear_id(i),
            position: Some([x, d_rear * shape, z]),
            attach: None,
        });
    }
    nodes.extend(front_nodes);
    nodes.extend(rear_nodes);

    // Lattice edges, each once (three of the six directions), none between two rim nodes.
    let lattice_end = |ring: usize, i: usize| -> LatticeEnd {
        if ring == r + 1 {
            LatticeEnd::Rim(batten_of(i))
        } else {
            LatticeEnd::Free(free_index[&(ring, i)])
        }
    };
    let mut edges: Vec<(LatticeEnd, LatticeEnd)> = Vec::new();
    let mut seen: HashSet<(LatticeEnd, LatticeEnd)> = HashSet::new();
    for ring in 0..=(r + 1) {
        for h in hex_ring(ring as i64) {
            for d in &DIRS[0..3] {
                let g = (h.0 + d.0, h.1 + d.1);
                if hex_distance(g) > (r + 1) as i64 {
                    continue;
                }
                let (ra, ia) = lattice[&h];
                let (rb, ib) = lattice[&g];
                if ra == r + 1 && rb == r + 1 {
                    continue;
                }
                let (ea, eb) = (lattice_end(ra, ia), lattice_end(rb, ib));
                // Rim ends merged onto one batten end make duplicates: keep one.
                if seen.insert((ea.min(eb), ea.max(eb))) {
                    edges.push((ea, eb));
                }
            }
        }
    }
    let mut elements = Vec::new();
    let mut next_id = 1u64;
    for (group, tension) in [("front", t_front), ("rear", t_rear)] {
        let map = |e: LatticeEnd| -> u64 {
            match (e, group == "front") {
                (LatticeEnd::Rim(j), true) => j as u64,
                (LatticeEnd::Rim(j), false) => (n + j) as u64,
                (LatticeEnd::Free(i), true) => front_id(i),
                (LatticeEnd::Free(i), false) => rear_id(i),
            }
        };
        for &(a, b) in &edges {
            elements.push(NetElement {
                id: next_id,
                nodes: [map(a), map(b)],
                rest_length: None,
                stiffness: k,
                group: group.to_string(),
                target_tension: Some(tension),
            });
            next_id += 1;
        }
    }
    for i in 0..nfree {
        elements.push(NetElement {
            id: next_id,
            nodes: [front_id(i), rear_id(i)],
            rest_length: None,
            stiffness: k,
            group: "tie".to_string(),
            target_tension: None,
        });
        next_id += 1;
    }
    Ok(NetFile {
        truss: Some(*geom),
        nodes,
        elements,
    })
}
