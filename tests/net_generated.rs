//! Generated nets: the paper's element counts, form finding, the 90 deg solve, the
//! envelope slope against central differences, the residual at every solved angle, and
//! runs of the paper examples (energy balance, summary, tension histories, cancellation).

use std::sync::atomic::{AtomicBool, Ordering};

use meshdeploy::engine::net::TensionSelection;
use meshdeploy::engine::spec::ElasticSpec;
use meshdeploy::engine::{self, EngineError, RunContext, parse_job};
use meshdeploy::model::net::{
    Callbacks, CurveError, CurveOptions, CurvePoint, DeploymentCurve, Equilibrium,
    EquilibriumSolver, ErrorEstimate, GenerateSpec, NetFile, NetTruss, NoObserver, RestLengths,
    SolverOptions, deployment_curve, generate, generate_form_found,
};
mod net_common;

use meshdeploy::model::truss::Truss;
use net_common::{family_net, paper_truss};

/// The paper net of `bays` bays, its solver and the design state.
fn paper_solver(bays: usize) -> (meshdeploy::model::net::Net, EquilibriumSolver, Vec<f64>) {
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
fn full_curve(solver: &mut EquilibriumSolver, x: &mut [f64]) -> DeploymentCurve {
    let all: Vec<usize> = (0..solver.element_count()).collect();
    deployment_curve(solver, x, &CurveOptions::default(), &all, &mut NoObserver).unwrap()
}

fn counts(file: &NetFile) -> [usize; 3] {
    ["front", "rear", "tie"].map(|g| file.elements.iter().filter(|e| e.group == g).count())
}

fn geom(t: &Truss) -> NetTruss {
    NetTruss {
        bays: t.bays(),
        batten_length: t.r1(),
        longeron_length: t.r2(),
    }
}

#[test]
fn generator_reproduces_the_paper_counts_and_the_family() {
    let t18 = paper_truss(18);
    let f = generate(&geom(&t18), &GenerateSpec::paper(18)).unwrap();
    assert_eq!(counts(&f), [72, 72, 19]);
    assert_eq!(f.elements.len(), 163);
    assert_eq!(f.nodes.len(), 2 * 18 + 2 * 19);
    let t12 = paper_truss(12);
    let f = generate(&geom(&t12), &GenerateSpec::paper(12)).unwrap();
    assert_eq!(counts(&f), [30, 30, 7]);
    // The family: bays = 6 (R+1), 3(R+1)(3R+4) - 6(R+1) lattice edges per net, one tie per
    // free node 3R(R+1)+1.
    for r in [3usize, 4] {
        let t = paper_truss(6 * (r + 1));
        let mut spec = GenerateSpec::paper(6 * (r + 1));
        spec.rings = r;
        let f = generate(&geom(&t), &spec).unwrap();
        let edges = 3 * (r + 1) * (3 * r + 4) - 6 * (r + 1);
        assert_eq!(counts(&f), [edges, edges, 3 * r * (r + 1) + 1]);
    }
    // Too few rings for the batten ends: a clear error on `rings`.
    let mut spec = GenerateSpec::paper(18);
    spec.rings = 1;
    let e = generate(&geom(&t18), &spec).unwrap_err();
    assert_eq!(e.path, "rings");
    // Nets that would touch.
    let mut spec = GenerateSpec::paper(18);
    spec.rear_depth = Some(0.7);
    assert_eq!(generate(&geom(&t18), &spec).unwrap_err().path, "rear_depth");
    let mut spec = GenerateSpec::paper(18);
    spec.focal_length = 0.5;
    assert_eq!(
        generate(&geom(&t18), &spec).unwrap_err().path,
        "focal_length"
    );
}

/// Finer nets than the paper's family on a given truss (more rings than `bays / 6 - 1`):
/// the rim lattice nodes fan into the nearest batten ends. Each net keeps the hexagonal
/// lattice of its free nodes (`3R(3R+1)` edges among `3R(R+1)+1` nodes, one tie each),
/// every batten end is reached, at most the `6(2R+1)` lattice edges from ring R to the rim
/// join it (duplicates merged), and the net form-finds and solves over the deployment as
/// the family's do. (12 bays with 3 rings and 18 with 5 have twice as many rim nodes as
/// batten ends; they form-found to a compressed front element while the halfway rim nodes
/// were always rounded up.)
#[test]
fn finer_nets_than_the_family_form_find_and_deploy() {
    for (bays, rings) in [(12, 2), (12, 3), (18, 5)] {
        let t = paper_truss(bays);
        let mut spec = GenerateSpec::paper(bays);
        spec.rings = rings;
        let (file, report) = generate_form_found(&t, &spec).unwrap();
        let free = 3 * rings * (rings + 1) + 1;
        let attached: std::collections::HashMap<u64, usize> = file
            .nodes
            .iter()
            .filter_map(|n| n.attach.as_ref().map(|a| (n.id, a.batten)))
            .collect();
        for group in ["front", "rear"] {
            let els: Vec<_> = file.elements.iter().filter(|e| e.group == group).collect();
            let to_rim: Vec<_> = els
                .iter()
                .filter(|e| e.nodes.iter().any(|id| attached.contains_key(id)))
                .collect();
            assert_eq!(
                els.len() - to_rim.len(),
                3 * rings * (3 * rings + 1),
                "{bays}/{rings}"
            );
            assert!(
                to_rim.len() <= 6 * (2 * rings + 1),
                "{bays}/{rings} {group}"
            );
            let battens: std::collections::HashSet<usize> = to_rim
                .iter()
                .flat_map(|e| e.nodes.iter().filter_map(|id| attached.get(id).copied()))
                .collect();
            assert_eq!(
                battens.len(),
                bays,
                "{bays}/{rings} {group}: every batten end"
            );
        }
        let ties = file.elements.iter().filter(|e| e.group == "tie").count();
        assert_eq!(ties, free);
        assert!(report.front_rms.unwrap() <= 1e-9, "{report:?}");
        assert!(
            report.groups.iter().all(|g| g.min_tension > 0.0),
            "{report:?}"
        );
        assert!(report.solve_max_displacement <= 1e-9);
        let net = file.compile(bays, RestLengths::Required).unwrap();
        let mut solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
        let mut x: Vec<f64> = net
            .free_positions
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect();
        let curve = full_curve(&mut solver, &mut x);
        let (peak, _, _) = curve.peak_tension().unwrap();
        assert!(
            curve
                .points
                .iter()
                .all(|p| p.state.max_residual <= 1e-10 * peak),
            "{bays}/{rings}"
        );
        assert_eq!(
            curve.points[0].state.energy, 0.0,
            "{bays}/{rings}: slack at 1 deg"
        );
        assert!(curve.onset_angle().unwrap() < curve.fully_taut_angle().unwrap());
    }
}

/// On the largest benchmark net (99,361 elements, 28,154 free nodes, split in two domains)
/// the projections of the target tensions onto the equilibrium space are repeated until
/// they stop reducing the residual: the design is in equilibrium to rounding (1.6e-13 N
/// when measured; four projections, as before session 10, left 2e-8 N), so the 90 deg
/// solve has nothing to do and the front stays on the paraboloid to rounding (1.2e-16 m;
/// it was 6.6e-10 m).
#[test]
fn the_largest_benchmark_net_form_finds_to_rounding() {
    let rings = 68;
    let bays = 6 * (rings + 1);
    let t = paper_truss(bays);
    let mut spec = GenerateSpec::paper(bays);
    spec.rings = rings;
    let (_, report) = generate_form_found(&t, &spec).unwrap();
    let t_max = report
        .groups
        .iter()
        .map(|g| g.max_tension)
        .fold(0.0, f64::max);
    assert!(t_max > 10.0, "{t_max}");
    assert!(report.design_residual <= 1e-13 * t_max, "{report:?}");
    assert_eq!(report.solve_max_displacement, 0.0, "{report:?}");
    assert!(report.front_rms.unwrap() <= 1e-14, "{report:?}");
}

#[test]
fn form_finding_puts_the_front_on_the_paraboloid_and_the_90_deg_solve_returns_it() {
    for bays in [12, 18] {
        let t = paper_truss(bays);
        let (file, report) = generate_form_found(&t, &GenerateSpec::paper(bays)).unwrap();
        assert!(report.front_rms.unwrap() <= 1e-9, "{report:?}");
        assert!(report.design_residual <= 1e-10, "{report:?}");
        assert!(report.solve_residual <= 1e-8, "{report:?}");
        assert!(report.solve_max_displacement <= 1e-9, "{report:?}");
        for g in &report.groups {
            assert!(
                g.min_tension > 0.0 && g.ratio >= 1.0 && g.ratio < 1.5,
                "{g:?}"
            );
        }
        // Independent check: a solve at 90 deg from a perturbed guess returns the design.
        let net = file.compile(bays, RestLengths::Required).unwrap();
        let mut solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
        let design: Vec<f64> = net
            .free_positions
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect();
        let mut x: Vec<f64> = design
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.01 * ((i as f64 * 0.7).sin()))
            .collect();
        let eq = solver
            .solve(std::f64::consts::FRAC_PI_2, &mut x, &mut NoObserver)
            .unwrap();
        let worst = x
            .iter()
            .zip(&design)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 1e-9, "{bays}: moved {worst} m");
        assert_eq!(eq.slack, 0);
        // The design energy is that of the form-found tensions, sum t^2/(2k).
        let tens = solver.tensions(&x, std::f64::consts::FRAC_PI_2);
        let e: f64 = tens.iter().map(|t| t * t / (2.0 * 15_000.0)).sum();
        assert!((eq.energy - e).abs() <= 1e-12 * e);
    }
}

