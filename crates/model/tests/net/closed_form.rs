//! Closed-form checks of the tension-only equilibrium solver: a two-segment cable and a
//! symmetric star between moving batten ends, over taut and slack angles.

use meshdeploy_model::net::{
    Attach, EquilibriumSolver, NetElement, NetFile, NetNode, NoObserver, RestLengths, SolverOptions,
};
use meshdeploy_model::truss::{End, Truss, TrussParams};
use nalgebra::Vector3;

fn truss(bays: usize) -> Truss {
    let mut p = TrussParams::paper_18_bay();
    p.bays = bays;
    Truss::new(p).unwrap()
}

fn boundary(id: u64, batten: usize, end: End) -> NetNode {
    NetNode {
        id,
        position: None,
        attach: Some(Attach { batten, end }),
    }
}

fn element(id: u64, a: u64, b: u64, l: f64, k: f64) -> NetElement {
    NetElement {
        id,
        nodes: [a, b],
        rest_length: Some(l),
        stiffness: k,
        group: String::new(),
        target_tension: None,
    }
}

/// A free node between the tops of batten 1 and batten 7 (opposite side of a 12-bay ring),
/// two segments of stiffness k1, k2 and rest lengths l1, l2: in series, `E = 1/2 k_eff
/// max(L - l1 - l2, 0)^2`, `k_eff = k1 k2/(k1 + k2)`, the node on the chord with equal
/// tensions, and `dE/dphi = k_eff (L - l1 - l2) dL/dphi`.
#[test]
fn two_segment_cable_matches_series_springs() {
    let t = truss(12);
    let (k1, k2) = (15_000.0, 5_000.0);
    let phi90 = std::f64::consts::FRAC_PI_2;
    let a = t.node_position(1, End::Top, phi90);
    let b = t.node_position(7, End::Top, phi90);
    let span = (b - a).norm();
    // Rest lengths that make the cable taut above about 70 deg.
    let l_total = span * (70f64.to_radians()).sin();
    let (l1, l2) = (0.4 * l_total, 0.6 * l_total);
    let mid = (a + b) * 0.5 + Vector3::new(0.01, -0.02, 0.03);
    let file = NetFile {
        truss: None,
        nodes: vec![
            boundary(1, 1, End::Top),
            boundary(2, 7, End::Top),
            NetNode {
                id: 3,
                position: Some([mid.x, mid.y, mid.z]),
                attach: None,
            },
        ],
        elements: vec![element(1, 1, 3, l1, k1), element(2, 3, 2, l2, k2)],
    };
    let net = file.compile(12, RestLengths::Required).unwrap();
    let mut solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
    let k_eff = k1 * k2 / (k1 + k2);
    let mut x = vec![mid.x, mid.y, mid.z];
    let mut taut_seen = 0;
    for deg in [90.0, 88.0, 85.0, 80.0, 75.0, 71.0] {
        let phi = f64::to_radians(deg);
        let eq = solver.solve(phi, &mut x, &mut NoObserver).unwrap();
        let pa = t.node_position(1, End::Top, phi);
        let pb = t.node_position(7, End::Top, phi);
        let big_l = (pb - pa).norm();
        let dl = (pb - pa)
            .dot(&(t.node_velocity(7, End::Top, phi) - t.node_velocity(1, End::Top, phi)))
            / big_l;
        let stretch = (big_l - l1 - l2).max(0.0);
        let e = 0.5 * k_eff * stretch * stretch;
        let de = k_eff * stretch * dl;
        assert!(
            (eq.energy - e).abs() <= 1e-10 * e.max(1e-9),
            "{deg}: {} vs {e}",
            eq.energy
        );
        let scale = k_eff * stretch * span;
        assert!(
            (eq.derivative - de).abs() <= 1e-10 * scale.max(span),
            "{deg}: {} vs {de}",
            eq.derivative
        );
        // The node lies on the chord, where the tension is the same in both segments.
        let p = Vector3::new(x[0], x[1], x[2]);
        let off_chord = ((p - pa).cross(&(pb - pa))).norm() / big_l;
        assert!(off_chord < 1e-9, "{deg}: {off_chord}");
        let tens = solver.tensions(&x, phi);
        assert!((tens[0] - tens[1]).abs() <= 1e-8 * tens[0].max(1.0));
        assert!((tens[0] - k_eff * stretch).abs() <= 1e-8 * tens[0].max(1.0));
        if stretch > 0.0 {
            taut_seen += 1;
        }
    }
    assert!(taut_seen >= 4);
    // Below 70 deg the chord is shorter than the rest lengths: slack, E = 0.
    let eq = solver
        .solve(60f64.to_radians(), &mut x, &mut NoObserver)
        .unwrap();
    assert_eq!(eq.energy, 0.0);
    assert_eq!(eq.derivative, 0.0);
    assert_eq!(eq.slack, 2);
}

