//! The collapse: the interior-point iteration against Newton on partly slack states, the
//! nearly slack end, the interior-point repeat rule, and the linear systems split in two
//! domains, each changing the cost and not the curve.

use meshdeploy_model::net::{
    CurveOptions, DeploymentCurve, EquilibriumSolver, NoObserver, SolverOptions, deployment_curve,
};

use super::common::{family_net, full_curve};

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
/// option.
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
