//! The physics core against independent computations: kinetic energy from finite
//! differences of node positions, Eq. 26, energy balances, closed-form free motion.

use meshdeploy_engine::{self as engine, RunContext, parse_job};
use meshdeploy_model::actual;
use meshdeploy_model::dynamics::Dynamics;
use meshdeploy_model::elastic::{ElasticCurve, HermiteCurve};
use meshdeploy_model::gravity::Gravity;
use meshdeploy_model::inertia::{Inertia, Kinetics};
use meshdeploy_model::ode::{Stop, Tolerances};
use meshdeploy_model::truss::{Body, BodyKind, Truss, TrussParams};
use nalgebra::Vector3;

fn truss(n: usize) -> Truss {
    let mut p = TrussParams::paper_18_bay();
    p.bays = n;
    Truss::new(p).unwrap()
}

fn pos(t: &Truss, b: &Body, phi: f64) -> (Vector3<f64>, Vector3<f64>) {
    (
        t.node_position(b.a.batten, b.a.end, phi),
        t.node_position(b.b.batten, b.b.end, phi),
    )
}

/// `M(phi)` from node velocities obtained by central differences of positions only:
/// `sum m |v_c|^2 (+ J w^2 for rods)`, `w` from the perpendicular part of the ends'
/// relative velocity. Returns (translational, rotational) parts.
fn inertia_by_differences(t: &Truss, phi: f64) -> (f64, f64) {
    let h = 1e-5;
    let (mut trans, mut rot) = (0.0, 0.0);
    for b in t.bodies() {
        let (a1, b1) = pos(t, &b, phi + h);
        let (a0, b0) = pos(t, &b, phi - h);
        let (a, bb) = pos(t, &b, phi);
        let va = (a1 - a0) / (2.0 * h);
        let vb = (b1 - b0) / (2.0 * h);
        let vc = (va + vb) * 0.5;
        trans += b.mass * vc.norm_squared();
        if b.kind.is_rod() {
            let d = bb - a;
            let len = d.norm();
            let e = d / len;
            let rel = vb - va;
            let omega = rel.cross(&e).norm() / len;
            let j = b.mass * len * len / 12.0;
            rot += j * omega * omega;
        }
    }
    (trans, rot)
}

#[test]
fn inertia_matches_kinetic_energy_from_finite_differences() {
    for n in [4, 6, 12, 18] {
        let t = truss(n);
        let rigid = Inertia::new(&t, Kinetics::RigidRod);
        let lumped = Inertia::new(&t, Kinetics::LumpedMass);
        for k in 1..=40 {
            let phi = 0.02 + (std::f64::consts::FRAC_PI_2 - 0.02) * k as f64 / 40.0;
            let (trans, rot) = inertia_by_differences(&t, phi);
            let (m, _) = rigid.eval(phi);
            let (ml, _) = lumped.eval(phi);
            assert!(
                ((m - (trans + rot)) / m).abs() < 1e-7,
                "n = {n}, phi = {phi}: {m} vs {}",
                trans + rot
            );
            assert!(((ml - trans) / ml).abs() < 1e-7, "lumped n = {n}");
            // Lumped mass is below rigid rod by exactly the rotational terms.
            assert!(ml < m);
            assert!(((m - ml) - rot).abs() < 1e-7 * m, "rotation n = {n}");
        }
    }
}

#[test]
fn inertia_derivative_matches_central_difference() {
    for n in [4, 6, 12, 18] {
        let t = truss(n);
        for model in [Kinetics::RigidRod, Kinetics::LumpedMass] {
            let inertia = Inertia::new(&t, model);
            let h = 1e-6;
            for k in 1..40 {
                let phi = 1.55 * k as f64 / 40.0 + 0.01;
                let fd = (inertia.eval(phi + h).0 - inertia.eval(phi - h).0) / (2.0 * h);
                let (m, dm) = inertia.eval(phi);
                assert!(
                    (dm - fd).abs() < 1e-7 * m,
                    "n = {n} phi = {phi}: {dm} vs {fd}"
                );
            }
        }
    }
}

