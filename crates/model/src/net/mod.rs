//! Cable nets (Sect. 3.2 of the reference): the front net, rear net and tension
//! ties whose elastic energy `E_c(phi)` drives the driving force up at the end of the
//! deployment.
//!
//! - [`file`]: the net file (nodes free or attached to batten ends, tension-only elements)
//!   and its validation.
//! - [`generate`]: parametric AstroMesh-style nets (hexagonal three-direction lattices).
//! - [`formfind`]: a self-equilibrated tension state at the design and the rest lengths
//!   `l = L - t/k`.
//! - [`solver`]: the tension-only equilibrium `min_x E_c(x, phi)` (Eqs. 23-24) by a
//!   regularised sparse Newton method, and the envelope slope `dE_c/dphi`.
//! - [`deploy`]: continuation from 90 deg down to the motion's start angle with adaptive
//!   steps, giving the table of a C1 Hermite curve `E_c(phi)`.
//! - [`observe`]: the one observer of a solve or a curve (progress, cancellation, trace).
//!
//! Pure physics: serde types but no I/O.

pub mod deploy;
pub mod file;
pub mod formfind;
pub mod generate;
pub mod observe;
pub mod solver;

pub use deploy::{
    CurveError, CurveOptions, CurvePoint, DeploymentCurve, ErrorEstimate, deployment_curve,
    equilibria_at,
};
pub use file::{Attach, Net, NetElement, NetFile, NetNode, NetTruss, RestLengths};
pub use formfind::{FormFindReport, FormFound, GroupTension, form_find};
pub use generate::{EdgeCables, GenerateSpec, Paraboloid, TieLayout, generate};
pub use observe::{Callbacks, CurveEvent, CurveObserver, NoObserver};
pub use solver::{Equilibrium, EquilibriumSolver, GroupState, SolveError, SolverOptions};

use crate::ModelError;
use crate::truss::Truss;

/// Generates a net on `truss` and form-finds it: the returned file has rest lengths and
/// can be solved; the report is that of [`form_find`].
///
/// ```
/// use meshdeploy_model::net::{
///     EquilibriumSolver, GenerateSpec, RestLengths, SolverOptions, generate_form_found,
/// };
/// use meshdeploy_model::truss::{Truss, TrussParams};
///
/// let mut params = TrussParams::paper_18_bay();
/// params.bays = 12;
/// params.longeron_length = 4.8 * (std::f64::consts::PI / 12.0).sin();
/// let truss = Truss::new(params)?;
/// let (file, report) = generate_form_found(&truss, &GenerateSpec::paper(12))?;
///
/// // Every element has a rest length, and the design positions are in equilibrium at
/// // 90 deg to the solver's tolerance.
/// assert!(file.elements.iter().all(|e| e.rest_length.is_some()));
/// let net = file.compile(12, RestLengths::Required)?;
/// let solver = EquilibriumSolver::new(&net, &truss, SolverOptions::default())?;
/// let x: Vec<f64> = net.free_positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
/// let max_tension = report.groups.iter().map(|g| g.max_tension).fold(0.0, f64::max);
/// let residual = solver.max_residual(&x, std::f64::consts::FRAC_PI_2);
/// assert!(residual <= 5e-11 * max_tension);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn generate_form_found(
    truss: &Truss,
    spec: &GenerateSpec,
) -> Result<(NetFile, FormFindReport), ModelError> {
    let mut file = generate(&NetTruss::of(truss), spec)?;
    let net = file.compile(truss.bays(), RestLengths::Optional)?;
    let surface = Paraboloid::front(truss, spec.focal_length);
    let found = form_find(&net, truss, std::f64::consts::FRAC_PI_2, Some(&surface))?;
    Net::write_rest_lengths(&mut file, &found.rest_lengths);
    Ok((file, found.report))
}
