//! The state of a job's cable net at one deployment angle, for drawing: node positions,
//! element tensions and lengths, the net's elastic energy and the truss's joints and
//! members at that angle ([`NetState`], from [`PreparedJob::net_state`]).
//!
//! The state is the one the job's own deployment continuation reaches: the net is solved
//! by [`equilibria_at`] from the design state at 90 deg down to the job's lowest curve
//! angle (the continuation of the job's run, with its options), and the requested angle is
//! solved warm-started from the curve's state nearest it (taken as it is when the curve
//! kept that very angle). So its energy is the job's `E_c(phi)` at the curve's solved
//! angles, and within the curve's interpolation tolerance between them. A generated net is
//! form-found first, as a run does; this is CPU work of the size of the job's net curve.

use serde::{Deserialize, Serialize};

use crate::net::PreparedNet;
use crate::{EngineError, JobError, PreparedJob, RunContext};
use meshdeploy_model::motion::Motion;
use meshdeploy_model::net::file::NodeIndex;
use meshdeploy_model::net::{
    Attach, Callbacks, CurveError, EquilibriumSolver, SolverOptions, equilibria_at,
};
use meshdeploy_model::truss::{BodyKind, End, Truss};

/// A node of the net at the angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NetStateNode {
    /// Node id, as the net file (or the generator) gives it.
    pub id: u64,
    /// Position [m], in the truss's frame (y along the battens).
    pub x: f64,
    pub y: f64,
    pub z: f64,
    /// `true` for a free node (placed by the equilibrium), `false` for a boundary node.
    pub free: bool,
    /// The batten end a boundary node is attached to (it moves with the truss); absent
    /// for a free node.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attach: Option<Attach>,
}

/// An element of the net at the angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NetStateElement {
    /// Element id.
    pub id: u64,
    /// Ids of its two nodes `[a, b]`.
    pub nodes: [u64; 2],
    /// Its group as the net records it (`front`, `rear`, `tie`, `edge` for a generated
    /// net; free text for an inline one).
    pub group: String,
    /// Tension [N]: `stiffness * (length - rest_length)` when taut, 0 when slack.
    pub tension: f64,
    /// Whether the element is stretched (`length > rest_length`).
    pub taut: bool,
    /// Distance between its nodes [m].
    pub length: f64,
    /// Rest length [m].
    pub rest_length: f64,
    /// Spring constant [N/m].
    pub stiffness: f64,
}

/// A joint of the truss (a batten end) at the angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TrussJoint {
    /// Batten index, 1-based, `1..=bays`.
    pub batten: usize,
    /// `top` (A_j) or `bottom` (B_j).
    pub end: End,
    /// Position [m].
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// A member of the truss: a rod between two joints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TrussMember {
    /// `batten`, `top_longeron`, `bottom_longeron` or `diagonal`.
    pub kind: String,
    /// Bay of the member, 1-based.
    pub bay: usize,
    /// Indices into `joints` of its two ends.
    pub joints: [usize; 2],
}

/// The truss at the angle, for drawing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TrussState {
    /// Every batten end: batten 1 top, batten 1 bottom, batten 2 top, ...
    pub joints: Vec<TrussJoint>,
    /// Battens, longerons and diagonals, bay by bay.
    pub members: Vec<TrussMember>,
}

/// The cable net of a job at one deployment angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NetState {
    /// The deployment angle [deg].
    pub phi_deg: f64,
    /// The angles this job's net can be asked at, `[lowest, 90]` [deg]: the motion's
    /// angle range, up to the design angle.
    pub phi_range_deg: [f64; 2],
    /// Elastic energy of the net `sum 0.5 k (L - l)^2` over the taut elements [J].
    pub energy: f64,
    /// Elements that are slack (tension 0).
    pub slack_elements: usize,
    /// Largest free-node force residual of the solved state [N].
    pub max_residual: f64,
    /// Free nodes in file order, then boundary nodes in file order.
    pub nodes: Vec<NetStateNode>,
    /// Elements in file order.
    pub elements: Vec<NetStateElement>,
    /// The truss at the angle.
    pub truss: TrussState,
}

/// Why a net state cannot be given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NetStateError {
    /// The job has no cable net (its `elastic` is another model).
    #[error("elastic.cable_net: {0}")]
    NoNet(String),
    /// The angle is not finite or outside the job's range: `path` is `phi_deg`.
    #[error("{0}")]
    Angle(JobError),
    /// Form finding or the solve failed, or the computation was cancelled.
    #[error("{0}")]
    Engine(#[from] EngineError),
}

/// The angle range of a net state [deg]: from the motion's lowest angle to the design
/// angle 90 deg (a job with a net never goes beyond it).
fn phi_range_deg(motion: &Motion) -> [f64; 2] {
    let (lo, _) = motion.angle_range();
    [lo.to_degrees(), 90.0]
}

/// `phi_deg` checked against `range` [deg]; the error names `phi_deg` and the range.
fn check_angle(phi_deg: f64, range: [f64; 2]) -> Result<(), NetStateError> {
    if phi_deg.is_finite() && phi_deg >= range[0] && phi_deg <= range[1] {
        return Ok(());
    }
    Err(NetStateError::Angle(JobError {
        path: "phi_deg".into(),
        message: format!(
            "must be a number of degrees in the job's deployment range [{}, {}], got {phi_deg}",
            range[0], range[1]
        ),
    }))
}

