//! Planned motions run as jobs: the planner's time-optimal motion exported as a `phase`
//! motion and evaluated by the engine's inverse dynamics like any other motion.

use meshdeploy_engine::output::RunOutput;
use meshdeploy_engine::spec::JobSpec;
use meshdeploy_engine::{PreparedJob, RunContext};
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

/// The damped truss pulled at its cable capacity: the inverse dynamics of the grid's
/// motion (constant acceleration in each cell) stays at the capacity to the grid's
/// accuracy between the nodes, and never needs the cable to push. (The plan's own motion
/// integrates the arc instead: see `a_planned_motion_meets_its_limits_everywhere`.)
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

/// The paper's 18-bay example (Eq. 33 net energy, hinge damping) with `motion` and
/// `samples`.
fn paper_job(motion: serde_json::Value, samples: usize) -> serde_json::Value {
    let path = format!(
        "{}/../../examples/paper-18-bay.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["motion"] = motion;
    v["samples"] = samples.into();
    v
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
    assert_same_series(&out, &again, &["phi", "phi_dot", "driving_force"], 1e-9);
    // And the time table has the grid's times.
    let table = plan.table.as_ref().expect("a time table");
    assert_eq!(table.t.len(), plan.grid);
    assert!((table.t[plan.grid - 1] - duration).abs() < 1e-12 * duration);
}

/// The `columns` of two runs agree to `tolerance` of each column's largest magnitude.
fn assert_same_series(a: &RunOutput, b: &RunOutput, columns: &[&str], tolerance: f64) {
    for name in columns {
        let (x, y) = (a.series.f64(name).unwrap(), b.series.f64(name).unwrap());
        let scale = x.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let diff = x
            .iter()
            .zip(y)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        assert!(diff <= tolerance * scale, "{name}: {diff} of {scale}");
    }
}

/// The least and greatest driving force of a run's series [N].
fn force_range(out: &RunOutput) -> (f64, f64) {
    let force = out.series.f64("driving_force").unwrap();
    force
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), f| {
            (lo.min(*f), hi.max(*f))
        })
}

/// A planned motion meets its force limits at every sample, not only at the grid's nodes
/// (to 1e-6 of `max_force`; the arcs along the limits are integrated), on the paper's
/// Eq. 33 case with a 500 N cable, fastest and closest to a too-fast reference, sampled
/// evenly in time and adaptively; and its actual motion is the plan: the cable, held at
/// zero force while braking, never goes slack, and the truss latches when and as fast as
/// planned.
#[test]
fn a_planned_motion_meets_its_limits_everywhere() {
    let max_force = 500.0;
    let min_time = serde_json::json!({"plan": {"limits": {
        "max_force": max_force, "latch_speed_deg": 0.05}}});
    let closest = serde_json::json!({"plan": {"objective": "closest",
        "reference": {"three_stage": {"duration": 80.0}},
        "limits": {"max_force": max_force, "latch_speed_deg": 0.05}}});
    for (motion, sampling) in [
        (&min_time, "time"),
        (&min_time, "adaptive"),
        (&closest, "time"),
    ] {
        let mut job = paper_job(motion.clone(), 20_001);
        job["sampling"] = sampling.into();
        job["actual_motion"] = true.into();
        let out = run_json(&job.to_string());
        let plan = out.summary.plan.as_ref().unwrap();
        assert_eq!(plan.exact_arcs, Some(true));
        let (lo, hi) = force_range(&out);
        assert!(
            lo >= -1e-9 * max_force && hi <= max_force * (1.0 + 1e-6),
            "{sampling}: the force spans {lo} .. {hi} N"
        );
        assert!(
            hi >= max_force * (1.0 - 1e-12),
            "the cable capacity is used: {hi} N"
        );
        let e = out.summary.evaluated().unwrap();
        assert!(e.feasibility.feasible, "{:?}", e.feasibility);
        let actual = out.summary.actual_motion.as_ref().unwrap();
        let duration = plan.duration.unwrap();
        assert!(actual.slack_intervals.is_empty() && actual.snaps.is_empty());
        assert!(actual.latch_early_by.abs() <= 1e-9 * duration);
        let latch = plan.latch_speed_deg.unwrap();
        assert!(latch <= 0.05 * (1.0 + 1e-9), "latches at {latch} deg/s");
        assert!(
            (actual.latch_phi_dot.to_degrees() - latch).abs() <= 1e-9 * latch,
            "{} against {latch} deg/s",
            actual.latch_phi_dot.to_degrees()
        );
    }
}