/// A free hub joined to the bottoms of all n battens by equal elements. The even battens
/// rise by `R2 cos(phi)`, so by symmetry the hub sits on the ring axis at half that height:
/// every element has `L = sqrt(rho^2 + (h/2)^2)` with `rho = R2 sin(phi)/(2 sin(pi/n))`,
/// `h = R2 cos(phi)`, and `E = n/2 k max(L - l, 0)^2`.
#[test]
fn symmetric_star_matches_closed_form() {
    let n = 18;
    let t = truss(n);
    let r2 = t.r2();
    let s = (std::f64::consts::PI / n as f64).sin();
    let (k, l) = (15_000.0, 2.2);
    let mut nodes: Vec<NetNode> = (1..=n)
        .map(|j| boundary(j as u64, j, End::Bottom))
        .collect();
    nodes.push(NetNode {
        id: 100,
        position: Some([1.0, 0.3, -2.0]),
        attach: None,
    });
    let elements = (1..=n)
        .map(|j| element(j as u64, 100, j as u64, l, k))
        .collect();
    let file = NetFile {
        truss: None,
        nodes,
        elements,
    };
    let net = file.compile(n, RestLengths::Required).unwrap();
    let mut solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
    let mut x = vec![1.0, 0.3, -2.0];
    for deg in [90.0, 87.0, 80.0, 70.0, 66.0, 60.0] {
        let phi = f64::to_radians(deg);
        let eq = solver.solve(phi, &mut x, &mut NoObserver).unwrap();
        let rho = r2 * phi.sin() / (2.0 * s);
        let drho = r2 * phi.cos() / (2.0 * s);
        let half_h = 0.5 * r2 * phi.cos();
        let dhalf_h = -0.5 * r2 * phi.sin();
        let big_l = (rho * rho + half_h * half_h).sqrt();
        let dl = (rho * drho + half_h * dhalf_h) / big_l;
        let stretch = (big_l - l).max(0.0);
        let e = 0.5 * n as f64 * k * stretch * stretch;
        let de = n as f64 * k * stretch * dl;
        assert!(
            (eq.energy - e).abs() <= 1e-10 * e.max(1e-9),
            "{deg}: {} vs {e}",
            eq.energy
        );
        // Slope scale: tensions times boundary speeds (~R2 per rad).
        let scale = n as f64 * k * stretch * r2;
        assert!(
            (eq.derivative - de).abs() <= 1e-10 * scale.max(n as f64 * r2),
            "{deg}: {} vs {de}",
            eq.derivative
        );
        if stretch > 0.0 {
            let centre: Vector3<f64> = (1..=n)
                .map(|j| t.node_position(j, End::Bottom, phi))
                .sum::<Vector3<f64>>()
                / n as f64;
            assert!((x[0] - centre.x).abs() < 1e-9 && (x[2] - centre.z).abs() < 1e-9);
            assert!((x[1] - half_h).abs() < 1e-9, "{deg}: hub at y = {}", x[1]);
            assert!(eq.max_residual <= 1e-10 * eq.max_tension);
        } else {
            // Slack: zero up to rounding-level stretches.
            assert!(eq.energy <= 1e-20, "{deg}: {}", eq.energy);
            assert_eq!(eq.slack, n);
        }
    }
}