/// The equilibrium at `phi` (from `x`, which is left there) and the central difference
/// `(E(phi + h) - E(phi - h)) / 2h` of the energies solved from it.
fn slope_and_difference(
    solver: &mut EquilibriumSolver,
    x: &mut [f64],
    phi: f64,
    h: f64,
) -> (Equilibrium, f64) {
    let eq = solver.solve(phi, x, &mut NoObserver).unwrap();
    let mut energy = |p: f64| {
        solver
            .solve(p, &mut x.to_vec(), &mut NoObserver)
            .unwrap()
            .energy
    };
    let fd = (energy(phi + h) - energy(phi - h)) / (2.0 * h);
    (eq, fd)
}

/// `E''` at `phi` from the refined path tangent and the envelope slope's derivative
/// (`envelope_second_derivative`), and the central difference of the envelope slope over
/// `phi +- h` (fresh solves from the state at `phi`).
fn second_derivative_and_difference(
    solver: &mut EquilibriumSolver,
    x: &mut [f64],
    phi: f64,
    h: f64,
) -> (Equilibrium, f64, f64) {
    let eq = solver.solve(phi, x, &mut NoObserver).unwrap();
    let dx = solver.tangent_refined(x, phi, 10).unwrap();
    let d2 = solver.envelope_second_derivative(x, phi, &dx);
    let mut slope = |p: f64| {
        solver
            .solve(p, &mut x.to_vec(), &mut NoObserver)
            .unwrap()
            .derivative
    };
    let fd = (slope(phi + h) - slope(phi - h)) / (2.0 * h);
    (eq, d2, fd)
}

