//! The continuation: its Hermite energy curve between the solved angles, cancellation within
//! one solver iteration, and the tension scale of a resumed continuation.

use meshdeploy_model::net::{
    Callbacks, CurveError, CurveOptions, CurvePoint, EquilibriumSolver, ErrorEstimate, NoObserver,
    deployment_curve,
};

use super::common::{full_curve, paper_solver};

/// The Hermite curve the dynamics use, between its solved angles: at the middle of every
/// interval the net is solved afresh (from the design state, not from the curve's states)
/// and compared with the curve, for both error estimates of the step control (tolerance
/// `energy_tolerance` = 1e-5 of the largest energy).
/// - `Neighbour` (the default) assumes a smooth fourth derivative; where elements change
///   state inside an interval `E''` jumps, and the measured error there is 1.9e-5 (12
///   bays) and 3.7e-5 (18 bays, 87.1-87.4 deg, partly slack) of the largest energy.
///   Asserted: 5e-5, and slopes (measured 1.1e-3 and 1.5e-3 of the largest) within 3e-3.
/// - `Quintic` bounds the interval's error by the quintic through both ends' `E, E', E''`
///   and comes closer: measured 6.7e-6 (12 bays, 36 angles) and 1.8e-5 (18 bays, 40
///   angles, where `E''` still jumps inside an interval). Asserted: 1.2e-5 and 2.5e-5,
///   below the neighbour estimate's on each net; slopes 3e-3 (measured 2.8e-3 and 1.1e-3).
#[test]
fn the_energy_curve_holds_between_its_solved_angles() {
    use meshdeploy_model::elastic::HermiteCurve;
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

/// A continuation resumed at an angle already solved keeps the design's tension scale when
/// given it (`CurveOptions::tension_scale`), so the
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

/// Every point's group states agree with the element tensions recorded at it: each group's
/// largest tension is the largest of its elements', and the taut counts of the groups add up
/// to the elements less the point's slack count (the solver's own count, made apart).
#[test]
fn group_states_agree_with_the_element_tensions() {
    let (net, mut solver, mut x) = paper_solver(12);
    let curve = full_curve(&mut solver, &mut x);
    let mut names: Vec<&String> = Vec::new();
    for g in &net.groups {
        if !names.contains(&g) {
            names.push(g);
        }
    }
    assert_eq!(curve.groups.iter().collect::<Vec<_>>(), names);
    assert!(names.len() >= 3, "front, rear and ties: {names:?}");
    assert_eq!(curve.group_states.len(), curve.points.len());
    let mut partly_slack = 0;
    for (k, (point, states)) in curve.points.iter().zip(&curve.group_states).enumerate() {
        let mut taut = 0;
        for (g, name) in names.iter().enumerate() {
            let largest = (0..net.elements.len())
                .filter(|&e| &&net.groups[e] == name)
                .map(|e| curve.tensions[e][k])
                .fold(0.0, f64::max);
            assert_eq!(states[g].max_tension, largest, "{name} at point {k}");
            taut += states[g].taut;
        }
        assert_eq!(taut, net.elements.len() - point.state.slack, "point {k}");
        partly_slack += usize::from(point.state.slack > 0 && taut > 0);
    }
    // The curve passes through partly slack states, so the counts are tested there too.
    assert!(partly_slack > 0);
}