#[test]
fn the_diagonal_shortening_is_not_counted_as_rotation() {
    // The paper's Eq. 11 divides the whole relative speed of the diagonal's ends by its
    // length; the correct angular speed uses only the perpendicular part. With only
    // diagonal mass the difference is m3/12 (dL/dphi)^2 per diagonal.
    let mut p = TrussParams::paper_18_bay();
    p.masses = meshdeploy_model::truss::Masses {
        batten: 0.0,
        longeron: 0.0,
        diagonal: 1.0,
        hinge_3d: 0.0,
        hinge_5d: 0.0,
        sleeve: 0.0,
    };
    let t = Truss::new(p).unwrap();
    let phi = 0.9;
    let (m, _) = Inertia::new(&t, Kinetics::RigidRod).eval(phi);
    let mut eq11 = 0.0;
    let h = 1e-6;
    for b in t.bodies().iter().filter(|b| b.kind == BodyKind::Diagonal) {
        let (a1, b1) = pos(&t, b, phi + h);
        let (a0, b0) = pos(&t, b, phi - h);
        let vc = ((a1 + b1) - (a0 + b0)) / (4.0 * h);
        let rel = ((b1 - a1) - (b0 - a0)) / (2.0 * h);
        let len = t.diagonal_length(phi);
        let w_eq11 = rel.norm() / len;
        eq11 += vc.norm_squared() + len * len / 12.0 * w_eq11 * w_eq11;
    }
    let want_gap = 18.0 / 12.0 * t.diagonal_length_rate(phi).powi(2);
    assert!(
        ((eq11 - m) - want_gap).abs() < 1e-8,
        "{} vs {want_gap}",
        eq11 - m
    );
}

#[test]
fn gravity_along_minus_y_is_eq_26() {
    for n in [4, 12, 18] {
        let t = truss(n);
        let g = Gravity::new(&t, Vector3::new(0.0, -9.8, 0.0));
        let m = &t.params().masses;
        let k = n as f64
            * (0.5 * (m.hinge_3d + m.hinge_5d + m.sleeve + m.batten + m.diagonal) + m.longeron)
            * 9.8
            * t.r2();
        for i in 0..=20 {
            let phi = 0.01 + 1.56 * i as f64 / 20.0;
            let (e, de) = g.eval(phi);
            // Eq. 26: E_g = k sin(pi/2 - phi).
            let eq26 = k * (std::f64::consts::FRAC_PI_2 - phi).sin();
            assert!((e - eq26).abs() < 1e-12 * k, "n = {n}");
            assert!((de + k * phi.sin()).abs() < 1e-12 * k);
        }
        assert!(g.eval(std::f64::consts::FRAC_PI_2).0.abs() < 1e-12);
    }
}

#[test]
fn gravity_in_any_direction_is_the_centroid_potential() {
    let t = truss(12);
    let gv = Vector3::new(3.0, -1.0, 7.0);
    let g = Gravity::new(&t, gv);
    let direct = |phi: f64| -> f64 {
        t.bodies()
            .iter()
            .map(|b| {
                let (a, bb) = pos(&t, b, phi);
                -b.mass * gv.dot(&((a + bb) * 0.5))
            })
            .sum()
    };
    let e90 = direct(std::f64::consts::FRAC_PI_2);
    for phi in [0.1, 0.5, 1.0, 1.4] {
        let want = direct(phi) - e90;
        assert!((g.eval(phi).0 - want).abs() < 1e-11, "{phi}");
        let h = 1e-6;
        let fd = (g.eval(phi + h).0 - g.eval(phi - h).0) / (2.0 * h);
        assert!((g.eval(phi).1 - fd).abs() < 1e-7);
    }
}

