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
//! that the rim nodes of each fan are symmetric about its batten (one-sided fans leave a
//! net with twice as many rim nodes as bays, 12 bays with 3 rings say, with a compressed
//! front element after form finding). A ring count with `6 (R+1) < bays` cannot serve
//! every batten end and is rejected.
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
//! Variations: the rear net may have a lattice of its own (`rear_rings` R_r, same rules as
//! R); a tie then joins its front node to the rear free node nearest in plan (it leans by
//! at most about half a rear lattice edge), several front nodes may share a rear node, and
//! rear nodes no tie reaches are untied. `ties` ties a subset of the front nodes by ring
//! ([`TieLayout`]). An untied node cannot stay on its paraboloid (on a convex surface no
//! positive tensions balance a node), so it sits where its own elements balance it: the
//! discrete harmonic surface between the tied nodes and the rim ([`relax`]). Edge cables
//! ([`EdgeCables`]) join neighbouring batten ends `A_j A_{j+1}` (front) or `B_j B_{j+1}`
//! (rear): in this truss those ends are joined by a rigid longeron, so the cable's length
//! is `R2 = 2 rho_rim sin(pi/n)` at every angle and it keeps its design tension over the
//! whole deployment (a constant in `E_c`, no moment).
//!
//! Target tensions for form finding: `front_tension` on front elements, `rear_tension` on
//! rear elements (default `front_tension (D_f / D_r) (R+1)/(R_r+1)`, which balances the
//! ties of two uniformly tensioned nets: a triangular lattice of edge `a` and element
//! tension `t` is a membrane of stress `sqrt(3) t / a`, its pressure on the ties that
//! stress times the curvature `4 D / rho_rim^2`), ties free, edge cables `edge_tension`.
//!
//! The generator in steps: [`GenerateSpec`] validated into the design's depths, tensions
//! and stiffnesses; each net's lattice of rings `0..=R+1`, its rim's assignment to battens
//! and the plan layout that blends it into circles; the ties; the nodes (batten ends, front
//! and rear free nodes, the untied ones relaxed); the elements (front and rear lattices,
//! ties, edge cables).

mod lattice;
mod relax;
mod ties;

use serde::{Deserialize, Serialize};

pub use self::ties::{EdgeCables, TieLayout};

use self::lattice::{Hex, Lattice, LatticeEnd, Rim, hex_ring};
use super::file::{Attach, NetElement, NetFile, NetNode, NetTruss};
use crate::ModelError;
use crate::ranges::{MAX_NET_LENGTH, MAX_STIFFNESS, MAX_TENSION};
use crate::truss::{End, Truss};

/// Largest ring count the generator accepts (about 1.3e6 elements).
pub const MAX_RINGS: usize = 250;

/// Parameters of the generator (a job's `generate` object; the truss comes from the job).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct GenerateSpec {
    /// Rings of free nodes R inside the truss, `1..=250`. The paper's family has
    /// `bays = 6 (R+1)`; more rings than that give finer nets; `6 (R+1) < bays` is rejected.
    #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 250))]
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
    /// Rings of free nodes of the rear net R_r, `1..=250` with `6 (R_r+1) >= bays`. Default
    /// `rings` (both nets on one lattice, each tie straight along the ring axis).
    #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 250))]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rear_rings: Option<usize>,
    /// Which front free nodes get a tie: `"all"` (default), `"every_other_ring"` (rings R,
    /// R-2, ...) or `"rim"` (ring R only). Untied nodes of both nets sit where their own
    /// elements balance them (off the paraboloids).
    #[serde(default, skip_serializing_if = "TieLayout::is_default")]
    pub ties: TieLayout,
    /// Spring constant of the ties [N/m], > 0 and at most 1e12. Default `stiffness`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tie_stiffness: Option<f64>,
    /// Cables between neighbouring batten ends along the rim: `"none"` (default),
    /// `"front"` (tops), `"rear"` (bottoms) or `"both"`.
    #[serde(default, skip_serializing_if = "EdgeCables::is_default")]
    pub edge_cables: EdgeCables,
    /// Spring constant of the edge cables [N/m], > 0 and at most 1e12. Default `stiffness`;
    /// only with `edge_cables`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edge_stiffness: Option<f64>,
    /// Target tension of the edge cables [N], > 0 and at most 1e9. Default the target of
    /// the net whose rim they run along (`front_tension`, the rear tension); only with
    /// `edge_cables`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edge_tension: Option<f64>,
}

