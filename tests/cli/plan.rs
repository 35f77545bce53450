//! The `meshdeploy plan` command: the report, the motion file (which runs as a job of its
//! own), the phase-plane plot, exit status 4 without a motion and 2 for bad plan fields.

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshdeploy"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("meshdeploy-cli-plan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The paper's 18-bay truss with `motion` and the given extra top-level fields.
fn job(name: &str, motion: serde_json::Value) -> std::path::PathBuf {
    let path = format!("{}/examples/paper-18-bay.json", env!("CARGO_MANIFEST_DIR"));
    let mut j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    j["motion"] = motion;
    j["elastic"] = serde_json::json!({"none": {}});
    let file = tmp(&format!("{name}.json"));
    std::fs::write(&file, j.to_string()).unwrap();
    file
}

#[test]
fn plan_writes_a_motion_that_runs_and_a_readable_plot() {
    let file = job(
        "bang",
        serde_json::json!({"plan": {"limits": {"max_force": 1e9, "min_force": -1e9,
            "latch_speed_deg": 0, "max_accel_deg": 0.1}, "grid": 501}}),
    );
    let (motion, plot) = (tmp("bang.motion.json"), tmp("bang.svg"));
    let o = bin()
        .args(["plan", "-q"])
        .arg(&file)
        .arg("--out")
        .arg(&motion)
        .arg("--plot")
        .arg(&plot)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{stdout} {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("plan: feasible"), "{stdout}");
    assert!(
        stdout.contains("max_accel_deg") && stdout.contains("max_decel"),
        "{stdout}"
    );
    // The duration printed is the bang-bang time 2 sqrt(89 / 0.1) = 59.665 s.
    let duration: f64 = stdout
        .split("duration: ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .expect("a duration in the report");
    assert!(
        (duration - 2.0 * (89.0f64 / 0.1).sqrt()).abs() < 1e-3,
        "{duration}"
    );
    // The motion file is a job's motion: run with it, the job takes the planned time.
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&motion).unwrap()).unwrap();
    let again = job("again", written["motion"].clone());
    let o = bin().args(["run", "-q"]).arg(&again).output().unwrap();
    assert_eq!(o.status.code(), Some(0));
    let out: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let t = out["series"]["t"].as_array().unwrap();
    let end = t[t.len() - 1].as_f64().unwrap();
    assert!(
        (end - duration).abs() < 1e-5 * duration,
        "{end} vs {duration}"
    );
    // The plot: an SVG drawn at 4x and shown at its size, with labelled axes.
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains(r#"width="1000" height="800" viewBox="0 0 4000 3200""#));
    for label in [
        "speed [deg/s]",
        "phi [deg]",
        "force [N]",
        "corridor",
        "planned motion",
    ] {
        assert!(svg.contains(label), "{label}");
    }
}

#[test]
fn plan_without_a_motion_exits_4_and_bad_fields_exit_2() {
    let file = job(
        "cable",
        serde_json::json!({"plan": {"limits": {"max_force": 1e9, "latch_speed_deg": 0,
            "max_accel_deg": 0.1}}}),
    );
    let motion = tmp("cable.motion.json");
    let o = bin()
        .args(["plan", "-q"])
        .arg(&file)
        .arg("--out")
        .arg(&motion)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(4), "{stdout}");
    assert!(
        stdout.contains("plan: infeasible") && stdout.contains("why:"),
        "{stdout}"
    );
    assert!(!motion.exists(), "no motion file without a motion");
    let bad = job(
        "bad",
        serde_json::json!({"plan": {"limits": {"max_force": 10, "min_force": 20}}}),
    );
    let o = bin().args(["plan", "-q"]).arg(&bad).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("motion.plan.limits.min_force"));
    let not_a_plan = job("not", serde_json::json!({"three_stage": {"duration": 100}}));
    let o = bin()
        .args(["plan", "-q"])
        .arg(&not_a_plan)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_closest_plan_draws_its_reference() {
    let file = job(
        "closest",
        serde_json::json!({"plan": {"objective": "closest",
            "reference": {"three_stage": {"duration": 100}},
            "limits": {"max_force": 1e9, "min_force": -1e9, "max_accel_deg": 0.1,
                       "latch_speed_deg": 0}, "grid": 401}}),
    );
    let plot = tmp("closest.svg");
    let o = bin()
        .args(["plan", "-q"])
        .arg(&file)
        .arg("--plot")
        .arg(&plot)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("reference: 100.000000 s"), "{stdout}");
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(
        svg.contains(">reference<") || svg.contains("reference"),
        "no reference in the legend"
    );
}
