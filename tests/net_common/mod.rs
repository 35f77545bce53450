//! Shared by the net integration tests: the paper's truss for any bay count and the
//! form-found nets of the paper's family.

use meshdeploy::model::net::{GenerateSpec, Net, RestLengths, generate_form_found};
use meshdeploy::model::truss::{Truss, TrussParams};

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