fn default_stiffness() -> f64 {
    15_000.0
}
fn default_front_tension() -> f64 {
    20.0
}

impl GenerateSpec {
    /// The paper's topology for `bays` bays (`rings = bays/6 - 1`, at least 1), F = 1.5 m,
    /// k = 15 N/mm, the default tensions and rear depth.
    ///
    /// ```
    /// use meshdeploy_model::net::GenerateSpec;
    ///
    /// let spec = GenerateSpec::paper(18);
    /// assert_eq!((spec.rings, spec.focal_length, spec.stiffness), (2, 1.5, 15_000.0));
    /// assert_eq!(GenerateSpec::paper(12).rings, 1);
    /// ```
    pub fn paper(bays: usize) -> Self {
        Self {
            rings: (bays / 6).saturating_sub(1).max(1),
            focal_length: 1.5,
            stiffness: default_stiffness(),
            front_tension: default_front_tension(),
            rear_tension: None,
            rear_depth: None,
            rear_rings: None,
            ties: TieLayout::All,
            tie_stiffness: None,
            edge_cables: EdgeCables::None,
            edge_stiffness: None,
            edge_tension: None,
        }
    }

    /// An upper bound of the number of elements the spec generates, before generating:
    /// `21 (R+1)^2` for one lattice (each net's `3 (R+1)(3R+2)` edges and the
    /// `3R(R+1) + 1` ties), with a rear lattice of its own `12 (R+1)^2 + 9 (R_r+1)^2`, and
    /// `12 (max(R, R_r) + 1)` more with edge cables (2n at most, `n <= 6 (R+1)`).
    pub fn elements_bound(&self) -> usize {
        let front = self.rings.saturating_add(1);
        let rear = self.rear_rings.map_or(front, |r| r.saturating_add(1));
        let square = |r: usize| r.saturating_mul(r);
        let lattices = if rear == front {
            square(front).saturating_mul(21)
        } else {
            square(front)
                .saturating_mul(12)
                .saturating_add(square(rear).saturating_mul(9))
        };
        let edges = if self.edge_cables.is_default() {
            0
        } else {
            front.max(rear).saturating_mul(12)
        };
        lattices.saturating_add(edges)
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
    /// The front paraboloid of focal length `f` [m] on a truss: its rim on the batten
    /// tops, its vertex `rho_rim^2/(4f)` below them on the ring axis.
    ///
    /// ```
    /// use meshdeploy_model::net::{NetTruss, Paraboloid};
    ///
    /// let truss = NetTruss { bays: 18, batten_length: 1.6, longeron_length: 0.8335 }.truss()?;
    /// let surface = Paraboloid::front(&truss, 1.5);
    /// let [x, z] = surface.centre;
    /// let depth = surface.rim_radius.powi(2) / (4.0 * 1.5);
    /// assert!((surface.height(x, z) - (1.6 - depth)).abs() < 1e-12);
    /// assert!((surface.height(x + surface.rim_radius, z) - 1.6).abs() < 1e-12);
    /// # Ok::<(), meshdeploy_model::ModelError>(())
    /// ```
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

/// Ring centre `c` (the mean of the `B_j` at 90 deg) in `(x, z)` [m] and the rim radius
/// `rho_rim = R2 / (2 sin(pi/n))` [m].
fn centre_and_radius(truss: &Truss) -> ([f64; 2], f64) {
    let bays = truss.bays();
    let phi = std::f64::consts::FRAC_PI_2;
    let (mut sum_x, mut sum_z) = (0.0, 0.0);
    for j in 1..=bays {
        let bottom = truss.node_position(j, End::Bottom, phi);
        sum_x += bottom.x;
        sum_z += bottom.z;
    }
    let rim_radius = truss.r2() / (2.0 * (std::f64::consts::PI / bays as f64).sin());
    ([sum_x / bays as f64, sum_z / bays as f64], rim_radius)
}

/// Builds a generated net for a truss geometry: node positions, elements with groups and
/// target tensions, no rest lengths (form finding computes them, see
/// [`super::generate_form_found`]). Error paths are relative to the generate object
/// (`rings`, `focal_length`, ...), or `truss...` for the geometry.
///
/// Node ids: the batten tops `A_j` are `1..=n`, the bottoms `B_j` `n+1..=2n`, then the
/// free front nodes and the free rear nodes, both in lattice order (ring by ring from the
/// centre). Element ids: the front lattice, the rear lattice (the same edges in the same
/// order when both nets share a lattice), one tie per tied front node, then the edge
/// cables.
///
/// # Example
///
/// The paper's 18-bay topology (2 rings) has 72 front, 72 rear and 19 tie elements, and
/// every free front node lies on the paraboloid:
///
/// ```
/// use meshdeploy_model::net::{GenerateSpec, NetTruss, Paraboloid, generate};
///
/// let geometry = NetTruss { bays: 18, batten_length: 1.6, longeron_length: 0.8335 };
/// let file = generate(&geometry, &GenerateSpec::paper(18))?;
/// let count = |group: &str| file.elements.iter().filter(|e| e.group == group).count();
/// assert_eq!((count("front"), count("rear"), count("tie")), (72, 72, 19));
/// assert_eq!(file.nodes.len(), 2 * 18 + 2 * 19);
///
/// let surface = Paraboloid::front(&geometry.truss()?, 1.5);
/// let front_nodes = &file.nodes[2 * 18..2 * 18 + 19];
/// for node in front_nodes {
///     let [x, y, z] = node.position.expect("free nodes have positions");
///     assert!((y - surface.height(x, z)).abs() < 1e-12);
/// }
/// # Ok::<(), meshdeploy_model::ModelError>(())
/// ```
pub fn generate(geom: &NetTruss, spec: &GenerateSpec) -> Result<NetFile, ModelError> {
    let truss = geom.truss().map_err(|e| e.under("truss"))?;
    check_rings("rings", spec.rings, geom.bays)?;
    let rear_rings = spec.rear_rings.unwrap_or(spec.rings);
    check_rings("rear_rings", rear_rings, geom.bays)?;
    let design = Design::new(&truss, spec, rear_rings)?;
    let battens = batten_plan(&truss);
    let front = NetLattice::new(&truss, &design, spec.rings, geom.bays, &battens);
    let rear = if rear_rings == spec.rings {
        front.clone()
    } else {
        NetLattice::new(&truss, &design, rear_rings, geom.bays, &battens)
    };
    let ties = tie_pairs(&front, &rear, spec.ties);
    let ids = NodeIds {
        bays: geom.bays,
        front: front.plan.len(),
        rear: rear.plan.len(),
    };
    let mut nodes = batten_end_nodes(geom.bays);
    let mut front_tied = vec![false; ids.front];
    let mut rear_tied = vec![false; ids.rear];
    for &(f, r) in &ties {
        front_tied[f] = true;
        rear_tied[r] = true;
    }
    nodes.extend(free_nodes(Side::Front, &front, &front_tied, &design, &ids));
    nodes.extend(free_nodes(Side::Rear, &rear, &rear_tied, &design, &ids));
    let elements = elements(&front, &rear, &ties, &ids, &design);
    Ok(NetFile {
        truss: Some(*geom),
        nodes,
        elements,
    })
}

/// Plan `(x, z)` of the batten ends at 90 deg [m], batten `j` at index `j - 1`.
fn batten_plan(truss: &Truss) -> Vec<(f64, f64)> {
    (1..=truss.bays())
        .map(|j| {
            let p = truss.node_position(j, End::Bottom, std::f64::consts::FRAC_PI_2);
            (p.x, p.z)
        })
        .collect()
}

/// One net's lattice: its edges onto the batten ends, the plan of its free nodes, and the
/// force densities `1/d` of its edges (`d` the plan length) that place its untied nodes.
#[derive(Debug, Clone)]
struct NetLattice {
    /// Rings of free nodes R.
    rings: usize,
    /// `(ring, index in the ring)` of the free nodes, in the generator's numbering.
    free: Vec<(usize, usize)>,
    /// Plan `(x, z)` of the free nodes [m].
    plan: Vec<(f64, f64)>,
    /// The lattice edges, each once.
    edges: Vec<(LatticeEnd, LatticeEnd)>,
    /// `1/d` of each edge [1/m].
    weights: Vec<f64>,
    /// Lattice edge `rho_rim/(R+1)` [m].
    edge: f64,
}

impl NetLattice {
    fn new(
        truss: &Truss,
        design: &Design,
        rings: usize,
        bays: usize,
        battens: &[(f64, f64)],
    ) -> Self {
        let lattice = Lattice::new(rings);
        let layout = PlanLayout::new(truss, design, rings);
        let free = lattice.free_nodes().to_vec();
        let plan: Vec<(f64, f64)> = free
            .iter()
            .map(|&(ring, index)| layout.position(ring, index, lattice.hex(ring, index)))
            .collect();
        let edges = lattice.edges(&Rim::new(rings, bays));
        let at = |end: LatticeEnd| match end {
            LatticeEnd::Free(i) => plan[i],
            LatticeEnd::Rim(j) => battens[j - 1],
        };
        let weights = edges
            .iter()
            .map(|&(a, b)| {
                let ((xa, za), (xb, zb)) = (at(a), at(b));
                1.0 / (xb - xa).hypot(zb - za)
            })
            .collect();
        Self {
            rings,
            free,
            plan,
            edges,
            weights,
            edge: layout.edge,
        }
    }
}

/// The ties as `(front free node, rear free node)` index pairs, in front node order: each
/// front node `layout` ties, to the rear node nearest to it in plan (the same index when
/// both nets share a lattice). With two lattices, each rear node that no such tie reaches
/// and whose nearest tied front node lies within one rear lattice edge is tied to that
/// front node too, so that a finer rear net is held where the front net is.
fn tie_pairs(front: &NetLattice, rear: &NetLattice, layout: TieLayout) -> Vec<(usize, usize)> {
    let tied: Vec<usize> = (0..front.free.len())
        .filter(|&i| layout.ties_ring(front.free[i].0, front.rings))
        .collect();
    if front.rings == rear.rings {
        return tied.into_iter().map(|i| (i, i)).collect();
    }
    let points: Vec<(f64, f64)> = tied.iter().map(|&i| front.plan[i]).collect();
    let nearest = ties::nearest_in_plan(&points, &rear.plan, rear.edge);
    let mut pairs: Vec<(usize, usize)> = tied.iter().copied().zip(nearest).collect();
    let mut reached = vec![false; rear.plan.len()];
    for &(_, r) in &pairs {
        reached[r] = true;
    }
    let loose: Vec<usize> = (0..rear.plan.len()).filter(|&r| !reached[r]).collect();
    let loose_plan: Vec<(f64, f64)> = loose.iter().map(|&r| rear.plan[r]).collect();
    let back = ties::nearest_in_plan(&loose_plan, &points, front.edge);
    for (&r, k) in loose.iter().zip(back) {
        let ((xr, zr), (xf, zf)) = (rear.plan[r], points[k]);
        if (xf - xr).hypot(zf - zr) <= rear.edge {
            pairs.push((tied[k], r));
        }
    }
    pairs.sort_unstable();
    pairs
}

/// Checks the ring count of the field `name`: `1..=MAX_RINGS`, and enough rim nodes
/// (`6 (R+1)`) to give every one of the `bays` batten ends one.
fn check_rings(name: &str, rings: usize, bays: usize) -> Result<(), ModelError> {
    if rings == 0 {
        return Err(ModelError::new(name, "must be at least 1"));
    }
    if rings > MAX_RINGS {
        return Err(ModelError::new(
            name,
            format!(
                "must be at most {MAX_RINGS} (about {:.1e} elements), got {rings}",
                (21 * MAX_RINGS * MAX_RINGS) as f64
            ),
        ));
    }
    if 6 * (rings + 1) < bays {
        return Err(ModelError::new(
            name,
            format!(
                "{rings} rings give {} rim positions, fewer than the {bays} batten ends to \
                 serve; use at least {} rings for {bays} bays",
                6 * (rings + 1),
                bays.div_ceil(6) - 1
            ),
        ));
    }
    Ok(())
}

/// `value` if it is positive and at most `max`, else an error at `name` that states the
/// range in `unit`.
fn positive(name: &str, value: f64, max: f64, unit: &str) -> Result<f64, ModelError> {
    if value > 0.0 && value <= max {
        Ok(value)
    } else {
        Err(ModelError::new(
            name,
            format!("must be above 0 and at most {max} {unit}, got {value:?}"),
        ))
    }
}

/// The validated dimensions and tensions of a generated net.
#[derive(Debug, Clone, Copy)]
struct Design {
    /// Ring centre `c` in `(x, z)` [m].
    centre: [f64; 2],
    /// Rim radius `rho_rim` [m].
    rim_radius: f64,
    /// Batten length R1 [m]: the height of the front rim.
    batten_length: f64,
    /// Depth of the front paraboloid `D_f = rho_rim^2/(4F)` [m], `< R1`.
    front_depth: f64,
    /// Depth of the rear paraboloid `D_r` [m], `< R1 - D_f`.
    rear_depth: f64,
    /// Spring constant of the front and rear elements k [N/m].
    stiffness: f64,
    /// Spring constant of the ties [N/m].
    tie_stiffness: f64,
    /// Target tension of the front elements [N].
    front_tension: f64,
    /// Target tension of the rear elements [N].
    rear_tension: f64,
    /// The edge cables, if any.
    edges: Option<EdgeDesign>,
}

/// The edge cables of a generated net.
#[derive(Debug, Clone, Copy)]
struct EdgeDesign {
    /// Along the front rim (tops) and the rear rim (bottoms).
    front: bool,
    rear: bool,
    /// Spring constant [N/m].
    stiffness: f64,
    /// Target tension [N]; `None`: the tension of the net whose rim they run along.
    tension: Option<f64>,
}

impl Design {
    /// Validates `spec` on `truss` (the ring counts are checked before; the rear net has
    /// `rear_rings`) and fills in the defaults of the rear depth and tension, the tie
    /// stiffness and the edge cables'.
    fn new(truss: &Truss, spec: &GenerateSpec, rear_rings: usize) -> Result<Self, ModelError> {
        let focal_length = positive("focal_length", spec.focal_length, MAX_NET_LENGTH, "m")?;
        let stiffness = positive("stiffness", spec.stiffness, MAX_STIFFNESS, "N/m")?;
        let front_tension = positive("front_tension", spec.front_tension, MAX_TENSION, "N")?;
        let tie_stiffness = match spec.tie_stiffness {
            Some(k) => positive("tie_stiffness", k, MAX_STIFFNESS, "N/m")?,
            None => stiffness,
        };
        let (centre, rim_radius) = centre_and_radius(truss);
        let batten_length = truss.r1();
        let front_depth = front_depth(rim_radius, batten_length, focal_length)?;
        let rear_depth = rear_depth(spec.rear_depth, front_depth, batten_length)?;
        // The ratio of the lattice edges a_r / a_f = (R+1)/(R_r+1), exactly 1 for one
        // lattice.
        let edge_ratio = (spec.rings + 1) as f64 / (rear_rings + 1) as f64;
        let rear_tension = match spec.rear_tension {
            Some(t) => positive("rear_tension", t, MAX_TENSION, "N")?,
            None => front_tension * front_depth / rear_depth * edge_ratio,
        };
        if rear_tension > MAX_TENSION {
            return Err(ModelError::new(
                "rear_tension",
                format!(
                    "the default rear tension {rear_tension:.4e} N exceeds {MAX_TENSION} N;                      give a rear_tension"
                ),
            ));
        }
        Ok(Self {
            centre,
            rim_radius,
            batten_length,
            front_depth,
            rear_depth,
            stiffness,
            tie_stiffness,
            front_tension,
            rear_tension,
            edges: edge_design(spec, stiffness)?,
        })
    }
}

/// The edge cables of `spec` (`None` without), their stiffness defaulting to the nets'
/// `stiffness`; their own stiffness or tension without `edge_cables` is an error (it would
/// change nothing).
fn edge_design(spec: &GenerateSpec, stiffness: f64) -> Result<Option<EdgeDesign>, ModelError> {
    if spec.edge_cables.is_default() {
        for (name, given) in [
            ("edge_stiffness", spec.edge_stiffness.is_some()),
            ("edge_tension", spec.edge_tension.is_some()),
        ] {
            if given {
                return Err(ModelError::new(
                    name,
                    "applies to edge cables only: set edge_cables to \"front\", \"rear\" or \"both\", or leave it out",
                ));
            }
        }
        return Ok(None);
    }
    let stiffness = match spec.edge_stiffness {
        Some(k) => positive("edge_stiffness", k, MAX_STIFFNESS, "N/m")?,
        None => stiffness,
    };
    let tension = match spec.edge_tension {
        Some(t) => Some(positive("edge_tension", t, MAX_TENSION, "N")?),
        None => None,
    };
    Ok(Some(EdgeDesign {
        front: spec.edge_cables.front(),
        rear: spec.edge_cables.rear(),
        stiffness,
        tension,
    }))
}

/// The front depth `D_f = rho_rim^2/(4F)` [m], which must be less than the batten length
/// `r1` for the front net to stay inside the truss.
fn front_depth(rim_radius: f64, r1: f64, focal_length: f64) -> Result<f64, ModelError> {
    let depth = rim_radius * rim_radius / (4.0 * focal_length);
    if depth >= r1 {
        return Err(ModelError::new(
            "focal_length",
            format!(
                "the front net would be {depth:.4} m deep, not less than the batten length \
                 {r1} m; use a focal length above {:.4} m",
                rim_radius * rim_radius / (4.0 * r1)
            ),
        ));
    }
    Ok(depth)
}

/// The rear depth `D_r` [m]: `given`, or `min(D_f/2, (R1 - D_f)/2)`; the nets must leave
/// more than `1e-3 R1` between them at the centre (the shortest tie).
fn rear_depth(given: Option<f64>, front_depth: f64, r1: f64) -> Result<f64, ModelError> {
    let depth = match given {
        Some(d) => positive("rear_depth", d, MAX_NET_LENGTH, "m")?,
        None => (0.5 * front_depth).min(0.5 * (r1 - front_depth)),
    };
    let gap = r1 - front_depth - depth;
    if gap <= 1e-3 * r1 {
        return Err(ModelError::new(
            "rear_depth",
            format!(
                "front ({front_depth:.4} m deep) and rear ({depth:.4} m deep) nets would \
                 touch: they leave {gap:.4} m at the centre of a {r1} m deep truss; use a rear \
                 depth below {:.4} m",
                r1 - front_depth - 1e-3 * r1
            ),
        ));
    }
    Ok(depth)
}

/// Cartesian coordinates of an axial lattice node for a unit edge, in the lattice's frame.
fn cartesian(hex: Hex) -> (f64, f64) {
    (
        hex.0 as f64 + 0.5 * hex.1 as f64,
        hex.1 as f64 * 0.75f64.sqrt(),
    )
}

/// The plan `(x, z)` of the lattice nodes: node `i` of ring `k` is the blend
/// `(1 - w) p_hex + w p_circle`, `w = (k/(R+1))^p`, of its place in the regular triangular
/// lattice and of its place on the circle of radius `rho_rim k/(R+1)` at angle
/// `alpha_1 + s 2 pi i/(6k)`. The inside is near-regular (near-uniform tensions) and ring
/// `R+1` falls on the battens.
#[derive(Debug, Clone, Copy)]
struct PlanLayout {
    /// Ring centre `c` in `(x, z)` [m].
    centre: [f64; 2],
    /// Angle `alpha_1` of batten 1 about the centre [rad].
    batten_angle: f64,
    /// Sense `s` in which the batten index grows about the centre, +1 or -1.
    sense: f64,
    /// Sense of the lattice's ring walk in its own frame, +1 or -1.
    walk_sense: f64,
    /// Angle of the first node of ring 1 in the lattice's frame [rad]: where the walk,
    /// turned onto batten 1, starts.
    walk_start: f64,
    /// Lattice edge `rho_rim/(R+1)` [m].
    edge: f64,
    /// Blend exponent `p = 3 + R/10` [-]: it grows with the ring count so that the
    /// transition from hexagon to circle stays within the outer rings, where it keeps the
    /// form-found tensions of large nets positive.
    blend: f64,
    /// The rim ring `R+1`.
    rim_ring: usize,
}

impl PlanLayout {
    fn new(truss: &Truss, design: &Design, rings: usize) -> Self {
        let centre = design.centre;
        let angle = |j: usize| {
            let bottom = truss.node_position(j, End::Bottom, std::f64::consts::FRAC_PI_2);
            (bottom.z - centre[1]).atan2(bottom.x - centre[0])
        };
        let batten_angle = angle(1);
        // The sign of the turn from batten 1 to batten 2.
        let turn = (angle(2) - batten_angle).sin();
        let first_ring = hex_ring(1);
        let (first_x, first_y) = cartesian(first_ring[0]);
        let (second_x, second_y) = cartesian(first_ring[1]);
        Self {
            centre,
            batten_angle,
            sense: if turn >= 0.0 { 1.0 } else { -1.0 },
            walk_sense: if first_x * second_y - first_y * second_x >= 0.0 {
                1.0
            } else {
                -1.0
            },
            walk_start: first_y.atan2(first_x),
            edge: design.rim_radius / (rings + 1) as f64,
            blend: 3.0 + rings as f64 / 10.0,
            rim_ring: rings + 1,
        }
    }

    /// Plan position `(x, z)` [m] of node `index` of `ring`, whose axial coordinates are
    /// `hex`.
    fn position(&self, ring: usize, index: usize, hex: Hex) -> (f64, f64) {
        if ring == 0 {
            return (self.centre[0], self.centre[1]);
        }
        let (hex_x, hex_y) = cartesian(hex);
        let lattice_radius = self.edge * (hex_x * hex_x + hex_y * hex_y).sqrt();
        let lattice_angle = self.batten_angle
            + self.sense * self.walk_sense * (hex_y.atan2(hex_x) - self.walk_start);
        let circle_radius = self.edge * ring as f64;
        let circle_angle = self.batten_angle
            + self.sense * std::f64::consts::TAU * index as f64 / (6 * ring) as f64;
        let w = (ring as f64 / self.rim_ring as f64).powf(self.blend);
        let (lattice_x, lattice_z) = (
            lattice_radius * lattice_angle.cos(),
            lattice_radius * lattice_angle.sin(),
        );
        let (circle_x, circle_z) = (
            circle_radius * circle_angle.cos(),
            circle_radius * circle_angle.sin(),
        );
        (
            self.centre[0] + (1.0 - w) * lattice_x + w * circle_x,
            self.centre[1] + (1.0 - w) * lattice_z + w * circle_z,
        )
    }
}

/// The two nets of a generated net, each on its own paraboloid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Front,
    Rear,
}

impl Side {
    /// The element group of the side's lattice edges.
    fn group(self) -> &'static str {
        match self {
            Side::Front => "front",
            Side::Rear => "rear",
        }
    }
}