impl PreparedJob {
    /// The angle range of [`PreparedJob::net_state`] [deg], for a job with a cable net.
    pub fn net_phi_range_deg(&self) -> Option<[f64; 2]> {
        self.net().map(|_| phi_range_deg(self.motion()))
    }

    /// The job's cable net in equilibrium at `phi_deg` (see the module documentation).
    /// The angle is checked before anything is solved; `ctx`'s cancel flag is read before
    /// every solver iteration. Errors: [`NetStateError::NoNet`] for a job without a cable
    /// net, [`NetStateError::Angle`] for an angle outside the range, else the engine's.
    pub fn net_state(&self, phi_deg: f64, ctx: &RunContext) -> Result<NetState, NetStateError> {
        let Some(prepared) = self.net() else {
            return Err(NetStateError::NoNet(
                "the job has no cable net (its `elastic` model is not `cable_net`)".into(),
            ));
        };
        let range = phi_range_deg(self.motion());
        check_angle(phi_deg, range)?;
        ctx.check()?;
        solve_at(prepared, self.motion(), phi_deg, range, ctx)
    }
}

fn numerical(e: impl std::fmt::Display) -> EngineError {
    EngineError::Numerical(format!("cable net: {e}"))
}

fn solve_at(
    prepared: &PreparedNet,
    motion: &Motion,
    phi_deg: f64,
    range: [f64; 2],
    ctx: &RunContext,
) -> Result<NetState, NetStateError> {
    let solvable = prepared.solvable().map_err(EngineError::from)?;
    let net = &solvable.net;
    let truss = prepared.truss();
    // The job's curve runs down to `phi_start` with these options: asking for it too makes
    // the continuation that of the run. (The clamp only moves an angle at the ends of the
    // range that its conversion from degrees rounded out of it.)
    let options = prepared.curve_options(motion);
    let phi = phi_deg
        .to_radians()
        .clamp(options.phi_start, std::f64::consts::FRAC_PI_2);
    let mut solver =
        EquilibriumSolver::new(net, truss, SolverOptions::default()).map_err(numerical)?;
    let x = crate::net::design_coordinates(net);
    let mut observer = Callbacks {
        stop: || ctx.check().is_err(),
        on_angle: |_: &meshdeploy_model::net::CurvePoint, _: f64| {},
    };
    let states = equilibria_at(
        &mut solver,
        &x,
        &options,
        &[phi, options.phi_start],
        &mut observer,
    )
    .map_err(|e| match e {
        CurveError::Cancelled => EngineError::Cancelled,
        other => numerical(other),
    })?;
    let (state, x) = &states[0];
    let boundary = solver.boundary_positions(phi);
    let position = |ix: NodeIndex| match ix {
        NodeIndex::Free(i) => nalgebra::Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]),
        NodeIndex::Boundary(i) => boundary[i],
    };
    let id = |ix: NodeIndex| match ix {
        NodeIndex::Free(i) => net.free_ids[i],
        NodeIndex::Boundary(i) => net.boundary_ids[i],
    };
    let mut nodes: Vec<NetStateNode> = (0..net.free_ids.len())
        .map(|i| {
            let p = position(NodeIndex::Free(i));
            NetStateNode {
                id: net.free_ids[i],
                x: p.x,
                y: p.y,
                z: p.z,
                free: true,
                attach: None,
            }
        })
        .collect();
    nodes.extend(net.boundary.iter().enumerate().map(|(i, r)| {
        let p = boundary[i];
        NetStateNode {
            id: net.boundary_ids[i],
            x: p.x,
            y: p.y,
            z: p.z,
            free: false,
            attach: Some(Attach {
                batten: r.batten,
                end: r.end,
            }),
        }
    }));
    let elements: Vec<NetStateElement> = net
        .elements
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let length = (position(e.b) - position(e.a)).norm();
            let stretch = length - e.rest_length;
            NetStateElement {
                id: net.element_ids[k],
                nodes: [id(e.a), id(e.b)],
                group: net.groups[k].clone(),
                tension: e.stiffness * stretch.max(0.0),
                taut: stretch > 0.0,
                length,
                rest_length: e.rest_length,
                stiffness: e.stiffness,
            }
        })
        .collect();
    Ok(NetState {
        phi_deg,
        phi_range_deg: range,
        energy: state.energy,
        slack_elements: elements.iter().filter(|e| !e.taut).count(),
        max_residual: state.max_residual,
        nodes,
        elements,
        truss: truss_state(truss, phi),
    })
}

/// The truss's joints and rod members at `phi` [rad].
fn truss_state(truss: &Truss, phi: f64) -> TrussState {
    let joint = |batten: usize, end: End| 2 * (batten - 1) + usize::from(end == End::Bottom);
    let joints = (1..=truss.bays())
        .flat_map(|j| [End::Top, End::Bottom].map(|end| (j, end)))
        .map(|(batten, end)| {
            let p = truss.node_position(batten, end, phi);
            TrussJoint {
                batten,
                end,
                x: p.x,
                y: p.y,
                z: p.z,
            }
        })
        .collect();
    let members = truss
        .bodies()
        .into_iter()
        .filter_map(|b| {
            let kind = match b.kind {
                BodyKind::Batten => "batten",
                BodyKind::TopLongeron => "top_longeron",
                BodyKind::BottomLongeron => "bottom_longeron",
                BodyKind::Diagonal => "diagonal",
                _ => return None,
            };
            Some(TrussMember {
                kind: kind.into(),
                bay: b.bay,
                joints: [joint(b.a.batten, b.a.end), joint(b.b.batten, b.b.end)],
            })
        })
        .collect();
    TrussState { joints, members }
}