/// The energy's second derivative along the path (the quintic error estimate's input)
/// against central differences of the exact slope, on the paper's nets and the
/// 3,433-element family net, taut and partly slack (measured worst: 3.4e-6, 7.6e-6 and
/// 8.6e-6 of the larger of |E''| and |E'|; asserted: 1e-4).
#[test]
fn the_energy_s_second_derivative_matches_central_differences_of_the_slope() {
    let h = 1e-5;
    let mut cases: Vec<(String, EquilibriumSolver, Vec<f64>, Vec<f64>)> = Vec::new();
    for bays in [12, 18] {
        let (_, solver, x) = paper_solver(bays);
        cases.push((
            format!("{bays} bays"),
            solver,
            x,
            vec![89.9, 89.0, 87.0, 85.0, 83.0, 81.0],
        ));
    }
    let (t, net, x) = family_net(12);
    let solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
    cases.push((
        "3,433 elements".into(),
        solver,
        x,
        vec![89.9, 88.0, 85.0, 82.0, 80.0, 79.0, 78.5],
    ));
    for (name, mut solver, mut x, angles) in cases {
        let m = solver.element_count();
        let mut partly = 0;
        for deg in angles {
            let (eq, d2, fd) =
                second_derivative_and_difference(&mut solver, &mut x, f64::to_radians(deg), h);
            if eq.energy <= 0.0 {
                continue;
            }
            partly += usize::from(eq.slack > 0 && eq.slack < m);
            let scale = d2.abs().max(eq.derivative.abs());
            let rel = (fd - d2).abs() / scale;
            assert!(
                rel <= 1e-4,
                "{name}, {deg} deg, {} of {m} slack: E'' {d2} vs central difference {fd}",
                eq.slack
            );
        }
        assert!(partly >= 3, "{name}: {partly} partly slack angles");
    }
}

#[test]
fn envelope_slope_matches_central_differences_of_the_energy() {
    for bays in [12, 18] {
        let (_, mut solver, mut x) = paper_solver(bays);
        let h = 1e-5;
        let mut checked = 0;
        for deg in [89.9, 89.0, 87.0, 85.0, 83.0, 81.0] {
            let (eq, fd) = slope_and_difference(&mut solver, &mut x, f64::to_radians(deg), h);
            if eq.energy <= 0.0 {
                continue;
            }
            let scale = eq.derivative.abs().max(eq.energy);
            assert!(
                (fd - eq.derivative).abs() <= 1e-5 * scale,
                "{bays} bays, {deg} deg: envelope {} vs central difference {fd}",
                eq.derivative
            );
            checked += 1;
        }
        assert!(checked >= 4);
        // And in the partly slack states, where elements cross their kink: the angles of
        // the curve with some elements slack and some taut, solved again here in turn
        // (the first from the design state, each next from the one before).
        let (_, mut solver, mut x) = paper_solver(bays);
        let m = solver.element_count();
        let curve = full_curve(&mut solver, &mut x.clone());
        let mut partly: Vec<f64> = curve
            .points
            .iter()
            .filter(|p| p.state.slack > 0 && p.state.slack < m && p.state.energy > 0.0)
            .map(|p| p.state.phi)
            .collect();
        partly.sort_by(|a, b| b.total_cmp(a));
        assert!(
            partly.len() >= 4,
            "{bays} bays: {} partly slack angles",
            partly.len()
        );
        for phi in partly {
            let (eq, fd) = slope_and_difference(&mut solver, &mut x, phi, h);
            let scale = eq.derivative.abs().max(eq.energy);
            assert!(
                (fd - eq.derivative).abs() <= 1e-5 * scale,
                "{bays} bays, {} deg, {} of {m} slack: envelope {} vs central difference {fd}",
                phi.to_degrees(),
                eq.slack,
                eq.derivative
            );
        }
    }
}

