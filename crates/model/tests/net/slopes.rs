//! The envelope slope and the energy's second derivative against central differences, and
//! the residual at every solved angle of the curve.

use meshdeploy_model::net::{Equilibrium, EquilibriumSolver, NoObserver, SolverOptions};

use super::common::{family_net, full_curve, paper_solver};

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
