//! Planned motions run as jobs: the planner's time-optimal motion exported as a `phase`
//! motion and evaluated by the engine's inverse dynamics like any other motion.

use meshdeploy_engine::output::RunOutput;
use meshdeploy_engine::{PreparedJob, RunContext, spec::JobSpec};
use meshdeploy_model::plan::{Grid, Limits, plan_min_time};

const TRUSS: &str = r#"{"bays": 18, "batten_length": 1.6, "longeron_length": 0.8335,
    "masses": {"batten": 0.168, "longeron": 0.0875, "diagonal": 0.24, "hinge_3d": 0.36,
               "hinge_5d": 0.48, "sleeve": 0.1}}"#;

/// A job with the paper's 18-bay truss, `damping` [N m/(deg/s)] per hinge and `motion`.
fn job(damping: f64, motion: &str, samples: usize) -> JobSpec {
    JobSpec::from_json(&format!(
        r#"{{"truss": {TRUSS}, "damping": {{"hinge": {damping}, "unit": "N*m/(deg/s)"}},
            "motion": {motion}, "samples": {samples}}}"#
    ))
    .expect("a job")
}

/// Plans the min-time motion for `limits` on the job's dynamics and runs it as a
/// `phase` motion.
fn plan_and_run(damping: f64, limits: &Limits, cells: usize) -> (f64, RunOutput) {
    let probe = job(damping, r#"{"three_stage": {"duration": 100}}"#, 2);
    let dynamics =
        meshdeploy_engine::run::dynamics(&probe, meshdeploy_model::elastic::ElasticCurve::None)
            .expect("the paper's truss");
    let grid = Grid {
        phi_start: 1f64.to_radians(),
        phi_end: 90f64.to_radians(),
        cells,
    };
    let motion = plan_min_time(&dynamics, limits, &grid)
        .expect("valid limits")
        .outcome
        .expect("feasible");
    let phase = serde_json::json!({"phase": {
        "phi_deg": motion.phi.iter().map(|p| p.to_degrees()).collect::<Vec<_>>(),
        "speed_deg": motion.speed.iter().map(|v| v.to_degrees()).collect::<Vec<_>>(),
    }});
    let spec = job(damping, &phase.to_string(), 20_001);
    let out = PreparedJob::new(spec)
        .expect("the phase motion is a valid job")
        .run(&RunContext::silent())
        .expect("it runs");
    (motion.duration(), out)
}

/// Bang-bang under an acceleration limit: the job's motion takes the planned time, keeps
/// |phiddot| <= a, balances its energy and latches at rest at 90 deg.
#[test]
fn a_planned_bang_bang_motion_runs_as_a_phase_job() {
    let a = 2e-3;
    let limits = Limits {
        max_force: 1e9,
        min_force: -1e9,
        latch_speed: Some(0.0),
        max_speed: None,
        max_accel: Some(a),
        max_cable_speed: None,
    };
    let (duration, out) = plan_and_run(0.0, &limits, 2001);
    let t = out.series.f64("t").unwrap();
    let phi = out.series.f64("phi").unwrap();
    let acc = out.series.f64("phi_ddot").unwrap();
    let speed = out.series.f64("phi_dot").unwrap();
    assert!((t[t.len() - 1] - duration).abs() < 1e-9 * duration);
    assert!((phi[phi.len() - 1] - 90f64.to_radians()).abs() < 1e-12);
    assert!(speed[speed.len() - 1].abs() < 1e-12);
    assert!(acc.iter().all(|u| u.abs() <= a * (1.0 + 1e-9)));
    let exact = 2.0 * ((89f64).to_radians() / a).sqrt();
    assert!((duration - exact).abs() < 1e-5 * exact);
    let peak = out.summary.evaluated().unwrap().peak_kinetic_energy.value;
    assert!(
        out.summary
            .evaluated()
            .unwrap()
            .energy_balance_residual
            .abs()
            < 1e-8 * peak
    );
}

/// The damped truss pulled at its cable capacity: the inverse dynamics of the planned
/// motion stays at the capacity to the grid's accuracy between the nodes, and never
/// needs the cable to push.
#[test]
fn a_planned_full_force_motion_holds_its_force_between_nodes() {
    let max_force = 2.0;
    let limits = Limits {
        max_force,
        min_force: 0.0,
        latch_speed: None,
        max_speed: None,
        max_accel: None,
        max_cable_speed: None,
    };
    let mut excess = Vec::new();
    for cells in [1000, 4000] {
        let (_, out) = plan_and_run(1.0, &limits, cells);
        let force = out.series.f64("driving_force").unwrap();
        // The first samples see the start from rest, where the damping term is resolved
        // by the first cell only.
        let tail = &force[force.len() / 100..];
        let worst = tail
            .iter()
            .map(|f| (f - max_force).abs())
            .fold(0.0, f64::max);
        excess.push(worst / max_force);
        assert!(out.summary.evaluated().unwrap().feasibility.feasible);
    }
    assert!(excess[1] < 1e-2, "{excess:?}");
    assert!(excess[1] < 0.5 * excess[0], "{excess:?}");
}

fn run_json(json: &str) -> RunOutput {
    PreparedJob::from_json(json)
        .expect("a valid job")
        .run(&RunContext::silent())
        .expect("it runs")
}

fn plan_job(limits: &str, extra: &str) -> String {
    format!(
        r#"{{"truss": {TRUSS}, "motion": {{"plan": {{"limits": {limits}{extra}}}}},
            "samples": 4001}}"#
    )
}

