//! Form finding of generated nets: the design in equilibrium, the front on the paraboloid,
//! the 90 deg solve returning the design; the 1e5-element benchmark net (ignored by default).

use meshdeploy_model::net::{
    EquilibriumSolver, GenerateSpec, NoObserver, RestLengths, SolverOptions, generate_form_found,
};

use super::common::paper_truss;

/// On the largest benchmark net (99,361 elements, 28,154 free nodes, split in two domains)
/// the projections of the target tensions onto the equilibrium space are repeated until
/// they stop reducing the residual: the design is in equilibrium to rounding (1.6e-13 N
/// when measured; four projections leave 2e-8 N), so the 90 deg solve has nothing to do
/// and the front stays on the paraboloid to rounding (1.2e-16 m).
#[test]
#[ignore = "1e5 elements: run with cargo test --release -p meshdeploy-model --test net -- --include-ignored"]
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