/// The node ids of a generated net.
#[derive(Debug, Clone, Copy)]
struct NodeIds {
    /// Batten count n: tops `1..=n`, bottoms `n+1..=2n`.
    bays: usize,
    /// Free nodes of the front net and of the rear net.
    front: usize,
    rear: usize,
}

impl NodeIds {
    /// The id of free node `i` of `side`.
    fn free(&self, side: Side, i: usize) -> u64 {
        match side {
            Side::Front => (2 * self.bays + 1 + i) as u64,
            Side::Rear => (2 * self.bays + 1 + self.front + i) as u64,
        }
    }

    /// The id of a lattice edge end on `side`: the front net's rim is the batten tops, the
    /// rear net's the bottoms.
    fn of(&self, side: Side, end: LatticeEnd) -> u64 {
        match (end, side) {
            (LatticeEnd::Rim(j), Side::Front) => j as u64,
            (LatticeEnd::Rim(j), Side::Rear) => (self.bays + j) as u64,
            (LatticeEnd::Free(i), side) => self.free(side, i),
        }
    }
}

/// The boundary nodes: the tops `A_j` (ids `1..=n`), then the bottoms `B_j`.
fn batten_end_nodes(bays: usize) -> Vec<NetNode> {
    let attached = |id: usize, batten: usize, end: End| NetNode {
        id: id as u64,
        position: None,
        attach: Some(Attach { batten, end }),
    };
    let tops = (1..=bays).map(|j| attached(j, j, End::Top));
    let bottoms = (1..=bays).map(|j| attached(bays + j, j, End::Bottom));
    tops.chain(bottoms).collect()
}