/// A `plan` job: the bang-bang motion of an acceleration limit, evaluated like any other
/// motion, and its exported `phase` motion reproduces the same series as a job of its own.
#[test]
fn a_plan_job_plans_evaluates_and_exports_its_motion() {
    let a_deg: f64 = 0.1;
    let out = run_json(&plan_job(
        &format!(
            r#"{{"max_force": 1e9, "min_force": -1e9, "latch_speed_deg": 0,
                "max_accel_deg": {a_deg}}}"#
        ),
        r#", "grid": 1001"#,
    ));
    let plan = out.summary.plan.as_ref().expect("a plan summary");
    assert!(plan.feasible, "{plan:?}");
    let exact = 2.0 * (89.0 / a_deg).sqrt();
    let duration = plan.duration.expect("a duration");
    assert!(
        (duration - exact).abs() < 1e-4 * exact,
        "{duration} vs {exact}"
    );
    let limits: Vec<&str> = plan.arcs.iter().map(|a| a.limit.as_str()).collect();
    assert_eq!(limits.first(), Some(&"max_accel_deg"));
    assert_eq!(limits.last(), Some(&"max_decel"));
    assert_eq!(plan.switching_deg.len(), limits.len() - 1);
    assert!(
        (plan.switching_deg[0] - 45.5).abs() < 0.1,
        "{:?}",
        plan.switching_deg
    );
    assert_eq!(plan.corridor.phi_deg.len(), plan.grid);
    assert_eq!(plan.corridor.phi_deg[plan.grid - 1], 90.0);
    // The series follows the plan: its duration, |phiddot| <= a, at rest at the latch.
    let t = out.series.f64("t").unwrap();
    assert!((t[t.len() - 1] - duration).abs() < 1e-9 * duration);
    let acc = out.series.f64("phi_ddot").unwrap();
    assert!(
        acc.iter()
            .all(|u| u.abs() <= a_deg.to_radians() * (1.0 + 1e-9))
    );
    // The exported motion, pasted into a job, gives the same series.
    let motion = serde_json::to_string(plan.motion.as_ref().expect("a motion")).unwrap();
    let again = run_json(&format!(
        r#"{{"truss": {TRUSS}, "motion": {motion}, "samples": 4001}}"#
    ));
    for name in ["phi", "phi_dot", "driving_force"] {
        let (a, b) = (
            out.series.f64(name).unwrap(),
            again.series.f64(name).unwrap(),
        );
        let scale = a.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let diff = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(diff <= 1e-9 * scale, "{name}: {diff} of {scale}");
    }
    // And the time table has the grid's times.
    let table = plan.table.as_ref().expect("a time table");
    assert_eq!(table.t.len(), plan.grid);
    assert!((table.t[plan.grid - 1] - duration).abs() < 1e-12 * duration);
}

