//! The generator's variations on the paper's 12- and 18-bay trusses: ties at a subset of
//! the front nodes, a rear lattice of its own, the ties' own stiffness and edge cables.
//! Each is counted against its closed form, form-found (every tension positive, the
//! design in equilibrium) and solved over the deployment; the errors name the field.

use std::collections::HashMap;

use meshdeploy_model::net::{
    EdgeCables, EquilibriumSolver, FormFindReport, GenerateSpec, NetFile, NoObserver, RestLengths,
    SolverOptions, TieLayout, equilibria_at, generate, generate_form_found,
};
use meshdeploy_model::truss::{End, Truss};

use super::common::{design_state, full_curve, paper_truss};

fn count(file: &NetFile, group: &str) -> usize {
    file.elements.iter().filter(|e| e.group == group).count()
}

/// Free nodes of a lattice of `r` rings, `3r(r+1) + 1`.
fn free_nodes(r: usize) -> usize {
    3 * r * (r + 1) + 1
}

/// Edges of one net of the paper's family (`bays = 6 (r+1)`): `3 (r+1)(3r+2)`.
fn family_edges(r: usize) -> usize {
    3 * (r + 1) * (3 * r + 2)
}

/// Ties of a layout on `r` rings in closed form: all `3r(r+1)+1`; every other ring
/// (r, r-2, ...) `1 + 3r(r+2)/2` for even r (the centre and rings 2, 4, ..., r of 6k
/// nodes), `3(r+1)^2/2` for odd r (rings 1, 3, ..., r); the rim ring `6r`.
fn ties_closed_form(layout: TieLayout, r: usize) -> usize {
    match layout {
        TieLayout::All => free_nodes(r),
        TieLayout::EveryOtherRing if r.is_multiple_of(2) => 1 + 3 * r * (r + 2) / 2,
        TieLayout::EveryOtherRing => 3 * (r + 1) * (r + 1) / 2,
        TieLayout::Rim => 6 * r,
    }
}

/// Form-finds `spec` on `truss`, checks the design (every group's tensions positive, the
/// tension state in equilibrium, the 90 deg solve giving the design back) and solves the
/// deployment from 90 deg to 1 deg, each angle in equilibrium to 1e-10 of the peak tension.
fn form_find_and_deploy(
    truss: &Truss,
    spec: &GenerateSpec,
    label: &str,
) -> (NetFile, FormFindReport) {
    let (file, report) =
        generate_form_found(truss, spec).unwrap_or_else(|e| panic!("{label}: {e}"));
    let max_tension = report
        .groups
        .iter()
        .map(|g| g.max_tension)
        .fold(0.0, f64::max);
    for g in &report.groups {
        assert!(g.min_tension > 0.0, "{label}: {g:?}");
    }
    assert!(
        report.design_residual <= 1e-10 * max_tension,
        "{label}: {report:?}"
    );
    assert!(
        report.solve_residual <= 5e-11 * max_tension,
        "{label}: {report:?}"
    );
    assert!(report.solve_max_displacement <= 1e-8, "{label}: {report:?}");
    let net = file.compile(truss.bays(), RestLengths::Required).unwrap();
    let mut solver = EquilibriumSolver::new(&net, truss, SolverOptions::default()).unwrap();
    let mut x = design_state(&net);
    let curve = full_curve(&mut solver, &mut x);
    let (peak, _, _) = curve.peak_tension().unwrap();
    for p in &curve.points {
        assert!(
            p.state.max_residual <= 1e-10 * peak,
            "{label}: {:?}",
            p.state.phi
        );
    }
    (file, report)
}

fn position(file: &NetFile, id: u64) -> [f64; 3] {
    let node = file.nodes.iter().find(|n| n.id == id).unwrap();
    node.position.expect("a free node")
}

