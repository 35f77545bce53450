//! The planner against closed forms and the engine's own integration of the active arcs.

use std::f64::consts::FRAC_PI_2;

use super::*;
use crate::elastic::ElasticCurve;
use crate::ode::{Stop, Tolerances, integrate};

fn paper_dynamics(xi: f64) -> Dynamics {
    crate::dynamics::paper_truss_dynamics(xi)
}

fn braking_drive(max_accel: f64) -> Limits {
    Limits {
        max_force: 1e9,
        min_force: -1e9,
        latch_speed: Some(0.0),
        max_speed: None,
        max_accel: Some(max_accel),
        max_cable_speed: None,
    }
}

const START: f64 = 1.0 * std::f64::consts::PI / 180.0;

fn grid(cells: usize) -> Grid {
    Grid {
        phi_start: START,
        phi_end: FRAC_PI_2,
        cells,
    }
}

/// Bang-bang under an acceleration limit alone: `T = 2 sqrt(dphi / a)`, approached as the
/// grid is refined (odd cell counts, so the switch at mid-range falls inside a cell).
#[test]
fn acceleration_limit_alone_gives_bang_bang() {
    let dynamics = paper_dynamics(0.0);
    let a = 2e-3;
    let exact = 2.0 * ((FRAC_PI_2 - START) / a).sqrt();
    let mut errors = Vec::new();
    for cells in [101, 201, 401, 801, 1601] {
        let plan = plan_min_time(&dynamics, &braking_drive(a), &grid(cells)).unwrap();
        let motion = plan.outcome.expect("feasible");
        errors.push((motion.duration() - exact).abs() / exact);
        // Accelerate, then decelerate, switching at mid-range.
        let arcs = motion.arcs();
        assert_eq!(arcs.first().map(|a| a.2), Some(Active::MaxAccel));
        assert_eq!(arcs.last().map(|a| a.2), Some(Active::MaxDecel));
        assert!(arcs.len() <= 3, "{arcs:?}");
        assert!(motion.speed[motion.speed.len() - 1].abs() < 1e-12);
    }
    let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
    assert!(errors[4] < 1e-6, "{errors:?}");
    for p in &orders {
        assert!(*p > 1.9, "observed order {p} ({errors:?})");
    }
}

/// With a cable (force >= 0) the same truss cannot be stopped: its inertia falls as it
/// deploys, so nothing slows it, and no motion of finite duration latches at rest.
#[test]
fn a_cable_cannot_stop_a_truss_whose_inertia_falls() {
    let dynamics = paper_dynamics(0.0);
    let (m0, _) = dynamics.inertia.eval(START);
    let (m1, _) = dynamics.inertia.eval(FRAC_PI_2);
    assert!(m1 < m0);
    let limits = Limits {
        min_force: 0.0,
        ..braking_drive(2e-3)
    };
    let plan = plan_min_time(&dynamics, &limits, &grid(401)).unwrap();
    let why = plan.outcome.expect_err("no motion stops");
    assert!(
        why.reason.contains("no motion of finite duration latches"),
        "{}",
        why.reason
    );
    // The corridor admits rest only: every speed is zero or empty.
    for i in 0..plan.corridor.phi.len() {
        if let Some((_, hi)) = plan.corridor.speed_bounds(i) {
            assert!(hi <= 1e-12, "node {i}: {hi}");
        }
    }
    assert!(plan.least_latch_speed.expect("reachable") < 1e-12);
    // With a latch speed allowed, the same cable plans a motion, latching no slower than
    // energy conservation from the start allows.
    let limits = Limits {
        latch_speed: Some(0.01),
        ..limits
    };
    let plan = plan_min_time(&dynamics, &limits, &grid(401)).unwrap();
    let motion = plan.outcome.expect("feasible with a latch speed");
    assert!(motion.speed[motion.speed.len() - 1] <= 0.01 * (1.0 + 1e-9));
    assert!(
        motion.force.iter().all(|f| *f >= -1e-9),
        "{:?}",
        motion.force
    );
}