/// Infeasible limits are an answer: the job succeeds with the verdict, the reason, the
/// corridor and the least latch speed, and no motion (an empty series, no evaluation).
#[test]
fn an_infeasible_plan_is_an_answer_with_an_empty_series() {
    let out = run_json(&plan_job(
        r#"{"max_force": 1e9, "latch_speed_deg": 0, "max_accel_deg": 0.1}"#,
        "",
    ));
    let plan = out.summary.plan.as_ref().expect("a plan summary");
    assert!(!plan.feasible);
    let reason = plan.reason.as_deref().expect("a reason");
    assert!(reason.contains("with force >= 0 N"), "{reason}");
    assert!(plan.least_latch_speed_deg.expect("the latch is reached") < 1e-9);
    assert!(plan.motion.is_none() && plan.table.is_none() && plan.duration.is_none());
    assert_eq!(out.summary.samples, 0);
    assert!(out.summary.evaluated().is_none());
    assert_eq!(out.series.len(), 0);
    assert!(out.series.f64("driving_force").is_some());
    let json = serde_json::to_value(&out.summary).unwrap();
    assert!(json.get("peak_driving_force").is_none());
    assert_eq!(json["plan"]["feasible"], false);
}

#[test]
fn bad_plan_fields_name_their_path() {
    let path = |json: String| PreparedJob::from_json(&json).unwrap_err().path;
    assert_eq!(
        path(plan_job(r#"{"max_force": 10, "min_force": 20}"#, "")),
        "motion.plan.limits.min_force"
    );
    assert_eq!(
        path(plan_job(r#"{"max_force": 10, "max_speed_deg": 0}"#, "")),
        "motion.plan.limits.max_speed_deg"
    );
    assert_eq!(
        path(plan_job(r#"{"max_force": 10, "margin": 0.5}"#, "")),
        "motion.plan.limits.margin"
    );
    assert_eq!(
        path(plan_job(r#"{"max_force": 10}"#, r#", "grid": 2"#)),
        "motion.plan.grid"
    );
    assert_eq!(
        path(plan_job(r#"{"max_force": 10}"#, r#", "end_deg": 95"#)),
        "motion.plan.end_deg"
    );
    assert_eq!(
        path(plan_job(r#"{"min_force": 1}"#, "")),
        "motion.plan.limits"
    );
}

/// The motor's view: the cable reeled in is `k (L_d(phi_0) - L_d(phi))`, its rate is the
/// `cable_speed` column (trapezoidal integral against the payout), and a plan under a
/// reel-in speed limit meets it along the whole series.
#[test]
fn cable_payout_and_speed_follow_the_diagonal_and_meet_their_limit() {
    let limit = 2e-4;
    let out = run_json(&format!(
        r#"{{"truss": {TRUSS}, "damping": {{"hinge": 1.0, "unit": "N*m/(deg/s)"}},
            "drive": {{"diagonals": 2}},
            "motion": {{"plan": {{"limits": {{"max_force": 20, "max_cable_speed": {limit},
                "latch_speed_deg": 0.01}}}}}}, "samples": 20001}}"#
    ));
    let plan = out.summary.plan.as_ref().expect("a plan");
    assert!(plan.feasible, "{plan:?}");
    assert!(
        plan.arcs.iter().any(|a| a.limit == "max_cable_speed"),
        "{:?}",
        plan.arcs
    );
    let t = out.series.f64("t").unwrap();
    let payout = out.series.f64("cable_payout").unwrap();
    let speed = out.series.f64("cable_speed").unwrap();
    let truss =
        meshdeploy_model::truss::Truss::new(serde_json::from_str(TRUSS).expect("truss parameters"))
            .expect("the paper's truss");
    let reeled = 2.0
        * (truss.diagonal_length(1f64.to_radians()) - truss.diagonal_length(90f64.to_radians()));
    assert!((payout[payout.len() - 1] - reeled).abs() < 1e-12 * reeled);
    let mut integral = 0.0;
    for i in 1..t.len() {
        integral += 0.5 * (speed[i] + speed[i - 1]) * (t[i] - t[i - 1]);
    }
    assert!(
        (integral - reeled).abs() < 1e-4 * reeled,
        "{integral} vs {reeled}"
    );
    let worst = speed.iter().copied().fold(0.0, f64::max);
    assert!(worst <= limit * (1.0 + 1e-4), "{worst} > {limit}");
    assert!(
        worst >= limit * (1.0 - 1e-6),
        "the limit is reached: {worst}"
    );
}