#[test]
fn tie_layouts_tie_their_rings_and_form_find() {
    for (bays, rings) in [(12, 1), (18, 2), (24, 3)] {
        let truss = paper_truss(bays);
        for layout in [TieLayout::All, TieLayout::EveryOtherRing, TieLayout::Rim] {
            let label = format!("{bays} bays, {layout:?}");
            let mut spec = GenerateSpec::paper(bays);
            spec.rings = rings;
            spec.ties = layout;
            let (file, report) = form_find_and_deploy(&truss, &spec, &label);
            let ties = ties_closed_form(layout, rings);
            assert_eq!(count(&file, "tie"), ties, "{label}");
            assert_eq!(count(&file, "front"), family_edges(rings), "{label}");
            assert_eq!(count(&file, "rear"), family_edges(rings), "{label}");
            assert_eq!(
                file.nodes.len(),
                2 * bays + 2 * free_nodes(rings),
                "{label}"
            );
            // Tied front nodes stay on the paraboloid (to rounding); untied ones leave it
            // (the surface error the layout costs).
            let rms = report.front_rms.unwrap();
            if layout == TieLayout::All {
                assert!(rms <= 1e-9, "{label}: {rms}");
            } else {
                assert!(rms > 1e-3, "{label}: {rms}");
            }
        }
    }
    // The paper's 18-bay layouts: 19, 13 (centre and ring 2) and 12 ties.
    assert_eq!(
        [TieLayout::All, TieLayout::EveryOtherRing, TieLayout::Rim].map(|l| ties_closed_form(l, 2)),
        [19, 13, 12]
    );
}

/// An untied node balances along the ring axis on its own elements: the harmonic height
/// between its neighbours. The form-found tensions give it no net force (to rounding) and
/// it lies between its neighbours' heights.
#[test]
fn untied_nodes_sit_between_their_neighbours() {
    let truss = paper_truss(18);
    let mut spec = GenerateSpec::paper(18);
    spec.ties = TieLayout::Rim;
    let file = generate(&meshdeploy_model::net::NetTruss::of(&truss), &spec).unwrap();
    let tied: std::collections::HashSet<u64> = file
        .elements
        .iter()
        .filter(|e| e.group == "tie")
        .flat_map(|e| e.nodes)
        .collect();
    let top = truss.r1();
    let height = |id: u64| -> f64 {
        match file.nodes.iter().find(|n| n.id == id).unwrap().attach {
            Some(a) if a.end == End::Top => top,
            Some(_) => 0.0,
            None => position(&file, id)[1],
        }
    };
    let mut untied = 0;
    for node in file
        .nodes
        .iter()
        .filter(|n| n.position.is_some() && !tied.contains(&n.id))
    {
        untied += 1;
        let neighbours: Vec<f64> = file
            .elements
            .iter()
            .filter(|e| e.nodes.contains(&node.id))
            .map(|e| {
                height(if e.nodes[0] == node.id {
                    e.nodes[1]
                } else {
                    e.nodes[0]
                })
            })
            .collect();
        assert_eq!(neighbours.len(), 6);
        let y = position(&file, node.id)[1];
        let (lo, hi) = neighbours
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        assert!(
            lo - 1e-12 <= y && y <= hi + 1e-12,
            "{}: {y} not in [{lo}, {hi}]",
            node.id
        );
    }
    // The centre and ring 1 of both nets.
    assert_eq!(untied, 2 * 7);
}

