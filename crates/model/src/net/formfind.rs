//! Form finding: a self-equilibrated tension state at the design geometry, then rest
//! lengths.
//!
//! With every free node at its target position, the element tensions `t` must satisfy the
//! free-node equilibrium `A t = 0` (`A` is `3 n_free x m`; column `e` holds `+u_e` at end `a`
//! and `-u_e` at end `b`, `u_e` the unit vector from `a` to `b`). Among those, form finding
//! takes the one closest to the targets `t0` in the weighted least-squares sense
//!
//! ```text
//! min sum_e w_e (t_e - t0_e)^2   subject to   A t = 0
//! t = t0 - W^{-1} A^T y,          (A W^{-1} A^T) y = A t0
//! ```
//!
//! with `w_e = 1/t0_e^2` for elements with a target (relative deviations) and
//! `w_e = (eps / T_ref)^2`, `eps = 1e-3`, for elements without one (the ties: practically
//! free). `A W^{-1} A^T` has the sparsity of the stiffness matrix, so the solver's symbolic
//! Cholesky is reused. The projection is repeated with the same factorisation (iterative
//! refinement) while each one at least halves `|A t|`, at most 30 times
//! (`FORM_FIND_PROJECTIONS`), which brings `|A t|` to rounding level. Rest lengths follow
//! from `l = L - t/k`. Front nodes stay exactly on their target surface by construction;
//! the report measures how well a full equilibrium solve at the design angle with these
//! rest lengths gives the design back.
//!
//! ## Reference
//! Sect. 3.2 of the reference paper (force density form finding); the weighted projection
//! is the minimum-norm correction of a linear equality constraint (Golub and Van Loan,
//! *Matrix Computations*, Sect. 6.2).

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::file::{Net, NodeIndex};
use super::generate::Paraboloid;
use super::solver::{EquilibriumSolver, SolverOptions};
use crate::ModelError;
use crate::truss::Truss;

/// Largest number of projections of the target tensions onto `A t = 0` [-]. The diagonal
/// shift and the spread of the weights leave each projection's residual about 1/20 of the
/// one before on the largest generated nets, which take 8 to reach 1e-13 N; the
/// iteration stops earlier once a projection no longer halves the residual, so the cap
/// only bounds the cost of a net that converges slowly.
const FORM_FIND_PROJECTIONS: usize = 30;

/// `eps` [-] of the weight `w_e = (eps / T_ref)^2` of an element without a target
/// (`T_ref` the mean target tension): it leaves such elements (the ties) practically free.
const FREE_ELEMENT_WEIGHT: f64 = 1e-3;

/// Relative size of the diagonal shift of `A W^{-1} A^T` [-], times its largest weight
/// `max_e 1/w_e`: it keeps the factorisation positive definite where a free node's
/// elements do not span all three directions.
const NORMAL_MATRIX_SHIFT: f64 = 1e-12;

/// Free-node force residual [-], relative to the mean target tension, at which the
/// projections stop: rounding level.
const PROJECTION_TOLERANCE: f64 = 1e-14;

/// Tension statistics of one group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct GroupTension {
    /// Group name.
    pub group: String,
    /// Elements in the group.
    pub elements: usize,
    /// Smallest tension [N].
    pub min_tension: f64,
    /// Largest tension [N].
    pub max_tension: f64,
    /// `max_tension / min_tension` [-] (1 is uniform).
    pub ratio: f64,
}

/// What form finding reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FormFindReport {
    /// Largest free-node force residual `|A t|` of the tension state at the design [N].
    pub design_residual: f64,
    /// Per-group tension statistics.
    pub groups: Vec<GroupTension>,
    /// Largest force residual of the full solve at the design angle [N].
    pub solve_residual: f64,
    /// Largest distance of a solved free node from its design position [m].
    pub solve_max_displacement: f64,
    /// RMS of the vertical deviation of the solved front nodes (free nodes of group
    /// `front`) from the paraboloid [m], when the paraboloid is known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub front_rms: Option<f64>,
}

/// Form-finding result.
#[derive(Debug, Clone, PartialEq)]
pub struct FormFound {
    /// Element tensions at the design [N].
    pub tensions: Vec<f64>,
    /// Rest lengths `L - t/k` [m].
    pub rest_lengths: Vec<f64>,
    /// Residuals and tension statistics.
    pub report: FormFindReport,
}