/// The free nodes of one side's `net`: the tied ones (`tied`) on the side's paraboloid,
/// the front's `y = R1 - D_f (1 - rho^2/rho_rim^2)`, the rear's `y = D_r (1 -
/// rho^2/rho_rim^2)`; the untied ones where their elements balance them ([`relax`]).
fn free_nodes(
    side: Side,
    net: &NetLattice,
    tied: &[bool],
    design: &Design,
    ids: &NodeIds,
) -> Vec<NetNode> {
    let [centre_x, centre_z] = design.centre;
    let height = |&(x, z): &(f64, f64)| {
        let rho = ((x - centre_x).powi(2) + (z - centre_z).powi(2)).sqrt();
        let shape = 1.0 - (rho / design.rim_radius).powi(2);
        match side {
            Side::Front => design.batten_length - design.front_depth * shape,
            Side::Rear => design.rear_depth * shape,
        }
    };
    let fixed: Vec<Option<f64>> = net
        .plan
        .iter()
        .zip(tied)
        .map(|(p, &t)| t.then(|| height(p)))
        .collect();
    let rim_height = match side {
        Side::Front => design.batten_length,
        Side::Rear => 0.0,
    };
    let heights = relax::relaxed_heights(&fixed, &net.edges, &net.weights, rim_height);
    net.plan
        .iter()
        .zip(heights)
        .enumerate()
        .map(|(i, (&(x, z), y))| NetNode {
            id: ids.free(side, i),
            position: Some([x, y, z]),
            attach: None,
        })
        .collect()
}