/// Every limit holds at every sample when several take turns: a speed limit (the plan
/// leaves it where holding the speed needs more than the cable's capacity, rides the
/// capacity through the net's stiff stretch and returns to it), an acceleration limit
/// (into and out of the force limit), a least force above zero, and a margin; the
/// constant-acceleration cells along a reel-in speed limit exceed it by the grid's
/// curvature only (1e-6). Each plan's actual motion is the plan.
#[test]
fn every_limit_holds_at_every_sample() {
    let cases = [
        (r#"{"max_speed_deg": 2.0}"#, "max_speed_deg"),
        (r#"{"max_accel_deg": 0.05}"#, "max_accel_deg"),
        (r#"{"max_cable_speed": 0.01}"#, "max_cable_speed"),
        (r#"{"min_force": 20.0}"#, "min_force"),
        (r#"{"margin": 0.1}"#, "margin"),
    ];
    for (extra, name) in cases {
        let mut limits: serde_json::Value =
            serde_json::json!({"max_force": 500.0, "latch_speed_deg": 0.05});
        let extra: serde_json::Value = serde_json::from_str(extra).unwrap();
        for (k, v) in extra.as_object().unwrap() {
            limits[k] = v.clone();
        }
        let mut job = paper_job(serde_json::json!({"plan": {"limits": limits}}), 20_001);
        job["actual_motion"] = true.into();
        let out = run_json(&job.to_string());
        let plan = out.summary.plan.as_ref().unwrap();
        assert!(
            plan.feasible && plan.exact_arcs == Some(true),
            "{name}: {plan:?}"
        );
        // The force range, tightened by the margin where there is one.
        let margin = extra.get("margin").and_then(|m| m.as_f64()).unwrap_or(0.0);
        let min_force = extra
            .get("min_force")
            .and_then(|m| m.as_f64())
            .unwrap_or(0.0);
        let span = 500.0 - min_force;
        let (lo_limit, hi_limit) = (min_force + margin * span, 500.0 - margin * span);
        let (lo, hi) = force_range(&out);
        assert!(
            lo >= lo_limit - 1e-9 * 500.0 && hi <= hi_limit + 1e-6 * 500.0,
            "{name}: the force spans {lo} .. {hi} N within [{lo_limit}, {hi_limit}]"
        );
        let top = |column: &str| {
            out.series
                .f64(column)
                .unwrap()
                .iter()
                .fold(0.0, |m: f64, v| m.max(v.abs()))
        };
        match name {
            "max_speed_deg" => assert!(top("phi_dot").to_degrees() <= 2.0 * (1.0 + 1e-9)),
            "max_accel_deg" => assert!(top("phi_ddot").to_degrees() <= 0.05 * (1.0 + 1e-9)),
            "max_cable_speed" => assert!(top("cable_speed") <= 0.01 * (1.0 + 1e-6)),
            _ => {}
        }
        let actual = out.summary.actual_motion.as_ref().unwrap();
        assert!(actual.slack_intervals.is_empty(), "{name}: {actual:?}");
        assert!(actual.latch_early_by.abs() <= 1e-9 * plan.duration.unwrap());
    }
}

/// A plan's exported motion, its arcs held at their forces (`force_n`), pasted into a job
/// gives the plan's series; a table whose held cell does not end at its own speed is
/// refused with the field named.
#[test]
fn an_exported_plan_with_held_cells_reproduces_its_series() {
    let plan = run_json(
        &paper_job(
            serde_json::json!({"plan": {"limits": {
                "max_force": 500.0, "latch_speed_deg": 0.05}}}),
            4001,
        )
        .to_string(),
    );
    let summary = plan.summary.plan.as_ref().unwrap();
    let motion = serde_json::to_value(summary.motion.as_ref().unwrap()).unwrap();
    let forces = motion["phase"]["force_n"].as_array().expect("held cells");
    assert_eq!(forces, &[serde_json::json!(500.0), serde_json::json!(0.0)]);
    let again = run_json(&paper_job(motion.clone(), 4001).to_string());
    // The table's angles and speeds pass through degrees (a change in their last digit),
    // which the braking arc's boundary layer at the latch amplifies a little.
    let columns = ["t", "phi", "phi_dot", "driving_force", "kinetic_energy"];
    assert_same_series(&plan, &again, &columns, 1e-8);
    let mut wrong = motion.clone();
    wrong["phase"]["speed_deg"][1] = 4.0.into();
    let err = PreparedJob::from_json(&paper_job(wrong, 101).to_string())
        .expect("a well-formed table")
        .run(&RunContext::silent())
        .unwrap_err();
    let meshdeploy_engine::EngineError::Invalid(err) = err else {
        panic!("refused as invalid: {err:?}");
    };
    assert_eq!(err.path, "motion.phase.speed_deg[1]", "{}", err.message);
    let mut short = motion;
    short["phase"]["force_n"] = serde_json::json!([500.0]);
    let err = PreparedJob::from_json(&paper_job(short, 101).to_string()).unwrap_err();
    assert_eq!(err.path, "motion.phase.force_n", "{}", err.message);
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

/// Optimality: on the paper's 18-bay case (Eq. 33 net energy, hinge damping) with a 500 N
/// cable latching at 0.05 deg/s at most, no three-stage motion within the limits is
/// faster than the plan. For each ramp fraction, the shortest three-stage duration whose
/// force stays in [0, 500] N at every sample is found by bisection; the plan is faster
/// than every one of them (to the grid's accuracy, 1e-3 of the duration; the best
/// three-stage motion, with ramps of half the duration, takes about 204 s, the plan 71 s).
#[test]
fn no_three_stage_motion_within_the_limits_beats_the_plan() {
    let with_motion = |motion: serde_json::Value| run_json(&paper_job(motion, 2001).to_string());
    let plan = with_motion(serde_json::json!({"plan": {"limits": {
        "max_force": 500.0, "latch_speed_deg": 0.05}}}));
    let fastest = plan
        .summary
        .plan
        .as_ref()
        .unwrap()
        .duration
        .expect("feasible");
    let within = |out: &RunOutput| {
        let e = out.summary.evaluated().unwrap();
        e.min_driving_force.value >= 0.0 && e.peak_driving_force.value <= 500.0
    };
    for ramp in [0.02, 0.1, 0.2, 0.35, 0.5] {
        let run = |duration: f64| {
            with_motion(serde_json::json!({"three_stage": {
                "duration": duration, "ramp_fraction": ramp}}))
        };
        let (mut lo, mut hi): (f64, f64) = (1.0, 10_000.0);
        assert!(
            within(&run(hi)),
            "ramp {ramp}: the slow motion is within the limits"
        );
        for _ in 0..30 {
            let mid = (lo * hi).sqrt();
            if within(&run(mid)) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        assert!(
            hi >= fastest * (1.0 - 1e-3),
            "ramp {ramp}: {hi} s beats the plan's {fastest} s"
        );
    }
}

/// The plan is pointwise the fastest motion within the limits: its grid motion (the
/// corridor's upper speeds, a `phase` motion at constant acceleration) raised by 1 % at any
/// one grid angle makes the force leave that motion's own range around the angle (its two
/// cells) by more than 1 N. (Between grid nodes, where the grid imposes no limit, cells at
/// constant acceleration stray from [0, 500] N by a few newtons where the net's energy
/// curves fast: the plan's own motion integrates those arcs instead.)
#[test]
fn a_plan_sped_up_anywhere_leaves_its_limits() {
    let with_motion = |motion: serde_json::Value| run_json(&paper_job(motion, 40_001).to_string());
    // The least and greatest force of a run between two angles [deg].
    let range = |out: &RunOutput, from: f64, to: f64| {
        let phi = out.series.f64("phi").unwrap();
        let force = out.series.f64("driving_force").unwrap();
        phi.iter()
            .zip(force)
            .filter(|(p, _)| (from..=to).contains(&p.to_degrees()))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, f)| {
                (lo.min(*f), hi.max(*f))
            })
    };
    let plan = with_motion(serde_json::json!({"plan": {"limits": {
        "max_force": 500.0, "latch_speed_deg": 0.05}, "grid": 501}}));
    let corridor = plan.summary.plan.clone().unwrap().corridor;
    let phi_deg = corridor.phi_deg;
    let speed_deg: Vec<f64> = corridor.speed_max_deg.iter().map(|v| v.unwrap()).collect();
    let grid_motion = with_motion(serde_json::json!({"phase": {
        "phi_deg": phi_deg, "speed_deg": speed_deg}}));
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    for _ in 0..12 {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        let k = 1 + (seed >> 33) as usize % (speed_deg.len() - 2);
        let mut faster = speed_deg.clone();
        faster[k] *= 1.01;
        let out = with_motion(serde_json::json!({"phase": {
            "phi_deg": phi_deg, "speed_deg": faster}}));
        let (from, to) = (phi_deg[k - 1], phi_deg[k + 1]);
        let (base_lo, base_hi) = range(&grid_motion, from, to);
        let (lo, hi) = range(&out, from, to);
        assert!(
            lo < base_lo - 1.0 || hi > base_hi + 1.0,
            "node {k} at {} deg sped up stays within the grid motion's range: {lo} .. {hi} N \
             against {base_lo} .. {base_hi} N",
            phi_deg[k]
        );
    }
}

/// Samples by angle are even in angle; adaptive samples gather where the planned motion
/// changes fast (the braking at the latch), where even time samples are few; the default
/// stays out of the job's canonical form.
#[test]
fn angle_and_adaptive_sampling_place_the_samples_where_asked() {
    let with = |sampling: Option<&str>| {
        let plan = serde_json::json!({"plan": {"limits": {
            "max_force": 500.0, "latch_speed_deg": 0.05}}});
        let mut v = paper_job(plan, 2001);
        if let Some(s) = sampling {
            v["sampling"] = s.into();
        }
        v.to_string()
    };
    let last_degree = |out: &RunOutput| {
        let phi = out.series.f64("phi").unwrap();
        phi.iter().filter(|p| p.to_degrees() > 89.0).count()
    };
    let by_time = run_json(&with(None));
    let by_angle = run_json(&with(Some("angle")));
    let adaptive = run_json(&with(Some("adaptive")));
    let phi = by_angle.series.f64("phi").unwrap();
    let step = (phi[phi.len() - 1] - phi[0]) / (phi.len() - 1) as f64;
    for w in phi.windows(2) {
        assert!(
            ((w[1] - w[0]) - step).abs() < 1e-9 * step,
            "{} vs {step}",
            w[1] - w[0]
        );
    }
    for out in [&by_time, &by_angle, &adaptive] {
        let t = out.series.f64("t").unwrap();
        assert!(t.windows(2).all(|w| w[1] > w[0]));
        let e = out.summary.evaluated().unwrap();
        assert!(
            e.energy_balance_relative.abs() < 1e-6,
            "{}",
            e.energy_balance_relative
        );
    }
    let (few, many) = (last_degree(&by_time), last_degree(&adaptive));
    assert!(
        many >= 5 * few.max(1),
        "samples in the last degree: {few} by time, {many} adaptive"
    );
    assert!(last_degree(&by_angle) >= 20);
    let spec = JobSpec::from_json(&with(None)).unwrap();
    assert!(
        serde_json::to_value(spec.normalized())
            .unwrap()
            .get("sampling")
            .is_none()
    );
}

/// `closest` on the paper's 18-bay case: a reference that is feasible (the paper's Eq. 32
/// motion over 10,000 s) is followed to a small fraction of its speed; a 180 s reference
/// whose end needs the cable to push is followed as closely as a cable allows, never
/// longer, and nearer than the time-optimal motion.
#[test]
fn a_closest_plan_follows_its_reference_within_the_limits() {
    let with_motion = |motion: serde_json::Value| run_json(&paper_job(motion, 2001).to_string());
    let limits = serde_json::json!({"max_force": 500.0, "latch_speed_deg": 0.05});
    for (duration, tolerance) in [(10_000.0, 0.01), (180.0, f64::INFINITY)] {
        let reference = serde_json::json!({"three_stage": {"duration": duration}});
        let cruise = 89.0 / (0.8 * duration);
        let out = with_motion(serde_json::json!({"plan": {"objective": "closest",
            "reference": reference, "limits": limits}}));
        let plan = out.summary.plan.as_ref().unwrap();
        assert!(plan.feasible, "{plan:?}");
        let d = plan.reference_distance_deg.unwrap();
        eprintln!(
            "{duration} s: distance {d} deg/s, cruise {cruise}, plan {:?} s",
            plan.duration
        );
        assert!(
            d < tolerance * cruise,
            "{duration} s: distance {d} deg/s, cruise {cruise}"
        );
        assert!(plan.duration.unwrap() <= duration * (1.0 + 1e-12));
        assert_eq!(plan.reference_duration, Some(duration));
        let fastest = with_motion(serde_json::json!({"plan": {"limits": limits}}));
        let fastest = fastest.summary.plan.unwrap();
        assert!(fastest.duration.unwrap() <= plan.duration.unwrap());
    }
    // Bad fields name their path.
    let path = |plan: serde_json::Value| {
        let job = paper_job(serde_json::json!({ "plan": plan }), 2001);
        PreparedJob::from_json(&job.to_string()).unwrap_err().path
    };
    let three = serde_json::json!({"three_stage": {"duration": 100}});
    assert_eq!(
        path(serde_json::json!({"objective": "closest", "limits": limits})),
        "motion.plan.reference"
    );
    assert_eq!(
        path(serde_json::json!({"reference": three, "limits": limits})),
        "motion.plan.reference"
    );
    assert_eq!(
        path(serde_json::json!({"keep_duration": false, "limits": limits})),
        "motion.plan.keep_duration"
    );
    assert_eq!(
        path(serde_json::json!({"objective": "closest", "limits": limits,
            "reference": {"three_stage": {"duration": 100, "end_deg": 60}}})),
        "motion.plan.reference"
    );
    assert_eq!(
        path(serde_json::json!({"objective": "closest", "limits": limits,
            "reference": {"three_stage": {"duration": -1}}})),
        "motion.plan.reference.three_stage.duration"
    );
}

/// The RMS difference of a run's speed from the reference run's over the angle [deg/s]
/// (both as series; the reference's speed interpolated linearly in angle, trapezoidal
/// over the run's samples).
fn distance_over_angle(run: &RunOutput, reference: &RunOutput) -> f64 {
    let (rp, rv) = (
        reference.series.f64("phi").unwrap(),
        reference.series.f64("phi_dot").unwrap(),
    );
    let speed_ref = |phi: f64| {
        let k = rp.partition_point(|&p| p <= phi).clamp(1, rp.len() - 1) - 1;
        let f = ((phi - rp[k]) / (rp[k + 1] - rp[k])).clamp(0.0, 1.0);
        rv[k] + f * (rv[k + 1] - rv[k])
    };
    let (p, v) = (
        run.series.f64("phi").unwrap(),
        run.series.f64("phi_dot").unwrap(),
    );
    let d: Vec<f64> = p
        .iter()
        .zip(v)
        .map(|(&p, &v)| (v - speed_ref(p)).powi(2))
        .collect();
    let sum: f64 = (1..p.len())
        .map(|i| 0.5 * (p[i] - p[i - 1]) * (d[i] + d[i - 1]))
        .sum();
    (sum / (p[p.len() - 1] - p[0])).sqrt().to_degrees()
}

/// Optimality against random motions: spline tables through perturbed three-stage motions
/// (random durations, ramps and knot angles, at rest at both ends) that stay within the
/// limits at every sample are none faster than the `min_time` plan, and none closer to the
/// paper's 180 s motion (which the limits do not allow) than the `closest` plan, to the
/// levels' resolution (1 % of the plan's distance).
#[test]
fn no_random_motion_within_the_limits_beats_the_plans() {
    let samples = 4001;
    let with_motion = |motion: serde_json::Value| run_json(&paper_job(motion, samples).to_string());
    let limits = serde_json::json!({"max_force": 500.0, "latch_speed_deg": 0.05});
    let reference_motion = serde_json::json!({"three_stage": {"duration": 180.0}});
    let reference = with_motion(reference_motion.clone());
    let fastest = with_motion(serde_json::json!({"plan": {"limits": limits}}));
    let fastest = fastest.summary.plan.unwrap().duration.unwrap();
    let closest = with_motion(serde_json::json!({"plan": {"objective": "closest",
        "reference": reference_motion, "keep_duration": false, "limits": limits}}));
    let best = distance_over_angle(&closest, &reference);
    let mut seed: u64 = 0x2545_f491_4f6c_dd1d;
    let mut uniform = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut within = 0;
    for _ in 0..80 {
        let duration = 150.0 * (20.0f64).powf(uniform());
        let ramp = 0.1 + 0.4 * uniform();
        let base = meshdeploy_model::motion::ThreeStage::new(duration, 1.0, 90.0, ramp).unwrap();
        let knots = 12;
        let t: Vec<f64> = (0..=knots)
            .map(|k| duration * k as f64 / knots as f64)
            .collect();
        let mut phi: Vec<f64> = t.iter().map(|&t| base.eval(t).phi.to_degrees()).collect();
        for k in 1..knots {
            // Up to a twentieth of the way to either neighbour.
            let (lo, hi) = (phi[k - 1], phi[k + 1]);
            let shift = (uniform() - 0.5) * 0.1;
            phi[k] += shift
                * if shift < 0.0 {
                    phi[k] - lo
                } else {
                    hi - phi[k]
                };
        }
        let Ok(job) = PreparedJob::from_json(
            &paper_job(
                serde_json::json!({"table": {"t": t, "phi_deg": phi, "ends": "rest"}}),
                samples,
            )
            .to_string(),
        ) else {
            continue;
        };
        let out = job.run(&RunContext::silent()).expect("it runs");
        let e = out.summary.evaluated().unwrap();
        if e.min_driving_force.value < 0.0 || e.peak_driving_force.value > 500.0 {
            continue;
        }
        within += 1;
        assert!(
            duration >= fastest,
            "{duration} s beats the plan's {fastest} s"
        );
        let d = distance_over_angle(&out, &reference);
        assert!(
            d >= best * (1.0 - 1e-2),
            "a {duration} s table is {d} deg/s from the reference, the plan {best}"
        );
    }
    assert!(
        within >= 8,
        "only {within} random motions stay within the limits"
    );
}