/// Finds the tension state and rest lengths of `net` on `truss` at the design angle
/// `phi` [rad] (normally pi/2), and checks them by a full equilibrium solve there; with
/// `surface`, the report also gives the solved front net's RMS deviation from it. Errors
/// name the element whose tension or rest length comes out non-positive (`elements[i]`),
/// or the net when nothing has a target.
///
/// # Example
///
/// Form finding the paper's 18-bay net: the tension state balances every free node to
/// rounding level, and the solve at 90 deg with the rest lengths gives the design back.
///
/// ```
/// use meshdeploy_model::net::{
///     GenerateSpec, NetTruss, Paraboloid, RestLengths, form_find, generate,
/// };
///
/// let geometry = NetTruss { bays: 18, batten_length: 1.6, longeron_length: 0.8335 };
/// let truss = geometry.truss()?;
/// let net = generate(&geometry, &GenerateSpec::paper(18))?.compile(18, RestLengths::Optional)?;
/// let surface = Paraboloid::front(&truss, 1.5);
/// let found = form_find(&net, &truss, std::f64::consts::FRAC_PI_2, Some(&surface))?;
///
/// let report = &found.report;
/// assert!(report.design_residual < 1e-10, "{}", report.design_residual); // N, of 20 N
/// assert!(report.solve_max_displacement < 1e-8); // m
/// assert!(report.front_rms.unwrap() < 1e-8); // m
/// assert!(found.tensions.iter().all(|&t| t > 0.0));
/// let front = report.groups.iter().find(|g| g.group == "front").unwrap();
/// assert_eq!(front.elements, 72);
/// # Ok::<(), meshdeploy_model::ModelError>(())
/// ```
pub fn form_find(
    net: &Net,
    truss: &Truss,
    phi: f64,
    surface: Option<&Paraboloid>,
) -> Result<FormFound, ModelError> {
    let weights = TensionWeights::of(net)?;
    let mut solver = EquilibriumSolver::new(net, truss, SolverOptions::default())
        .map_err(|e| ModelError::new("", e.to_string()))?;
    let design = DesignElements::at(net, &solver, phi)?;
    factor_normal_matrix(&mut solver, &design, &weights)?;
    let tensions = project_targets(net, &mut solver, &design, &weights);
    let design_residual = largest_node_force(&design.free_node_forces(net, &tensions));
    let rest_lengths = rest_lengths(net, &design, &tensions)?;
    let groups = group_tensions(net, &tensions);
    let check = solve_at_design(net, &mut solver, phi, &rest_lengths, surface)?;
    Ok(FormFound {
        tensions,
        rest_lengths,
        report: FormFindReport {
            design_residual,
            groups,
            solve_residual: check.max_residual,
            solve_max_displacement: check.max_displacement,
            front_rms: check.front_rms,
        },
    })
}

/// The targets `t0` and the inverse weights `1/w_e` of the least-squares problem.
struct TensionWeights {
    /// Target tension of each element, 0 for one without [N].
    targets: Vec<f64>,
    /// Mean target tension `T_ref` of the elements with one [N].
    mean_target: f64,
    /// `1/w_e`: `t0_e^2` with a target, `(T_ref / eps)^2` without [N^2].
    inverse: Vec<f64>,
}

impl TensionWeights {
    /// The weights of `net`; an error when no element has a target.
    fn of(net: &Net) -> Result<Self, ModelError> {
        let targets: Vec<f64> = net
            .target_tensions
            .iter()
            .map(|t| t.unwrap_or(0.0))
            .collect();
        let with_target: Vec<f64> = targets.iter().copied().filter(|&t| t > 0.0).collect();
        if with_target.is_empty() {
            return Err(ModelError::new(
                "elements",
                "form finding needs a target_tension on at least one element",
            ));
        }
        let mean_target = with_target.iter().sum::<f64>() / with_target.len() as f64;
        let inverse = targets
            .iter()
            .map(|&t| {
                if t > 0.0 {
                    t * t
                } else {
                    (mean_target / FREE_ELEMENT_WEIGHT).powi(2)
                }
            })
            .collect();
        Ok(Self {
            targets,
            mean_target,
            inverse,
        })
    }
}

/// The elements at the design: unit vectors `u_e` (from end `a` to end `b`) and lengths.
struct DesignElements {
    /// `u_e` [-].
    units: Vec<Vector3<f64>>,
    /// Lengths `L_e` [m], > 0.
    lengths: Vec<f64>,
}