#[test]
fn a_rear_lattice_of_its_own_ties_each_front_node_to_the_nearest_rear_node() {
    for (bays, rings, rear_rings) in [(12, 1, 2), (12, 2, 1), (18, 2, 3), (18, 3, 2)] {
        let label = format!("{bays} bays, {rings} front rings, {rear_rings} rear rings");
        let truss = paper_truss(bays);
        let mut spec = GenerateSpec::paper(bays);
        spec.rings = rings;
        spec.rear_rings = Some(rear_rings);
        let (file, _) = form_find_and_deploy(&truss, &spec, &label);
        let free_front = free_nodes(rings);
        let free_rear = free_nodes(rear_rings);
        assert_eq!(
            file.nodes.len(),
            2 * bays + free_front + free_rear,
            "{label}"
        );
        for (group, r) in [("front", rings), ("rear", rear_rings)] {
            let n = count(&file, group);
            if 6 * (r + 1) == bays {
                assert_eq!(n, family_edges(r), "{label} {group}");
            } else {
                // 3r(3r+1) edges among the free nodes, at most 6(2r+1) to the rim.
                assert!(n > 3 * r * (3 * r + 1) && n <= 3 * r * (3 * r + 1) + 6 * (2 * r + 1));
            }
        }
        // Every front node has a tie to the rear node nearest in plan (a brute-force
        // search); every other tie joins a rear node to its nearest front node.
        let front_ids: Vec<u64> = (0..free_front).map(|i| (2 * bays + 1 + i) as u64).collect();
        let rear_ids: Vec<u64> = (0..free_rear)
            .map(|i| (2 * bays + free_front + 1 + i) as u64)
            .collect();
        let plan = |a: u64, b: u64| {
            let ([xa, _, za], [xb, _, zb]) = (position(&file, a), position(&file, b));
            (xa - xb).hypot(za - zb)
        };
        let nearest = |from: u64, among: &[u64]| {
            among
                .iter()
                .map(|&id| plan(from, id))
                .fold(f64::INFINITY, f64::min)
        };
        let ties: Vec<[u64; 2]> = file
            .elements
            .iter()
            .filter(|e| e.group == "tie")
            .map(|e| e.nodes)
            .collect();
        assert!(ties.len() >= free_front && ties.len() <= free_front + free_rear);
        for &f in &front_ids {
            assert!(
                ties.iter()
                    .any(|&[a, b]| a == f && plan(a, b) == nearest(f, &rear_ids)),
                "{label}: front node {f}"
            );
        }
        for &[a, b] in &ties {
            assert!(
                plan(a, b) == nearest(a, &rear_ids) || plan(a, b) == nearest(b, &front_ids),
                "{label}: tie {a}-{b}"
            );
        }
    }
}

#[test]
fn tie_stiffness_changes_the_ties_rest_lengths_not_the_tensions() {
    let truss = paper_truss(18);
    let base = GenerateSpec::paper(18);
    let mut soft = base.clone();
    soft.tie_stiffness = Some(5_000.0);
    let (plain, plain_report) = form_find_and_deploy(&truss, &base, "default");
    let (file, report) = form_find_and_deploy(&truss, &soft, "tie_stiffness 5000");
    // The tension state depends on the geometry and the targets only.
    for (a, b) in plain_report.groups.iter().zip(&report.groups) {
        assert!(
            (a.min_tension - b.min_tension).abs() <= 1e-9 * a.max_tension,
            "{a:?} {b:?}"
        );
        assert!(
            (a.max_tension - b.max_tension).abs() <= 1e-9 * a.max_tension,
            "{a:?} {b:?}"
        );
    }
    for (a, b) in plain.elements.iter().zip(&file.elements) {
        let k = if a.group == "tie" { 5_000.0 } else { 15_000.0 };
        assert_eq!(b.stiffness, k);
        let l = |e: &meshdeploy_model::net::NetElement| e.rest_length.unwrap();
        if a.group == "tie" {
            // l = L - t/k with the same length L (free nodes at the same places) and
            // tension t = 15000 (L - l_a).
            let [p, q] = a.nodes.map(|id| position(&plain, id));
            let length =
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            let t = (length - l(a)) * 15_000.0;
            assert!(
                (l(b) - (length - t / 5_000.0)).abs() <= 1e-9 * length,
                "tie {}",
                a.id
            );
        } else {
            assert!((l(a) - l(b)).abs() <= 1e-12, "element {}", a.id);
        }
    }
}