/// The elements, ids from 1: the front lattice's edges (group `front`, the front target
/// tension), the rear lattice's (`rear`), the ties (`tie`, no target) in front node order,
/// then the edge cables (`front_edge` `A_j A_{j+1}`, then `rear_edge` `B_j B_{j+1}`).
fn elements(
    front: &NetLattice,
    rear: &NetLattice,
    ties: &[(usize, usize)],
    ids: &NodeIds,
    design: &Design,
) -> Vec<NetElement> {
    let element = |nodes: [u64; 2], stiffness: f64, group: &str, target: Option<f64>| NetElement {
        id: 0,
        nodes,
        rest_length: None,
        stiffness,
        group: group.to_string(),
        target_tension: target,
    };
    let mut elements = Vec::with_capacity(front.edges.len() + rear.edges.len() + ties.len());
    for (side, net, tension) in [
        (Side::Front, front, design.front_tension),
        (Side::Rear, rear, design.rear_tension),
    ] {
        for &(a, b) in &net.edges {
            let nodes = [ids.of(side, a), ids.of(side, b)];
            elements.push(element(
                nodes,
                design.stiffness,
                side.group(),
                Some(tension),
            ));
        }
    }
    for &(f, r) in ties {
        let nodes = [ids.free(Side::Front, f), ids.free(Side::Rear, r)];
        elements.push(element(nodes, design.tie_stiffness, "tie", None));
    }
    if let Some(edge) = design.edges {
        let n = ids.bays as u64;
        for (on, offset, group, net_tension) in [
            (edge.front, 0, "front_edge", design.front_tension),
            (edge.rear, n, "rear_edge", design.rear_tension),
        ] {
            if on {
                for j in 1..=n {
                    let nodes = [offset + j, offset + j % n + 1];
                    let target = edge.tension.unwrap_or(net_tension);
                    elements.push(element(nodes, edge.stiffness, group, Some(target)));
                }
            }
        }
    }
    for (id, element) in (1u64..).zip(&mut elements) {
        element.id = id;
    }
    elements
}