impl DesignElements {
    /// The elements with the free nodes at their design positions and the boundary nodes
    /// at angle `phi`; an error names an element whose nodes coincide.
    fn at(net: &Net, solver: &EquilibriumSolver, phi: f64) -> Result<Self, ModelError> {
        let boundary_positions = solver.boundary_positions(phi);
        let position = |end: NodeIndex| match end {
            NodeIndex::Free(i) => net.free_positions[i],
            NodeIndex::Boundary(b) => boundary_positions[b],
        };
        let mut units = Vec::with_capacity(net.elements.len());
        let mut lengths = Vec::with_capacity(net.elements.len());
        for (i, element) in net.elements.iter().enumerate() {
            let span = position(element.b) - position(element.a);
            let length = span.norm();
            if length <= 0.0 {
                return Err(ModelError::new(
                    format!("elements[{i}]"),
                    format!(
                        "element {}: its nodes coincide at the design angle",
                        net.element_ids[i]
                    ),
                ));
            }
            units.push(span / length);
            lengths.push(length);
        }
        Ok(Self { units, lengths })
    }

    /// `A t`: the net force of the tensions `t` on each free node, `3 n_free` values [N].
    fn free_node_forces(&self, net: &Net, t: &[f64]) -> Vec<f64> {
        let mut forces = vec![0.0; 3 * net.free_count()];
        for (e, element) in net.elements.iter().enumerate() {
            let force: Vector3<f64> = self.units[e] * t[e];
            if let NodeIndex::Free(a) = element.a {
                for c in 0..3 {
                    forces[3 * a + c] += force[c];
                }
            }
            if let NodeIndex::Free(b) = element.b {
                for c in 0..3 {
                    forces[3 * b + c] -= force[c];
                }
            }
        }
        forces
    }

    /// `(A^T y)_e = u_e . (y_a - y_b)` for the free ends of element `e`.
    fn transpose_apply(&self, net: &Net, e: usize, y: &[f64]) -> f64 {
        let node = |i: usize| Vector3::new(y[3 * i], y[3 * i + 1], y[3 * i + 2]);
        let element = &net.elements[e];
        let mut sum = 0.0;
        if let NodeIndex::Free(a) = element.a {
            sum += self.units[e].dot(&node(a));
        }
        if let NodeIndex::Free(b) = element.b {
            sum -= self.units[e].dot(&node(b));
        }
        sum
    }
}

/// The largest norm of a node's force in `forces` (three values per node) [N].
fn largest_node_force(forces: &[f64]) -> f64 {
    forces
        .chunks_exact(3)
        .map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
        .fold(0.0, f64::max)
}

/// Assembles `N = A W^{-1} A^T` on the stiffness pattern, shifted by
/// [`NORMAL_MATRIX_SHIFT`] times its largest weight, and factorises it in `solver`.
fn factor_normal_matrix(
    solver: &mut EquilibriumSolver,
    design: &DesignElements,
    weights: &TensionWeights,
) -> Result<(), ModelError> {
    let largest_weight = weights.inverse.iter().copied().fold(0.0, f64::max);
    let units = &design.units;
    solver
        .factor_custom(
            |e| Some(units[e] * units[e].transpose() * weights.inverse[e]),
            NORMAL_MATRIX_SHIFT * largest_weight,
        )
        .map_err(|e| ModelError::new("", format!("form finding: {e}")))
}

/// Projects the targets onto `A t = 0`, `t <- t - W^{-1} A^T N^{-1} A t` with the
/// factorisation of `N` in `solver`, repeated (iterative refinement) until the residual
/// `|A t|` reaches [`PROJECTION_TOLERANCE`] of the mean target, stops halving, or
/// [`FORM_FIND_PROJECTIONS`] projections are done; a projection that makes it worse is
/// undone.
fn project_targets(
    net: &Net,
    solver: &mut EquilibriumSolver,
    design: &DesignElements,
    weights: &TensionWeights,
) -> Vec<f64> {
    let mut t = weights.targets.clone();
    let mut previous = t.clone();
    let mut last_residual = f64::INFINITY;
    for _ in 0..FORM_FIND_PROJECTIONS {
        let mut y = design.free_node_forces(net, &t);
        let residual = largest_node_force(&y);
        if residual > last_residual || residual.is_nan() {
            t.clone_from(&previous);
            break;
        }
        if residual <= PROJECTION_TOLERANCE * weights.mean_target || residual > 0.5 * last_residual
        {
            break;
        }
        last_residual = residual;
        previous.clone_from(&t);
        solver.solve_in_place(&mut y);
        for (e, tension) in t.iter_mut().enumerate() {
            *tension -= weights.inverse[e] * design.transpose_apply(net, e, &y);
        }
    }
    t
}