#[test]
fn edge_cables_join_neighbouring_batten_ends_with_the_longerons_length() {
    for (bays, rings) in [(12, 1), (18, 2)] {
        let truss = paper_truss(bays);
        let base = GenerateSpec::paper(bays);
        let (plain, _) = generate_form_found(&truss, &base).unwrap();
        for (cables, front, rear) in [
            (EdgeCables::Front, bays, 0),
            (EdgeCables::Rear, 0, bays),
            (EdgeCables::Both, bays, bays),
        ] {
            let label = format!("{bays} bays, {cables:?}");
            let mut spec = base.clone();
            spec.edge_cables = cables;
            spec.edge_tension = Some(30.0);
            spec.edge_stiffness = Some(40_000.0);
            let (file, _) = form_find_and_deploy(&truss, &spec, &label);
            assert_eq!(count(&file, "front_edge"), front, "{label}");
            assert_eq!(count(&file, "rear_edge"), rear, "{label}");
            assert_eq!(file.elements.len(), plain.elements.len() + front + rear);
            let _ = rings;
            // Each joins batten ends j and j+1 of one end; its length is the chord of the
            // deployed ring, R2 = 2 rho_rim sin(pi/n), and stays R2 at every angle (a
            // longeron joins the same two ends).
            let rho_rim = truss.r2() / (2.0 * (std::f64::consts::PI / bays as f64).sin());
            let chord = 2.0 * rho_rim * (std::f64::consts::PI / bays as f64).sin();
            let attach: HashMap<u64, (usize, End)> = file
                .nodes
                .iter()
                .filter_map(|n| n.attach.map(|a| (n.id, (a.batten, a.end))))
                .collect();
            let edges: Vec<_> = file
                .elements
                .iter()
                .filter(|e| e.group.ends_with("_edge"))
                .collect();
            for e in &edges {
                let (a, b) = (attach[&e.nodes[0]], attach[&e.nodes[1]]);
                assert_eq!(b.0, a.0 % bays + 1, "{label}: element {}", e.id);
                assert_eq!(a.1, b.1);
                assert_eq!(a.1 == End::Top, e.group == "front_edge");
                for deg in [90.0, 60.0, 30.0, 1.0_f64] {
                    let phi = deg.to_radians();
                    let length = (truss.node_position(a.0, a.1, phi)
                        - truss.node_position(b.0, b.1, phi))
                    .norm();
                    assert!(
                        (length - chord).abs() <= 1e-12,
                        "{label}: {length} vs {chord}"
                    );
                }
                // Form finding gives them their target, tension k (L - l).
                let t = 40_000.0 * (chord - e.rest_length.unwrap());
                assert!((t - 30.0).abs() <= 1e-7, "{label}: {t}");
            }
            // The rest of the net is the net without edge cables (they join no free node;
            // only the ties' weight in form finding, relative to the mean target, moves).
            let mut moved: f64 = 0.0;
            for (a, b) in plain.elements.iter().zip(&file.elements) {
                assert_eq!(a.nodes, b.nodes);
                moved = moved.max((a.rest_length.unwrap() - b.rest_length.unwrap()).abs());
            }
            assert!(moved <= 1e-9, "{label}: rest lengths moved by {moved:e} m");
            // Over the deployment the edge cables add the constant sum t^2/(2k) to E_c and
            // nothing to dE_c/dphi (to 1e-7 of E_c: the rest lengths above moved by up to
            // 1e-9 m, which moves E_c by about sum t dl).
            let solve = |f: &NetFile| {
                let net = f.compile(bays, RestLengths::Required).unwrap();
                let mut solver =
                    EquilibriumSolver::new(&net, &truss, SolverOptions::default()).unwrap();
                let x = design_state(&net);
                let angles = [80f64.to_radians(), 60f64.to_radians(), 10f64.to_radians()];
                let options = meshdeploy_model::net::CurveOptions::default();
                equilibria_at(&mut solver, &x, &options, &angles, &mut NoObserver).unwrap()
            };
            let offset = edges.len() as f64 * 30.0 * 30.0 / (2.0 * 40_000.0);
            for ((a, _), (b, _)) in solve(&plain).iter().zip(&solve(&file)) {
                assert!(
                    (b.energy - a.energy - offset).abs() <= 1e-7 * b.energy.max(offset),
                    "{label}: {} - {} vs {offset}",
                    b.energy,
                    a.energy
                );
                assert!(
                    // The floor: rounding of t dL/dphi, about 1e-11 m/rad per cable.
                    (b.derivative - a.derivative).abs() <= 1e-6 * a.derivative.abs() + 1e-7,
                    "{label}: {} vs {}",
                    b.derivative,
                    a.derivative
                );
            }
        }
    }
}