/// The truss under its full cable force: the planned motion against the engine's
/// Dormand-Prince integration of `M phiddot + 1/2 M' phidot^2 + c phidot = F_max / g`
/// (relative errors of the duration and the latch speed). The limits are imposed at the
/// end of each cell, damping implicitly: with the paper's damping (1 N m/(deg/s) per
/// hinge, a damping time of milliseconds, far below a cell) the cells follow the balance
/// of drive and damping to second order; without damping the scheme is first order; in
/// between, where a cell lasts about a damping time, the error passes through a plateau.
#[test]
fn a_full_force_arc_matches_the_integrated_equation() {
    // (xi [N m s/rad], max_force [N], least observed order, largest error at 4000 cells)
    let cases = [
        (57.295_779_513_082_32, 2.0, 1.7, 1e-5),
        (0.0, 0.02, 0.8, 3e-3),
        (0.5, 0.02, f64::NEG_INFINITY, 3e-4),
    ];
    for (xi, max_force, order, tolerance) in cases {
        let dynamics = paper_dynamics(xi);
        let c = dynamics.damping_coefficient();
        let f = |_t: f64, y: &[f64; 2]| {
            let (m, dm) = dynamics.inertia.eval(y[0]);
            let q = max_force / dynamics.force_per_moment(y[0]);
            [y[1], (q - 0.5 * dm * y[1] * y[1] - c * y[1]) / m]
        };
        let (stop, _) = integrate(
            f,
            0.0,
            [START, 0.0],
            1e9,
            1e-6,
            &Tolerances::default(),
            1,
            |_t, y, out| out[0] = FRAC_PI_2 - y[0],
            |_| {},
        )
        .expect("the arc integrates");
        let Stop::Event { t, y, .. } = stop else {
            panic!("the truss latches");
        };
        let limits = Limits {
            max_force,
            min_force: 0.0,
            latch_speed: None,
            max_speed: None,
            max_accel: None,
            max_cable_speed: None,
        };
        let mut errors = Vec::new();
        for cells in [500, 1000, 2000, 4000] {
            let plan = plan_min_time(&dynamics, &limits, &grid(cells)).unwrap();
            let motion = plan.outcome.expect("feasible");
            assert!(
                motion.active.iter().all(|a| *a == Active::MaxForce),
                "{:?}",
                motion.arcs()
            );
            let latch = motion.speed[motion.speed.len() - 1];
            errors.push((motion.duration() - t).abs() / t);
            errors.push((latch - y[1]).abs() / y[1]);
        }
        let duration: Vec<f64> = errors.iter().step_by(2).copied().collect();
        assert!(duration[3] < tolerance, "xi {xi}: {errors:?}");
        for w in duration.windows(2) {
            assert!((w[0] / w[1]).log2() > order, "xi {xi}: {duration:?}");
        }
        assert!(errors[7] < tolerance, "xi {xi}: {errors:?}");
    }
}

/// A drive too weak to hold the net is refused at the angle where the net wins.
#[test]
fn a_drive_weaker_than_the_net_stops_where_the_net_wins() {
    let mut dynamics = paper_dynamics(0.0);
    dynamics.elastic = ElasticCurve::Polynomial(
        crate::elastic::OnsetPolynomial::new(vec![720.0, -1200.0, 500.0], 1.2)
            .expect("a quadratic net energy"),
    );
    let limits = Limits {
        max_force: 5.0,
        min_force: 0.0,
        latch_speed: None,
        max_speed: None,
        max_accel: None,
        max_cable_speed: None,
    };
    let plan = plan_min_time(&dynamics, &limits, &grid(800)).unwrap();
    let why = plan.outcome.expect_err("the net wins");
    assert!(
        why.reason.contains("holding the truss at"),
        "{}",
        why.reason
    );
    // The truss coasts past the angle where holding it first needs more than max_force,
    // but not by more than its kinetic energy there allows.
    let hold = |phi: f64| dynamics.elastic.eval(phi).1 * dynamics.force_per_moment(phi);
    assert!(hold(why.phi) > 5.0, "{why:?}");
    assert!(why.phi < FRAC_PI_2 && why.phi > 1.2, "{why:?}");
    assert!(plan.least_latch_speed.is_none());
}

#[test]
fn bad_limits_name_their_field() {
    let dynamics = paper_dynamics(0.0);
    let mut limits = braking_drive(1e-3);
    limits.min_force = 2e9;
    assert_eq!(
        plan_min_time(&dynamics, &limits, &grid(10))
            .unwrap_err()
            .path,
        "min_force"
    );
    let limits = Limits {
        max_speed: Some(-1.0),
        ..braking_drive(1e-3)
    };
    assert_eq!(
        plan_min_time(&dynamics, &limits, &grid(10))
            .unwrap_err()
            .path,
        "max_speed_deg"
    );
    assert_eq!(
        plan_min_time(&dynamics, &braking_drive(1e-3), &grid(1))
            .unwrap_err()
            .path,
        "grid"
    );
}

/// RMS distance of a motion's speed from a reference over the angle [rad/s].
fn distance(motion: &TimeOptimal, reference: &dyn Fn(f64) -> f64) -> f64 {
    let (mut sum, mut length) = (0.0, 0.0);
    for i in 1..motion.phi.len() {
        let h = motion.phi[i] - motion.phi[i - 1];
        let d = |k: usize| (motion.speed[k] - reference(motion.phi[k])).powi(2);
        sum += 0.5 * h * (d(i - 1) + d(i));
        length += h;
    }
    (sum / length).sqrt()
}