/// The rest lengths `l = L - t/k` [m]; an error names an element whose tension is not
/// positive or whose rest length would not be.
fn rest_lengths(net: &Net, design: &DesignElements, t: &[f64]) -> Result<Vec<f64>, ModelError> {
    let mut rest = Vec::with_capacity(t.len());
    for (e, element) in net.elements.iter().enumerate() {
        if t[e].is_nan() || t[e] <= 0.0 {
            return Err(ModelError::new(
                format!("elements[{e}]"),
                format!(
                    "element {} ({}): form finding gives tension {:.6e} N; the topology and \
                     targets admit no all-tension state here (adjust the targets or geometry)",
                    net.element_ids[e], net.groups[e], t[e]
                ),
            ));
        }
        let length = design.lengths[e];
        let l = length - t[e] / element.stiffness;
        if l.is_nan() || l <= 0.0 {
            return Err(ModelError::new(
                format!("elements[{e}].stiffness"),
                format!(
                    "element {}: tension {:.4} N stretches it beyond its length {:.4} m; use \
                     a stiffness above {:.4e} N/m",
                    net.element_ids[e],
                    t[e],
                    length,
                    t[e] / length
                ),
            ));
        }
        rest.push(l);
    }
    Ok(rest)
}

/// Tension statistics of each group, in the order of the group names.
fn group_tensions(net: &Net, t: &[f64]) -> Vec<GroupTension> {
    let mut groups: BTreeMap<&str, (usize, f64, f64)> = BTreeMap::new();
    for (e, group) in net.groups.iter().enumerate() {
        let (count, min, max) = groups.entry(group).or_insert((0, f64::INFINITY, 0.0));
        *count += 1;
        *min = min.min(t[e]);
        *max = max.max(t[e]);
    }
    groups
        .into_iter()
        .map(|(group, (count, min, max))| GroupTension {
            group: group.to_string(),
            elements: count,
            min_tension: min,
            max_tension: max,
            ratio: max / min,
        })
        .collect()
}

/// How well the full solve at the design angle gives the design back.
struct DesignCheck {
    /// Largest force residual of the solve [N].
    max_residual: f64,
    /// Largest distance of a solved free node from its design position [m].
    max_displacement: f64,
    /// RMS vertical deviation of the solved front nodes from the surface [m].
    front_rms: Option<f64>,
}

/// Solves the equilibrium at `phi` with `rest` from the design positions and measures
/// the solved nodes against the design and the `surface`.
fn solve_at_design(
    net: &Net,
    solver: &mut EquilibriumSolver,
    phi: f64,
    rest: &[f64],
    surface: Option<&Paraboloid>,
) -> Result<DesignCheck, ModelError> {
    solver.set_rest_lengths(rest);
    let mut x: Vec<f64> = net
        .free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    let equilibrium = solver
        .solve(phi, &mut x, &mut super::observe::NoObserver)
        .map_err(|e| ModelError::new("", format!("form finding check: {e}")))?;
    let max_displacement = net
        .free_positions
        .iter()
        .enumerate()
        .map(|(i, p)| (Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]) - p).norm())
        .fold(0.0, f64::max);
    Ok(DesignCheck {
        max_residual: equilibrium.max_residual,
        max_displacement,
        front_rms: surface.map(|s| front_rms(net, &x, s)),
    })
}

/// RMS of `y - surface(x, z)` over the free nodes of group `front` at positions `x`
/// (three values per free node) [m]; 0 without front nodes.
fn front_rms(net: &Net, x: &[f64], surface: &Paraboloid) -> f64 {
    let mut front = vec![false; net.free_count()];
    for (e, element) in net.elements.iter().enumerate() {
        if net.groups[e] == "front" {
            for end in [element.a, element.b] {
                if let NodeIndex::Free(i) = end {
                    front[i] = true;
                }
            }
        }
    }
    let (mut sum, mut count) = (0.0, 0usize);
    for (i, _) in front.iter().enumerate().filter(|(_, f)| **f) {
        let dy = x[3 * i + 1] - surface.height(x[3 * i], x[3 * i + 2]);
        sum += dy * dy;
        count += 1;
    }
    if count == 0 {
        0.0
    } else {
        (sum / count as f64).sqrt()
    }
}
