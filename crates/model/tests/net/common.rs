//! Shared by the net integration tests: the paper's truss for any bay count and the
//! form-found nets of the paper's family.

use meshdeploy_model::net::{
    CurveOptions, DeploymentCurve, EquilibriumSolver, GenerateSpec, Net, NoObserver, RestLengths,
    SolverOptions, deployment_curve, generate_form_found,
};
use meshdeploy_model::truss::{Truss, TrussParams};

/// The paper's truss with `bays` bays and the 4.8 m aperture.
pub fn paper_truss(bays: usize) -> Truss {
    let mut p = TrussParams::paper_18_bay();
    p.bays = bays;
    // The paper keeps the 4.8 m aperture for its 12-bay model.
    p.longeron_length = 4.8 * (std::f64::consts::PI / bays as f64).sin();
    Truss::new(p).unwrap()
}

/// The form-found net of the paper's family with `rings` rings (`bays = 6 (rings + 1)`), its
/// truss and its design positions.
pub fn family_net(rings: usize) -> (Truss, Net, Vec<f64>) {
    let bays = 6 * (rings + 1);
    let t = paper_truss(bays);
    let mut spec = GenerateSpec::paper(bays);
    spec.rings = rings;
    let (file, _) = generate_form_found(&t, &spec).unwrap();
    let net = file.compile(bays, RestLengths::Required).unwrap();
    let x0 = net
        .free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    (t, net, x0)
}

/// The paper net of `bays` bays, its solver and the design state.
pub fn paper_solver(bays: usize) -> (meshdeploy_model::net::Net, EquilibriumSolver, Vec<f64>) {
    let t = paper_truss(bays);
    let (file, _) = generate_form_found(&t, &GenerateSpec::paper(bays)).unwrap();
    let net = file.compile(bays, RestLengths::Required).unwrap();
    let solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
    let x: Vec<f64> = net
        .free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    (net, solver, x)
}

/// The default deployment curve from `x`, recording every element's tension.
pub fn full_curve(solver: &mut EquilibriumSolver, x: &mut [f64]) -> DeploymentCurve {
    let all: Vec<usize> = (0..solver.element_count()).collect();
    deployment_curve(solver, x, &CurveOptions::default(), &all, &mut NoObserver).unwrap()
}

/// The design state of `net`: its free nodes' positions, three values each [m].
pub fn design_state(net: &Net) -> Vec<f64> {
    net.free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect()
}
