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
//! Cholesky is reused; two steps of iterative refinement bring `|A t|` to rounding level.
//! Rest lengths follow from `l = L - t/k`. Front nodes stay exactly on their target surface
//! by construction; the report measures how well a full equilibrium solve at the design
//! angle with these rest lengths gives the design back.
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

/// Projections of the target tensions onto the equilibrium space at most (see
/// [`form_find`]).
const FORM_FIND_PROJECTIONS: usize = 30;

/// Tension statistics of one group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupTension {
    /// Group name.
    pub group: String,
    /// Elements in the group.
    pub elements: usize,
    /// Smallest and largest tension [N].
    pub min_tension: f64,
    pub max_tension: f64,
    /// `max_tension / min_tension` [-] (1 is uniform).
    pub ratio: f64,
}

/// What form finding reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    pub report: FormFindReport,
}

/// Finds the tension state and rest lengths of `net` on `truss` at the design angle
/// `phi` (normally pi/2). Errors name the element whose tension or rest length comes out
/// non-positive (`elements[i]`), or the net when nothing has a target.
///
/// ```
/// use meshdeploy_model::net::file::NodeIndex;
/// use meshdeploy_model::net::{GenerateSpec, NetTruss, Paraboloid, RestLengths, form_find, generate};
/// use meshdeploy_model::truss::{Truss, TrussParams};
///
/// let mut params = TrussParams::paper_18_bay();
/// params.bays = 12;
/// params.longeron_length = 4.8 * (std::f64::consts::PI / 12.0).sin();
/// let truss = Truss::new(params)?;
/// let spec = GenerateSpec::paper(12);
/// let file = generate(&NetTruss::of(&truss), &spec)?;
/// let net = file.compile(12, RestLengths::Optional)?;
/// let surface = Paraboloid::front(&truss, spec.focal_length);
/// let phi = std::f64::consts::FRAC_PI_2;
/// let found = form_find(&net, &truss, phi, Some(&surface))?;
///
/// // A tension state in equilibrium at the design, every element taut, the front nodes on
/// // the paraboloid; and the design solves back to itself with these rest lengths.
/// assert!(found.report.design_residual <= 1e-9);
/// assert!(found.tensions.iter().all(|&t| t > 0.0));
/// assert!(found.report.front_rms.unwrap() <= 1e-12);
/// assert!(found.report.solve_max_displacement <= 1e-9);
/// // Rest lengths `l = L - t/k`, checked on the elements between two free nodes.
/// for (e, element) in net.elements.iter().enumerate() {
///     if let (NodeIndex::Free(a), NodeIndex::Free(b)) = (element.a, element.b) {
///         let length = (net.free_positions[a] - net.free_positions[b]).norm();
///         let rest = length - found.tensions[e] / element.stiffness;
///         assert!((found.rest_lengths[e] - rest).abs() <= 1e-12);
///     }
/// }
/// # Ok::<(), meshdeploy_model::ModelError>(())
/// ```
pub fn form_find(
    net: &Net,
    truss: &Truss,
    phi: f64,
    surface: Option<&Paraboloid>,
) -> Result<FormFound, ModelError> {
    let m = net.elements.len();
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
    let t_ref = with_target.iter().sum::<f64>() / with_target.len() as f64;
    let eps = 1e-3;
    let winv: Vec<f64> = targets
        .iter()
        .map(|&t| {
            if t > 0.0 {
                t * t
            } else {
                (t_ref / eps).powi(2)
            }
        })
        .collect();
    let mut solver = EquilibriumSolver::new(net, truss, SolverOptions::default())
        .map_err(|e| ModelError::new("", e.to_string()))?;
    let boundary_positions = solver.boundary_positions(phi);
    let pos = |ix: NodeIndex| match ix {
        NodeIndex::Free(i) => net.free_positions[i],
        NodeIndex::Boundary(b) => boundary_positions[b],
    };
    let mut units = Vec::with_capacity(m);
    let mut lengths = Vec::with_capacity(m);
    for (i, e) in net.elements.iter().enumerate() {
        let d = pos(e.b) - pos(e.a);
        let len = d.norm();
        if len <= 0.0 {
            return Err(ModelError::new(
                format!("elements[{i}]"),
                format!(
                    "element {}: its nodes coincide at the design angle",
                    net.element_ids[i]
                ),
            ));
        }
        units.push(d / len);
        lengths.push(len);
    }
    // N = A W^-1 A^T, assembled on the stiffness pattern.
    let max_diag = winv.iter().copied().fold(0.0, f64::max);
    solver
        .factor_custom(
            |e| Some(units[e] * units[e].transpose() * winv[e]),
            1e-12 * max_diag,
        )
        .map_err(|e| ModelError::new("", format!("form finding: {e}")))?;
    let free_count = net.free_count();
    let apply_a = |t: &[f64]| -> Vec<f64> {
        let mut r = vec![0.0; 3 * free_count];
        for (e, el) in net.elements.iter().enumerate() {
            let f: Vector3<f64> = units[e] * t[e];
            if let NodeIndex::Free(a) = el.a {
                for c in 0..3 {
                    r[3 * a + c] += f[c];
                }
            }
            if let NodeIndex::Free(b) = el.b {
                for c in 0..3 {
                    r[3 * b + c] -= f[c];
                }
            }
        }
        r
    };
    let node_max = |r: &[f64]| {
        r.chunks_exact(3)
            .map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
            .fold(0.0, f64::max)
    };
    // Projections of the targets onto `A t = 0`, repeated with the same factorisation while
    // they reduce the residual (iterative refinement: the shift and the weights' spread
    // leave each about 20 times the last on the largest generated net, which needed 8
    // to reach 1.6e-13 N; 4 left 2e-8 N, above the equilibrium solver's tolerance, and the
    // 90 deg solve then moved the design by 1.5e-9 m).
    let mut t = targets.clone();
    let mut prev = t.clone();
    let mut last = f64::INFINITY;
    for _ in 0..FORM_FIND_PROJECTIONS {
        let mut y = apply_a(&t);
        let r = node_max(&y);
        if r > last || r.is_nan() {
            // The last projection made it worse: keep the one before.
            t.clone_from(&prev);
            break;
        }
        if r <= 1e-14 * t_ref || r > 0.5 * last {
            break;
        }
        last = r;
        prev.clone_from(&t);
        solver.solve_in_place(&mut y);
        for (e, el) in net.elements.iter().enumerate() {
            let mut aty = 0.0;
            if let NodeIndex::Free(a) = el.a {
                aty += units[e].dot(&Vector3::new(y[3 * a], y[3 * a + 1], y[3 * a + 2]));
            }
            if let NodeIndex::Free(b) = el.b {
                aty -= units[e].dot(&Vector3::new(y[3 * b], y[3 * b + 1], y[3 * b + 2]));
            }
            t[e] -= winv[e] * aty;
        }
    }
    let design_residual = node_max(&apply_a(&t));
    let mut rest = Vec::with_capacity(m);
    for (e, el) in net.elements.iter().enumerate() {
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
        let l = lengths[e] - t[e] / el.stiffness;
        if l.is_nan() || l <= 0.0 {
            return Err(ModelError::new(
                format!("elements[{e}].stiffness"),
                format!(
                    "element {}: tension {:.4} N stretches it beyond its length {:.4} m; use \
                     a stiffness above {:.4e} N/m",
                    net.element_ids[e],
                    t[e],
                    lengths[e],
                    t[e] / lengths[e]
                ),
            ));
        }
        rest.push(l);
    }
    let mut groups: BTreeMap<&str, (usize, f64, f64)> = BTreeMap::new();
    for (e, g) in net.groups.iter().enumerate() {
        let s = groups.entry(g).or_insert((0, f64::INFINITY, 0.0));
        s.0 += 1;
        s.1 = s.1.min(t[e]);
        s.2 = s.2.max(t[e]);
    }
    let groups = groups
        .into_iter()
        .map(|(g, (count, lo, hi))| GroupTension {
            group: g.to_string(),
            elements: count,
            min_tension: lo,
            max_tension: hi,
            ratio: hi / lo,
        })
        .collect();

    // The full solve at the design angle must give the design back.
    solver.set_rest_lengths(&rest);
    let mut x: Vec<f64> = net
        .free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    let eq = solver
        .solve(phi, &mut x, &mut super::observe::NoObserver)
        .map_err(|e| ModelError::new("", format!("form finding check: {e}")))?;
    let solve_max_displacement = net
        .free_positions
        .iter()
        .enumerate()
        .map(|(i, p)| (Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]) - p).norm())
        .fold(0.0, f64::max);
    let front_rms = surface.map(|s| {
        let mut front = vec![false; free_count];
        for (e, el) in net.elements.iter().enumerate() {
            if net.groups[e] == "front" {
                for ix in [el.a, el.b] {
                    if let NodeIndex::Free(i) = ix {
                        front[i] = true;
                    }
                }
            }
        }
        let (mut sum, mut count) = (0.0, 0usize);
        for (i, _) in front.iter().enumerate().filter(|(_, f)| **f) {
            let dy = x[3 * i + 1] - s.height(x[3 * i], x[3 * i + 2]);
            sum += dy * dy;
            count += 1;
        }
        if count == 0 {
            0.0
        } else {
            (sum / count as f64).sqrt()
        }
    });
    Ok(FormFound {
        tensions: t,
        rest_lengths: rest,
        report: FormFindReport {
            design_residual,
            groups,
            solve_residual: eq.max_residual,
            solve_max_displacement,
            front_rms,
        },
    })
}