#[test]
fn bad_variations_are_named() {
    let truss = paper_truss(18);
    let geometry = meshdeploy_model::net::NetTruss::of(&truss);
    type Edit = Box<dyn Fn(&mut GenerateSpec)>;
    let cases: Vec<(Edit, &str, &str)> = vec![
        (
            Box::new(|s| s.rear_rings = Some(1)),
            "rear_rings",
            "fewer than the 18 batten ends",
        ),
        (
            Box::new(|s| s.rear_rings = Some(0)),
            "rear_rings",
            "at least 1",
        ),
        (
            Box::new(|s| s.rear_rings = Some(251)),
            "rear_rings",
            "at most 250",
        ),
        (
            Box::new(|s| s.tie_stiffness = Some(-1.0)),
            "tie_stiffness",
            "above 0",
        ),
        (
            Box::new(|s| s.tie_stiffness = Some(f64::NAN)),
            "tie_stiffness",
            "above 0",
        ),
        (
            Box::new(|s| s.edge_tension = Some(5.0)),
            "edge_tension",
            "edge cables only",
        ),
        (
            Box::new(|s| s.edge_stiffness = Some(5.0)),
            "edge_stiffness",
            "edge cables only",
        ),
        (
            Box::new(|s| {
                s.edge_cables = EdgeCables::Both;
                s.edge_stiffness = Some(0.0);
            }),
            "edge_stiffness",
            "above 0",
        ),
        (
            Box::new(|s| {
                s.edge_cables = EdgeCables::Front;
                s.edge_tension = Some(2e9);
            }),
            "edge_tension",
            "at most",
        ),
    ];
    for (edit, path, says) in cases {
        let mut spec = GenerateSpec::paper(18);
        edit(&mut spec);
        let e = generate(&geometry, &spec).unwrap_err();
        assert_eq!(e.path, path, "{e}");
        assert!(e.message.contains(says), "{e}");
    }
}

#[test]
fn the_variations_parse_from_json_and_their_defaults_serialize_as_absent() {
    let spec: GenerateSpec = serde_json::from_str(
        r#"{"rings": 2, "focal_length": 1.5, "ties": "every_other_ring", "rear_rings": 3,
            "tie_stiffness": 5000, "edge_cables": "both", "edge_tension": 25}"#,
    )
    .unwrap();
    assert_eq!(spec.ties, TieLayout::EveryOtherRing);
    assert_eq!(spec.edge_cables, EdgeCables::Both);
    assert_eq!(
        (spec.rear_rings, spec.tie_stiffness),
        (Some(3), Some(5000.0))
    );
    let defaults: GenerateSpec = serde_json::from_str(
        r#"{"rings": 2, "focal_length": 1.5, "ties": "all", "edge_cables": "none"}"#,
    )
    .unwrap();
    assert_eq!(
        serde_json::to_value(&defaults).unwrap(),
        serde_json::json!({"rings": 2, "focal_length": 1.5, "stiffness": 15000.0,
                           "front_tension": 20.0})
    );
    let e = serde_json::from_str::<GenerateSpec>(
        r#"{"rings": 2, "focal_length": 1.5, "ties": "some"}"#,
    )
    .unwrap_err();
    assert!(e.to_string().contains("every_other_ring"), "{e}");
}