#[test]
fn every_solved_angle_is_in_equilibrium() {
    for bays in [12, 18] {
        let (_, mut solver, mut x) = paper_solver(bays);
        let curve = full_curve(&mut solver, &mut x);
        let (peak, _, _) = curve.peak_tension().unwrap();
        for p in &curve.points {
            assert!(p.state.max_residual <= 1e-8, "{bays}: {:?}", p.state);
            assert!(
                p.state.max_residual <= 1e-10 * peak,
                "{bays}: {:?}",
                p.state
            );
        }
        // Angles increase, the curve ends at the start and design angles, the tension
        // histories have one value per angle and their maximum is the reported peak.
        let phis: Vec<f64> = curve.points.iter().map(|p| p.state.phi).collect();
        assert!(phis.windows(2).all(|w| w[1] > w[0]));
        assert!((phis[0] - 1f64.to_radians()).abs() < 1e-12);
        assert!((phis[phis.len() - 1] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let hist_max = curve
            .tensions
            .iter()
            .flat_map(|h| h.iter().copied())
            .fold(0.0, f64::max);
        assert!((hist_max - peak).abs() <= 1e-9 * peak);
        assert!(curve.tensions.iter().all(|h| h.len() == phis.len()));
        // Slack at the start, taut at the design; onset below the fully taut angle.
        assert_eq!(curve.points[0].state.energy, 0.0);
        let onset = curve.onset_angle().unwrap();
        let taut = curve.fully_taut_angle().unwrap();
        assert!(onset < taut && taut < std::f64::consts::FRAC_PI_2);
        // The onset's bracket: slack at its lower end, taut at onset_angle, and solved
        // again from the design state both ways round (independently of the curve).
        let below = curve.onset_slack_below().unwrap();
        assert!(below < onset);
        let m = solver.element_count();
        let (_, mut fresh, mut y) = paper_solver(bays);
        // The curve's tension scale (what counts as slack): the design's largest tension.
        let design = fresh
            .solve(std::f64::consts::FRAC_PI_2, &mut y, &mut NoObserver)
            .unwrap();
        fresh.set_tension_scale(design.max_tension);
        let mut solved = |phi: f64| fresh.solve(phi, &mut y.clone(), &mut NoObserver).unwrap();
        assert!(
            solved(onset).slack < m,
            "{bays} bays: taut at the onset angle"
        );
        assert_eq!(solved(below).slack, m, "{bays} bays: slack below it");
    }
}

fn example(name: &str) -> engine::JobSpec {
    let path = format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"));
    let mut job = parse_job(&std::fs::read_to_string(path).unwrap()).unwrap();
    job.samples = 401;
    job
}

#[test]
fn paper_examples_run_with_energy_balance_and_net_outputs() {
    for name in ["paper-12-bay-net.json", "paper-18-bay-net.json"] {
        let job = example(name);
        let out = engine::run(&job, &RunContext::silent()).unwrap();
        let s = &out.summary;
        assert!(s.energy_balance_relative.abs() <= 1e-6, "{name}: {s:?}");
        let net = s.cable_net.as_ref().unwrap();
        let onset = net.onset_angle.unwrap();
        let taut = net.fully_taut_angle.unwrap();
        assert!(onset < taut, "{name}");
        assert!(net.max_residual <= 1e-8, "{name}: {}", net.max_residual);
        let peak = net.peak_tension.as_ref().unwrap();
        assert!(peak.value > 0.0);
        // The series' elastic energy is zero before the onset and matches the design
        // energy of form finding at the end.
        let phi = out.series.f64("phi").unwrap();
        let e = out.series.f64("elastic_energy").unwrap();
        // The Hermite piece that rises from the last slack angle stays non-negative.
        assert!(e.iter().all(|v| *v >= 0.0), "{name}: negative E_c");
        for (p, e) in phi.iter().zip(e) {
            if *p < onset - 1e-3 {
                assert!(e.abs() <= 1e-12, "{name}: E_c = {e} at {p}");
            }
        }
        assert!(e[e.len() - 1] > 0.0);
        // Tension histories: the time given for each angle is when the motion reaches it.
        let hist = out.net_tensions.as_ref().unwrap();
        let motion = job.build_motion().unwrap();
        for (p, t) in hist.phi.iter().zip(&hist.t) {
            let t = t.unwrap();
            assert!((motion.eval(t).phi - p).abs() <= 1e-9, "{name}: {p} at {t}");
        }
        // `"all"`: every element of the (generated) net, by id, one value per solved
        // angle; a group: exactly its elements, with the same histories.
        let bays = if name.contains("12") { 12 } else { 18 };
        let (file, _) =
            generate_form_found(&paper_truss(bays), &GenerateSpec::paper(bays)).unwrap();
        let selected = |sel: TensionSelection| {
            let mut j = job.clone();
            if let ElasticSpec::CableNet(net) = &mut j.elastic {
                net.tensions = sel;
            }
            engine::run(&j, &RunContext::silent())
                .unwrap()
                .net_tensions
                .unwrap()
        };
        let all = selected(TensionSelection::All);
        let mut ids: Vec<u64> = file.elements.iter().map(|e| e.id).collect();
        ids.sort_unstable();
        assert_eq!(all.elements.keys().copied().collect::<Vec<_>>(), ids);
        assert!(all.elements.values().all(|h| h.len() == all.phi.len()));
        let ties = selected(TensionSelection::Group("tie".into()));
        let tie_ids: Vec<u64> = file
            .elements
            .iter()
            .filter(|e| e.group == "tie")
            .map(|e| e.id)
            .collect();
        assert_eq!(tie_ids.len(), if bays == 12 { 7 } else { 19 });
        assert_eq!(ties.elements.keys().copied().collect::<Vec<_>>(), tie_ids);
        for id in &tie_ids {
            assert_eq!(ties.elements[id], all.elements[id]);
        }
        // The energy balance at every 50th sample, not only at the end.
        let col = |s: &meshdeploy::engine::Series, n: &str| s.f64(n).unwrap().to_vec();
        let [w, kin, el, grav, dis] = [
            "drive_work",
            "kinetic_energy",
            "elastic_energy",
            "gravity_energy",
            "dissipated_energy",
        ]
        .map(|n| col(&out.series, n));
        let last = w.len() - 1;
        let scale = w[last].abs().max(el[last].abs());
        for i in (0..=last).step_by(50) {
            let rhs = kin[i] - kin[0] + el[i] - el[0] + grav[i] - grav[0] + dis[i];
            assert!((w[i] - rhs).abs() <= 1e-6 * scale, "{name} @ {i}");
        }
        // The net's share of the generalized moment is dE_c/dphi: the same job without the
        // net differs from it by that at every sample (the motion is the same). Checked
        // against the series' E_c alone: the central difference over two sample intervals
        // is the mean of dE_c/dphi there, so it lies between the shares at the ends of the
        // interval wherever dE_c/dphi is monotone across it (all but the samples around
        // its peak; 1e-3 of the largest share is allowed for those).
        let mut bare = job.clone();
        bare.elastic = ElasticSpec::None {};
        let out0 = engine::run(&bare, &RunContext::silent()).unwrap();
        let (q, q0) = (
            col(&out.series, "generalized_moment"),
            col(&out0.series, "generalized_moment"),
        );
        assert_eq!(col(&out0.series, "phi"), phi.to_vec());
        let share: Vec<f64> = q.iter().zip(&q0).map(|(a, b)| a - b).collect();
        let peak = share.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        assert!(peak > 0.0, "{name}: the net changes the moment");
        let mut checked = 0;
        for i in 1..last {
            let dphi = phi[i + 1] - phi[i - 1];
            if dphi <= 0.0 {
                continue;
            }
            let fd = (e[i + 1] - e[i - 1]) / dphi;
            let lo = share[i - 1].min(share[i]).min(share[i + 1]);
            let hi = share[i - 1].max(share[i]).max(share[i + 1]);
            assert!(
                fd >= lo - 1e-3 * peak && fd <= hi + 1e-3 * peak,
                "{name} @ {i} (phi {}): dE_c/dphi {fd} by differences, shares {lo}..{hi}",
                phi[i]
            );
            checked += 1;
        }
        assert!(checked > last / 2, "{name}: {checked} samples checked");
    }
}

/// The Hermite curve the dynamics use, between its solved angles: at the middle of every
/// interval the net is solved afresh (from the design state, not from the curve's states)
/// and compared with the curve, for both error estimates of the step control (tolerance
/// `energy_tolerance` = 1e-5 of the largest energy).
/// - `Neighbour` (the default) assumes a smooth fourth derivative; where elements change
///   state inside an interval `E''` jumps, and the measured error there was 1.9e-5 (12
///   bays) and 3.7e-5 (18 bays, 87.1-87.4 deg, partly slack) of the largest energy.
///   Asserted: 5e-5, and slopes (measured 1.1e-3 and 1.5e-3 of the largest) within 3e-3.
/// - `Quintic` bounds the interval's error by the quintic through both ends' `E, E', E''`
///   and comes closer: measured 6.7e-6 (12 bays, 36 angles) and 1.8e-5 (18 bays, 40
///   angles, where `E''` still jumps inside an interval). Asserted: 1.2e-5 and 2.5e-5,
///   below the neighbour estimate's on each net; slopes 3e-3 (measured 2.8e-3 and 1.1e-3).
#[test]
fn the_energy_curve_holds_between_its_solved_angles() {
    use meshdeploy::model::elastic::HermiteCurve;
    for bays in [12, 18] {
        for estimate in [ErrorEstimate::Neighbour, ErrorEstimate::Quintic] {
            let (_, mut solver, x) = paper_solver(bays);
            let options = CurveOptions {
                error_estimate: estimate,
                ..CurveOptions::default()
            };
            let curve =
                deployment_curve(&mut solver, &mut x.clone(), &options, &[], &mut NoObserver)
                    .unwrap();
            let phi: Vec<f64> = curve.points.iter().map(|p| p.state.phi).collect();
            let e: Vec<f64> = curve.points.iter().map(|p| p.state.energy).collect();
            let d: Vec<f64> = curve.points.iter().map(|p| p.state.derivative).collect();
            let e_max = e.iter().fold(0.0, |m: f64, v| m.max(*v));
            let d_max = d.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
            let hermite = HermiteCurve::new(phi.clone(), e, Some(d)).unwrap();
            let (_, mut fresh, y) = paper_solver(bays);
            let design = fresh
                .solve(std::f64::consts::FRAC_PI_2, &mut y.clone(), &mut NoObserver)
                .unwrap();
            fresh.set_tension_scale(design.max_tension);
            let (mut worst_e, mut worst_d) = (0.0f64, 0.0f64);
            for w in phi.windows(2) {
                let mid = 0.5 * (w[0] + w[1]);
                let solved = fresh.solve(mid, &mut y.clone(), &mut NoObserver).unwrap();
                let (he, hd) = hermite.eval(mid);
                worst_e = worst_e.max((he - solved.energy).abs() / e_max);
                worst_d = worst_d.max((hd - solved.derivative).abs() / d_max);
            }
            // The quintic bounds are below what the neighbour estimate gives on each net
            // (1.9e-5 and 3.7e-5), so a silent fallback to it would fail them.
            let (bound_e, bound_d) = match (estimate, bays) {
                (ErrorEstimate::Neighbour, _) => (5e-5, 3e-3),
                (ErrorEstimate::Quintic, 12) => (1.2e-5, 3e-3),
                (ErrorEstimate::Quintic, _) => (2.5e-5, 3e-3),
            };
            assert!(
                worst_e <= bound_e,
                "{bays} bays, {estimate:?}: energy {worst_e:.2e} of the largest"
            );
            assert!(
                worst_d <= bound_d,
                "{bays} bays, {estimate:?}: slope {worst_d:.2e} of the largest"
            );
        }
    }
}

/// A stop check that says stop ends the curve at once, in the middle of an angle's solve:
/// it is not called again, and the curve returns `Cancelled` with the angles accepted so
/// far reported and no more.
#[test]
fn the_curve_stops_within_one_solver_iteration() {
    let full = {
        let (_, mut solver, mut x) = paper_solver(18);
        full_curve(&mut solver, &mut x)
    };
    let (_, mut solver, x) = paper_solver(18);
    let calls = std::cell::Cell::new(0usize);
    let mut accepted = 0;
    let mut observer = Callbacks {
        stop: || {
            calls.set(calls.get() + 1);
            calls.get() > 60
        },
        on_angle: |_: &CurvePoint, _: f64| accepted += 1,
    };
    let result = deployment_curve(
        &mut solver,
        &mut x.clone(),
        &CurveOptions::default(),
        &[],
        &mut observer,
    );
    assert!(matches!(result, Err(CurveError::Cancelled)), "{result:?}");
    assert_eq!(calls.get(), 61, "no check after the one that said stop");
    assert!(
        accepted > 1 && accepted < full.points.len(),
        "stopped mid-curve: {accepted} of {} angles",
        full.points.len()
    );
    assert!(solver.factorisations() < full.factorisations);
}

#[test]
fn the_net_curve_reports_progress_and_stops_when_cancelled() {
    let job = example("paper-12-bay-net.json");
    let cancel = AtomicBool::new(false);
    let seen = std::sync::Mutex::new(Vec::new());
    let progress = |p: engine::Progress| {
        seen.lock().unwrap().push(p);
        if p.phase == engine::Phase::NetCurve && p.fraction > 0.0 {
            cancel.store(true, Ordering::Relaxed);
        }
    };
    let ctx = RunContext {
        progress: &progress,
        cancel: &cancel,
    };
    assert_eq!(engine::run(&job, &ctx).unwrap_err(), EngineError::Cancelled);
    let seen = seen.lock().unwrap();
    assert!(seen.iter().all(|p| p.phase == engine::Phase::NetCurve));
    assert!(seen.windows(2).all(|w| w[1].fraction >= w[0].fraction));
    // The flag, raised at the report of the second accepted angle (89.5 deg), stops the
    // next solve: no angle is accepted after it.
    assert_eq!(
        seen.iter().filter(|p| p.fraction > 0.0).count(),
        1,
        "{seen:?}"
    );
}

#[test]
fn bad_nets_in_jobs_name_the_field() {
    let job = std::fs::read_to_string(format!(
        "{}/examples/paper-12-bay-net.json",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&job).unwrap();
    let t = Truss::new(parse_job(&job).unwrap().truss).unwrap();
    let (file, _) = generate_form_found(&t, &GenerateSpec::paper(12)).unwrap();
    let net = serde_json::to_value(&file).unwrap();
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(Edit, &str)> = vec![
        (
            Box::new(|n| n["elements"][4]["rest_length"] = (-1.0).into()),
            "elastic.cable_net.net.elements[4].rest_length",
        ),
        (
            Box::new(|n| n["elements"][2]["stiffness"] = 0.0.into()),
            "elastic.cable_net.net.elements[2].stiffness",
        ),
        (
            Box::new(|n| n["elements"][3]["nodes"][1] = 9999.into()),
            "elastic.cable_net.net.elements[3].nodes[1]",
        ),
        (
            Box::new(|n| {
                let a = n["elements"][5]["nodes"][0].clone();
                n["elements"][5]["nodes"][1] = a;
            }),
            "elastic.cable_net.net.elements[5].nodes",
        ),
        (
            Box::new(|n| n["elements"][6]["id"] = n["elements"][0]["id"].clone()),
            "elastic.cable_net.net.elements[6].id",
        ),
        (
            Box::new(|n| n["nodes"][3]["attach"]["batten"] = 13.into()),
            "elastic.cable_net.net.nodes[3].attach.batten",
        ),
        (
            Box::new(|n| n["nodes"][1]["id"] = n["nodes"][0]["id"].clone()),
            "elastic.cable_net.net.nodes[1].id",
        ),
        (
            Box::new(|n| {
                n["nodes"]
                    .as_array_mut()
                    .unwrap()
                    .push(serde_json::json!({"id": 5000, "position": [0.0, 1.0, 0.0]}))
            }),
            "elastic.cable_net.net.nodes[38]",
        ),
        (
            Box::new(|n| n["truss"]["bays"] = 14.into()),
            "elastic.cable_net.net.truss",
        ),
    ];
    for (edit, path) in cases {
        let mut n = net.clone();
        edit(&mut n);
        v["elastic"] = serde_json::json!({"cable_net": {"net": n}});
        let e = parse_job(&v.to_string()).unwrap_err();
        assert_eq!(e.path, path, "{e}");
    }
    // Non-finite numbers cannot be written in JSON; they are caught on the model types.
    let mut bad = file.clone();
    bad.nodes[30].position = Some([f64::NAN, 0.0, 0.0]);
    let e = bad.compile(12, RestLengths::Required).unwrap_err();
    assert_eq!(e.path, "nodes[30].position[0]");
    // More than one source, an unknown tension id, a generate that cannot serve the bays.
    v["elastic"] = serde_json::json!({"cable_net": {"net": net, "generate": {"rings": 1, "focal_length": 1.5}}});
    assert_eq!(
        parse_job(&v.to_string()).unwrap_err().path,
        "elastic.cable_net"
    );
    v["elastic"] = serde_json::json!({"cable_net": {"net": net, "tensions": {"ids": [1, 99999]}}});
    assert_eq!(
        parse_job(&v.to_string()).unwrap_err().path,
        "elastic.cable_net.tensions.ids[1]"
    );
    // A group that no element is in (a misspelling) is refused, and the message lists the
    // net's groups.
    v["elastic"] = serde_json::json!({"cable_net": {"net": net, "tensions": {"group": "frnt"}}});
    let e = parse_job(&v.to_string()).unwrap_err();
    assert_eq!(e.path, "elastic.cable_net.tensions.group");
    assert!(e.message.contains("front, rear, tie"), "{e}");
    v["elastic"] =
        serde_json::json!({"cable_net": {"generate": {"rings": 0, "focal_length": 1.5}}});
    assert_eq!(
        parse_job(&v.to_string()).unwrap_err().path,
        "elastic.cable_net.generate.rings"
    );
    // An unresolved file reference passes validation but the engine refuses it.
    v["elastic"] = serde_json::json!({"cable_net": {"file": "net.json"}});
    let job = parse_job(&v.to_string()).unwrap();
    match engine::run(&job, &RunContext::silent()).unwrap_err() {
        EngineError::Invalid(e) => assert_eq!(e.path, "elastic.cable_net.file"),
        other => panic!("{other}"),
    }
}

/// The interior-point iteration against Newton on the partly slack states of the collapse of
/// a 967-element net (42 bays, 6 rings): the minimum energy and the tensions of a convex
/// problem whose objective is strictly convex in the elongations are unique, so both
/// methods must agree on them, whatever free-node positions each lands on.
#[test]
fn interior_point_and_newton_agree_on_partly_slack_states() {
    let (t, net, x0) = family_net(6);
    let newton_only = SolverOptions {
        interior_after: usize::MAX,
        max_iterations: 400,
        ..SolverOptions::default()
    };
    let mut interior_used = 0;
    for phi_deg in [81.3, 80.6, 80.3] {
        let phi = f64::to_radians(phi_deg);
        // Reference: Newton alone, by continuation from the design state.
        let mut newton = EquilibriumSolver::new(&net, &t, newton_only).unwrap();
        let mut x_ref = x0.clone();
        let options = CurveOptions {
            phi_start: phi,
            ..CurveOptions::default()
        };
        let curve =
            deployment_curve(&mut newton, &mut x_ref, &options, &[], &mut NoObserver).unwrap();
        assert_eq!(curve.interior_iterations, 0);
        let reference = newton.state(&x_ref, phi, 0);
        let t_ref = newton.tensions(&x_ref, phi);
        assert!(reference.slack > 0 && reference.slack < net.elements.len());
        // The interior-point iteration from the design positions, far from the solution.
        let first = SolverOptions {
            interior_after: 0,
            tension_scale: newton.options().tension_scale,
            ..SolverOptions::default()
        };
        let mut ipm = EquilibriumSolver::new(&net, &t, first).unwrap();
        let mut x = x0.clone();
        let s = ipm.solve(phi, &mut x, &mut NoObserver).unwrap();
        interior_used += s.interior_iterations;
        assert!(
            s.interior_iterations > 0 && s.interior_iterations <= 40,
            "{s:?}"
        );
        assert!(s.max_residual <= 1e-8, "{s:?}");
        let scale = newton.options().tension_scale;
        assert!(
            (s.energy - reference.energy).abs() <= 1e-10 * reference.energy + 1e-12,
            "{phi_deg} deg: energy {} against {}",
            s.energy,
            reference.energy
        );
        let tensions = ipm.tensions(&x, phi);
        let worst = tensions
            .iter()
            .zip(&t_ref)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-9 * scale,
            "{phi_deg} deg: tensions differ by {worst} N"
        );
        assert!(
            (s.derivative - reference.derivative).abs()
                <= 1e-8 * reference.derivative.abs().max(1.0),
            "{phi_deg} deg: slope {} against {}",
            s.derivative,
            reference.derivative
        );
    }
    assert!(interior_used > 0);
}

/// The nearly slack end of the collapse on a 3,433-element net (78 bays, 12 rings), where
/// a few hundred elements still carry hundredths of a newton and the rest are slack, many
/// at their kink. The continuation must pass through it with every angle solved to the
/// tolerance; and the interior-point iteration, started from the design positions (far
/// from the solution, not warm), must reach the same unique energy and tensions there.
#[test]
fn the_nearly_slack_end_of_the_collapse_is_solved() {
    let (t, net, x0) = family_net(12);
    let m = net.elements.len();
    assert_eq!(m, 3433);
    let mut solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
    let mut x = x0.clone();
    let curve = full_curve(&mut solver, &mut x);
    let scale = solver.options().tension_scale;
    let design = curve.points[curve.points.len() - 1].state.energy;
    assert_eq!(curve.inexact_angles, 0);
    for p in &curve.points {
        assert!(p.state.max_residual <= 1e-10 * scale, "{:?}", p.state);
    }
    // The last taut angle above the fully slack ones is nearly slack.
    let (k, last) = curve
        .points
        .iter()
        .enumerate()
        .find(|(_, p)| p.state.slack < m)
        .unwrap();
    let s = last.state;
    assert!(
        s.energy > 0.0 && s.energy < 1e-3 * design && s.slack > m / 2,
        "{s:?} against {design} J"
    );
    // The interior-point iteration first, from the design positions.
    let first = SolverOptions {
        interior_after: 0,
        tension_scale: scale,
        ..SolverOptions::default()
    };
    let mut ipm = EquilibriumSolver::new(&net, &t, first).unwrap();
    let mut y = x0;
    let r = ipm.solve(s.phi, &mut y, &mut NoObserver).unwrap();
    assert!(r.interior_iterations > 0, "{r:?}");
    assert!(r.max_residual <= 1e-10 * scale, "{r:?}");
    assert!(
        (r.energy - s.energy).abs() <= 1e-8 * s.energy,
        "energy {} against {}",
        r.energy,
        s.energy
    );
    let worst = ipm
        .tensions(&y, s.phi)
        .iter()
        .zip(&curve.tensions)
        .map(|(a, h)| (a - h[k]).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-9 * scale, "tensions differ by {worst} N");
}

/// The cubic Hermite interpolant of a curve's `(phi, E, E')` table at `phi` (written here
/// from its definition, independently of the engine's curve).
fn hermite_energy(curve: &DeploymentCurve, phi: f64) -> f64 {
    let p = &curve.points;
    let i = p
        .windows(2)
        .position(|w| w[0].state.phi <= phi && phi <= w[1].state.phi)
        .unwrap();
    let (a, b) = (&p[i].state, &p[i + 1].state);
    let h = b.phi - a.phi;
    let s = (phi - a.phi) / h;
    let (h00, h10) = (
        2.0 * s.powi(3) - 3.0 * s * s + 1.0,
        s.powi(3) - 2.0 * s * s + s,
    );
    let (h01, h11) = (-2.0 * s.powi(3) + 3.0 * s * s, s.powi(3) - s * s);
    h00 * a.energy + h10 * h * a.derivative + h01 * b.energy + h11 * h * b.derivative
}

/// Entering the interior-point iteration after 1 Newton iteration instead of 10 when the
/// solve before went there (`interior_after_repeat`) changes the path to each equilibrium,
/// not the equilibria: on the 3,433-element net, whose collapse goes there, the curve with
/// the option and the one without give the same energy curve (every solved angle of one on
/// the other's Hermite interpolant within the step control's tolerance, and equal energies
/// where both solved the same angle; when measured, both solved the same 28 angles, their
/// energies 1e-17 J apart), every angle in equilibrium, with fewer factorisations with the
/// option (61 against 67 in session 12; 73 against 79 with 3 Newton iterations in
/// session 7).
#[test]
fn the_interior_point_repeat_rule_changes_the_cost_not_the_curve() {
    let (t, net, x0) = family_net(12);
    let run = |options: SolverOptions| {
        let mut solver = EquilibriumSolver::new(&net, &t, options).unwrap();
        let mut x = x0.clone();
        let curve = full_curve(&mut solver, &mut x);
        (curve, solver.options().tension_scale)
    };
    let defaults = SolverOptions::default();
    assert!(defaults.interior_after_repeat < defaults.interior_after);
    let (with, scale) = run(defaults);
    let (without, _) = run(SolverOptions {
        interior_after_repeat: defaults.interior_after,
        ..defaults
    });
    for c in [&with, &without] {
        assert!(c.interior_iterations > 0);
        assert_eq!(c.inexact_angles, 0);
        for p in &c.points {
            assert!(p.state.max_residual <= 1e-10 * scale, "{:?}", p.state);
        }
    }
    assert!(
        with.factorisations < without.factorisations,
        "{} factorisations with the rule, {} without",
        with.factorisations,
        without.factorisations
    );
    let (worst, common, e_max) = curve_difference(&with, &without);
    assert!(common >= 2);
    assert!(worst <= 1e-4 * e_max, "{worst} J of {e_max} J");
}

/// How far two curves of one net are apart: the largest distance of a solved energy of
/// either from the other's Hermite interpolant [J], and the number of angles both solved
/// (asserting that their energies agree there within 1e-9 of the largest energy); with the
/// largest energy [J].
fn curve_difference(a: &DeploymentCurve, b: &DeploymentCurve) -> (f64, usize, f64) {
    let e_max = a.points.iter().map(|p| p.state.energy).fold(0.0, f64::max);
    let (mut worst, mut common) = (0.0f64, 0);
    for (a, b) in [(a, b), (b, a)] {
        for p in &b.points {
            let s = p.state;
            worst = worst.max((hermite_energy(a, s.phi) - s.energy).abs());
            if let Some(q) = a.points.iter().find(|q| q.state.phi == s.phi) {
                common += 1;
                assert!(
                    (q.state.energy - s.energy).abs() <= 1e-9 * e_max,
                    "{} deg: {} J against {} J",
                    s.phi.to_degrees(),
                    q.state.energy,
                    s.energy
                );
            }
        }
    }
    (worst, common, e_max)
}

/// Splitting the linear systems in two domains solved on two threads
/// (`SolverOptions::split_min_free`) changes how each Newton and interior-point system is
/// solved, not its solution. On the 3,433-element net, forced to split, the separator is
/// one row of 2R + 1 = 25 free nodes in each net, and the curve is the whole
/// factorisation's: every solved angle of one on the other's Hermite interpolant within the
/// step control's tolerance, equal energies at common angles, every angle in equilibrium.
/// (When measured, both solved the same 28 angles with 61 factorisations.)
#[test]
fn the_split_linear_systems_give_the_curve_of_the_whole_factorisation() {
    let (t, net, x0) = family_net(12);
    let run = |split_min_free: usize| {
        let options = SolverOptions {
            split_min_free,
            ..SolverOptions::default()
        };
        let mut solver = EquilibriumSolver::new(&net, &t, options).unwrap();
        let separator = solver.separator_dofs();
        let mut x = x0.clone();
        let curve = full_curve(&mut solver, &mut x);
        (curve, separator, solver.options().tension_scale)
    };
    let (split, separator, scale) = run(0);
    let (whole, none, _) = run(usize::MAX);
    assert_eq!(none, 0);
    assert_eq!(separator, 3 * 2 * 25);
    for c in [&split, &whole] {
        assert!(c.interior_iterations > 0, "the collapse is solved");
        assert_eq!(c.inexact_angles, 0);
        for p in &c.points {
            assert!(p.state.max_residual <= 1e-10 * scale, "{:?}", p.state);
        }
    }
    let (worst, common, e_max) = curve_difference(&split, &whole);
    assert!(common >= 2);
    assert!(worst <= 1e-4 * e_max, "{worst} J of {e_max} J");
}

/// A continuation resumed at an angle already solved keeps the design's tension scale when
/// given it (`CurveOptions::tension_scale`, as the `equilibrium` command does), so the
/// residual test and the slack count below do not depend on the angles asked for before;
/// without it the scale is the largest tension where the leg starts.
#[test]
fn a_resumed_continuation_keeps_the_design_tension_scale() {
    let (_, mut solver, mut x) = paper_solver(18);
    let deg = std::f64::consts::PI / 180.0;
    let design = solver
        .solve(90.0 * deg, &mut x, &mut NoObserver)
        .unwrap()
        .max_tension;
    assert!(design > 1.0, "{design}");
    let leg = |solver: &mut EquilibriumSolver, x: &mut [f64], from: f64, to: f64, scale| {
        let options = CurveOptions {
            phi_start: to * deg,
            phi_end: from * deg,
            tension_scale: scale,
            ..CurveOptions::default()
        };
        deployment_curve(solver, x, &options, &[], &mut NoObserver).unwrap()
    };
    leg(&mut solver, &mut x, 90.0, 85.0, Some(design));
    assert_eq!(solver.options().tension_scale, design);
    let at_85 = solver.state(&x, 85.0 * deg, 0).max_tension;
    // (The largest tension changes on the way down: it rises to twice the design's here.)
    assert!(
        (at_85 - design).abs() > 0.1 * design,
        "{at_85} against {design}"
    );
    let mut x_resumed = x.clone();
    leg(&mut solver, &mut x, 85.0, 82.0, Some(design));
    assert_eq!(solver.options().tension_scale, design);
    // Without it: the largest tension at 85 deg.
    let (_, mut fresh, _) = paper_solver(18);
    leg(&mut fresh, &mut x_resumed, 85.0, 82.0, None);
    assert!(
        (fresh.options().tension_scale - at_85).abs() <= 1e-9 * design,
        "{} against {at_85}",
        fresh.options().tension_scale
    );
}