/// Under an acceleration limit alone, the motion closest to a constant speed ramps up to it
/// at the limit, cruises and ramps down to the latch: pointwise
/// `min(v, sqrt(2 a (phi - phi_0)), sqrt(2 a (phi_1 - phi)))`, to a level of the corridor.
#[test]
fn the_closest_motion_to_a_constant_speed_ramps_cruises_and_ramps() {
    let dynamics = paper_dynamics(0.0);
    let a = 2e-3;
    let v = 0.03;
    let reference = move |_phi: f64| v;
    let g = grid(801);
    let plan = plan_closest(
        &dynamics,
        &braking_drive(a),
        &g,
        &Closest {
            reference: &reference,
            max_duration: None,
        },
    )
    .unwrap();
    let motion = plan.outcome.expect("feasible");
    let level = v / LEVELS as f64 * 4.0;
    for (phi, speed) in motion.phi.iter().zip(&motion.speed) {
        let exact = v
            .min((2.0 * a * (phi - START)).max(0.0).sqrt())
            .min((2.0 * a * (FRAC_PI_2 - phi)).max(0.0).sqrt());
        assert!((speed - exact).abs() < level, "{phi}: {speed} vs {exact}");
    }
    // The cruise takes (dphi - v^2/a) / v, each ramp v/a.
    let exact = (FRAC_PI_2 - START - v * v / a) / v + 2.0 * v / a;
    assert!(
        (motion.duration() - exact).abs() < 1e-2 * exact,
        "{} vs {exact}",
        motion.duration()
    );
}

/// The closest motion is no farther from its reference than other motions within the same
/// limits (here the time-optimal one and the closest motions to other references), and a
/// duration limit holds: below the time-optimal duration it is infeasible, with the reason.
#[test]
fn the_closest_motion_is_closest_and_keeps_its_duration() {
    let mut dynamics = paper_dynamics(57.295_779_513_082_32);
    dynamics.elastic = ElasticCurve::Polynomial(
        crate::elastic::OnsetPolynomial::new(vec![72.0, -120.0, 50.0], 1.2)
            .expect("a quadratic net energy"),
    );
    let limits = Limits {
        max_force: 500.0,
        min_force: 0.0,
        latch_speed: Some(0.001),
        max_speed: None,
        max_accel: None,
        max_cable_speed: None,
    };
    let g = grid(400);
    let fastest = plan_min_time(&dynamics, &limits, &g)
        .unwrap()
        .outcome
        .unwrap();
    // A reference faster than anything feasible in the middle, slow at the ends.
    let reference =
        |phi: f64| 0.2 * ((phi - START) / (FRAC_PI_2 - START) * std::f64::consts::PI).sin();
    let closest = |reference: &dyn Fn(f64) -> f64, max_duration| {
        plan_closest(
            &dynamics,
            &limits,
            &g,
            &Closest {
                reference,
                max_duration,
            },
        )
        .unwrap()
        .outcome
    };
    let best = closest(&reference, None).expect("feasible");
    let d = distance(&best, &reference);
    assert!(d <= distance(&fastest, &reference) * (1.0 + 1e-9));
    let mut seed: u64 = 12345;
    for _ in 0..8 {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1442695040888963407);
        let (k, s) = (
            1.0 + (seed >> 60) as f64,
            0.01 + 0.1 * ((seed >> 20) % 1000) as f64 / 1000.0,
        );
        let other = move |phi: f64| s * (1.0 + (k * phi).sin());
        let motion = closest(&other, None).expect("feasible");
        assert!(
            motion
                .force
                .iter()
                .all(|f| *f >= -1e-6 && *f <= 500.0 * (1.0 + 1e-9))
        );
        assert!(
            d <= distance(&motion, &reference) + 2e-3 * 0.2,
            "{d} vs {}",
            distance(&motion, &reference)
        );
    }
    // A duration limit between the fastest and the free closest motion's duration is met.
    let free = best.duration();
    assert!(free > fastest.duration());
    let limit = 0.5 * (free + fastest.duration());
    let kept = closest(&reference, Some(limit)).expect("feasible");
    assert!(
        kept.duration() <= limit && kept.duration() > 0.9 * limit,
        "{} vs {limit}",
        kept.duration()
    );
    // No closer than the free optimum, to the levels' resolution.
    assert!(distance(&kept, &reference) >= d - 0.2 / LEVELS as f64);
    let why = closest(&reference, Some(0.9 * fastest.duration())).expect_err("too short");
    assert!(why.reason.contains("keep_duration"), "{}", why.reason);
}