fn example(name: &str) -> engine::JobSpec {
    let path = format!("{}/../../examples/{name}", env!("CARGO_MANIFEST_DIR"));
    parse_job(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn energy_balance_holds_over_the_paper_deployments() {
    for name in [
        "paper-18-bay.json",
        "paper-18-bay-gravity.json",
        "paper-18-bay-180s.json",
    ] {
        for kinetic in ["rigid_rod", "lumped_mass"] {
            let mut job = example(name);
            job.kinetic_model = serde_json::from_value(serde_json::json!(kinetic)).unwrap();
            let out = engine::run(&job, &RunContext::silent()).unwrap();
            let s = &out.series;
            let col = |n| s.f64(n).unwrap();
            let last = col("t").len() - 1;
            let d = |n| col(n)[last] - col(n)[0];
            let lhs = col("drive_work")[last];
            let rhs = d("kinetic_energy")
                + d("elastic_energy")
                + d("gravity_energy")
                + col("dissipated_energy")[last];
            let scale = lhs.abs().max(rhs.abs());
            assert!(
                ((lhs - rhs) / scale).abs() < 1e-6,
                "{name} {kinetic}: {lhs} vs {rhs}"
            );
            // And at every sample, not only at the end.
            for i in (0..=last).step_by(50) {
                let rhs_i = col("kinetic_energy")[i] - col("kinetic_energy")[0]
                    + col("elastic_energy")[i]
                    - col("elastic_energy")[0]
                    + col("gravity_energy")[i]
                    - col("gravity_energy")[0]
                    + col("dissipated_energy")[i];
                assert!(
                    (col("drive_work")[i] - rhs_i).abs() < 1e-6 * scale,
                    "{name} @ {i}"
                );
            }
            assert!(
                out.summary
                    .evaluated()
                    .unwrap()
                    .energy_balance_relative
                    .abs()
                    < 1e-6
            );
        }
    }
}

#[test]
fn energy_balance_holds_with_a_table_motion_and_a_table_energy() {
    let mut job = example("paper-18-bay-gravity.json");
    job.motion = serde_json::from_value(serde_json::json!({"table": {
        "t": [0, 20, 50, 90, 120], "phi_deg": [1, 12, 45, 80, 90], "ends": "rest"}}))
    .unwrap();
    let phi: Vec<f64> = (0..=40).map(|i| 0.01 + 1.57 * i as f64 / 40.0).collect();
    let energy: Vec<f64> = phi
        .iter()
        .map(|p| 30.0 * (p - 1.3f64).max(0.0).powi(3))
        .collect();
    job.elastic =
        serde_json::from_value(serde_json::json!({"table": {"phi": phi, "energy": energy}}))
            .unwrap();
    job.samples = 2001;
    let out = engine::run(&job, &RunContext::silent()).unwrap();
    assert!(
        out.summary
            .evaluated()
            .unwrap()
            .energy_balance_relative
            .abs()
            < 1e-6,
        "{}",
        out.summary.evaluated().unwrap().energy_balance_relative
    );
}

/// A smooth stiffening elastic curve for free-motion tests.
fn smooth_net() -> ElasticCurve {
    let phi: Vec<f64> = (0..=60).map(|i| 0.01 + 1.57 * i as f64 / 60.0).collect();
    let energy = phi
        .iter()
        .map(|p| 4000.0 * (p - 1.2f64).max(0.0).powi(3))
        .collect();
    let slope = phi
        .iter()
        .map(|p| 12000.0 * (p - 1.2f64).max(0.0).powi(2))
        .collect();
    ElasticCurve::Table(HermiteCurve::new(phi, energy, Some(slope)).unwrap())
}

/// Largest drift of T + E over 200 s of free, undamped motion from rest at 0.3 rad.
fn free_motion_drift(elastic: ElasticCurve, tol: &Tolerances) -> (f64, f64) {
    let t = truss(18);
    let d = Dynamics {
        inertia: Inertia::new(&t, Kinetics::RigidRod),
        gravity: Gravity::new(&t, Vector3::new(0.0, -9.8, 0.0)),
        elastic,
        xi: 0.0,
        diagonals: 1.0,
        truss: t,
    };
    let energy = |y: &[f64; 2]| 0.5 * d.inertia.eval(y[0]).0 * y[1] * y[1] + d.potential(y[0]);
    let y0 = [0.3, 0.0];
    let e0 = energy(&y0);
    let mut worst: f64 = 0.0;
    let (stop, _) = actual::integrate_at_force(
        &d,
        0.0,
        0.0,
        y0,
        200.0,
        0.01,
        tol,
        0,
        |_, _, _| {},
        |s| {
            // The integrator's solution at the end of every step.
            worst = worst.max((energy(&s.at(s.t0 + s.h)) - e0).abs());
        },
        &std::sync::atomic::AtomicBool::new(false),
    )
    .unwrap();
    assert_eq!(stop, Stop::End);
    (worst, e0)
}

#[test]
fn free_motion_without_damping_conserves_energy() {
    // Gravity pulls the truss into the net and it oscillates; T + E stays put to the
    // integrator's tolerance, and the drift falls with the tolerance.
    let smooth = ElasticCurve::Polynomial(
        meshdeploy_model::elastic::OnsetPolynomial::new(vec![0.0, 0.0, 0.0, 0.0, 40.0], -10.0)
            .unwrap(),
    );
    // A smooth potential holds T + E to a few rtol; a C1 Hermite table (whose E'' jumps
    // at the knots, where the integrator restarts) to ~100 rtol over the ~50 swings.
    for (name, curve, bound) in [("quartic", smooth, 1e-9), ("table", smooth_net(), 1e-7)] {
        let loose = Tolerances {
            rtol: 1e-8,
            atol: 1e-10,
            ..Tolerances::default()
        };
        let (drift_loose, e0) = free_motion_drift(curve.clone(), &loose);
        let (drift, _) = free_motion_drift(curve, &Tolerances::default());
        eprintln!("{name}: drift {drift_loose:e} at rtol 1e-8, {drift:e} at 1e-10, of {e0}");
        assert!(drift / e0 < bound, "{name}: drift {drift} of {e0}");
        assert!(drift < drift_loose, "{name}");
    }
}

#[test]
fn actual_free_fall_latches_with_the_energy_speed() {
    // Gravity only, no damping, no net, a very slow schedule: the truss falls freely from
    // the start angle and latches with 1/2 M(pi/2) w^2 = E_g(phi_s) - E_g(pi/2).
    let mut job = example("paper-18-bay-gravity.json");
    job.elastic = serde_json::from_value(serde_json::json!({"none": {}})).unwrap();
    job.damping = serde_json::from_value(serde_json::json!({"hinge": 0.0})).unwrap();
    job.actual_motion = true;
    let out = engine::run(&job, &RunContext::silent()).unwrap();
    let am = out.summary.actual_motion.unwrap();
    let model = engine::run::dynamics(&job, ElasticCurve::None).unwrap();
    let phi_s = 1f64.to_radians();
    let drop = model.gravity.eval(phi_s).0 - model.gravity.eval(std::f64::consts::FRAC_PI_2).0;
    let m = model.inertia.eval(std::f64::consts::FRAC_PI_2).0;
    let w = (2.0 * drop / m).sqrt();
    assert!(
        (am.latch_phi_dot - w).abs() < 1e-7 * w,
        "{} vs {w}",
        am.latch_phi_dot
    );
    assert!((am.latch_kinetic_energy - drop).abs() < 1e-7 * drop);
    assert!(am.latch_time < 1000.0 && am.latch_early_by > 9000.0);
    assert_eq!(am.slack_intervals.len(), 1);
    // The slack interval's angles are the truss's: from the start to the latch; the
    // schedule had not got far when the truss latched.
    let slack = &am.slack_intervals[0];
    assert!((slack.phi_start - phi_s).abs() < 1e-12);
    assert!((slack.phi_end - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    let scheduled_end = slack.scheduled_phi_end.unwrap();
    assert!(scheduled_end < 0.2, "{scheduled_end}");
    assert_eq!(slack.scheduled_phi_start, Some(slack.phi_start));
    // The actual series: the truss leads the schedule and the cable carries nothing.
    let lead = out.series.f64("actual_lead").unwrap();
    assert!(lead[10] > 0.0);
    assert!(out.series.f64("actual_driving_force").unwrap()[10] == 0.0);
}

#[test]
fn a_cancelled_run_stops() {
    let job = example("paper-18-bay-gravity.json");
    let cancel = std::sync::atomic::AtomicBool::new(true);
    let ctx = RunContext {
        progress: &|_| {},
        cancel: &cancel,
    };
    assert_eq!(
        engine::run(&job, &ctx).unwrap_err(),
        engine::EngineError::Cancelled
    );
    // The actual-motion phase itself checks the flag too.
    let model = engine::run::dynamics(&job, job.simple_elastic_curve().unwrap().unwrap()).unwrap();
    let motion = job.build_motion().unwrap();
    let r = actual::simulate(
        &model,
        &motion,
        &[0.0, 1.0],
        &Tolerances::default(),
        0.0,
        &cancel,
    );
    assert_eq!(r.unwrap_err(), meshdeploy_model::ode::OdeError::Cancelled);
}

#[test]
fn a_feasible_motion_is_followed_exactly() {
    let mut job = example("paper-18-bay.json");
    job.actual_motion = true;
    let out = engine::run(&job, &RunContext::silent()).unwrap();
    assert!(out.summary.evaluated().unwrap().feasibility.feasible);
    let am = out.summary.actual_motion.unwrap();
    assert_eq!(am.slack_intervals.len(), 0);
    assert_eq!(am.latch_time, 10_000.0);
    let (p, a) = (
        out.series.f64("phi").unwrap(),
        out.series.f64("actual_phi").unwrap(),
    );
    assert!(p.iter().zip(a).all(|(x, y)| x == y));
    let (f, af) = (
        out.series.f64("driving_force").unwrap(),
        out.series.f64("actual_driving_force").unwrap(),
    );
    assert!(f.iter().zip(af).all(|(x, y)| x == y));
}

#[test]
fn the_gravity_deployment_runs_ahead_and_latches_early() {
    let job = example("paper-18-bay-gravity.json");
    let out = engine::run(&job, &RunContext::silent()).unwrap();
    let s = &out.summary;
    assert!(!s.evaluated().unwrap().feasibility.feasible);
    // Negative at first (Sect. 4.3): gravity does the work a brake would have to take.
    let f = out.series.f64("driving_force").unwrap();
    assert!(f[0] < 0.0 && f[f.len() / 2] < 0.0);
    let am = s.actual_motion.as_ref().unwrap();
    assert!(am.latch_time < 10_000.0);
    assert!(am.latch_phi_dot > 0.0);
    assert!(am.max_lead > 1.0);
    // The actual angle never falls behind the schedule and never passes the latch angle.
    let (p, a) = (
        out.series.f64("phi").unwrap(),
        out.series.f64("actual_phi").unwrap(),
    );
    for (x, y) in p.iter().zip(a) {
        assert!(*y >= x - 1e-7 && *y <= std::f64::consts::FRAC_PI_2 + 1e-12);
    }
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

        /// Any truss, any three-stage motion, gravity in any direction: the closed-form
        /// inertia matches finite differences of positions and the energy balance holds.
        #[test]
        fn random_trusses_balance_their_energy(
            half_bays in 2usize..40,
            r1 in 0.2f64..3.0,
            r2 in 0.2f64..3.0,
            masses in proptest::array::uniform6(0.0f64..2.0),
            g in proptest::array::uniform3(-10.0f64..10.0),
            duration in 1.0f64..5000.0,
            start_deg in 0.5f64..30.0,
            end_deg in 60.0f64..90.0,
            ramp in 0.05f64..0.5,
            xi in 0.0f64..100.0,
            diagonals in 1u32..4,
        ) {
            let job = serde_json::json!({
                "truss": {"bays": 2 * half_bays, "batten_length": r1, "longeron_length": r2,
                    "masses": {"batten": masses[0], "longeron": masses[1],
                        "diagonal": masses[2], "hinge_3d": masses[3], "hinge_5d": masses[4],
                        "sleeve": masses[5]}},
                "gravity": g,
                "elastic": {"polynomial": {"coefficients": [0.0, 0.0, 5.0], "onset": 1.0}},
                "damping": {"hinge": xi},
                "motion": {"three_stage": {"duration": duration, "start_deg": start_deg,
                    "end_deg": end_deg, "ramp_fraction": ramp}},
                "drive": {"diagonals": diagonals},
                "samples": 401
            });
            let job = parse_job(&job.to_string()).unwrap();
            let t = Truss::new(job.truss.clone()).unwrap();
            let inertia = Inertia::new(&t, Kinetics::RigidRod);
            for phi in [start_deg.to_radians(), 0.8, end_deg.to_radians()] {
                let (trans, rot) = inertia_by_differences(&t, phi);
                let m = inertia.eval(phi).0;
                prop_assert!((m - trans - rot).abs() <= 1e-6 * m.max(1e-9), "{} vs {}", m, trans + rot);
            }
            let out = engine::run(&job, &RunContext::silent()).unwrap();
            prop_assert!(out.summary.evaluated().unwrap().energy_balance_relative.abs() < 1e-6,
                "residual {}", out.summary.evaluated().unwrap().energy_balance_relative);
        }
    }
}
