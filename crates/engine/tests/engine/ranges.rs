//! Physical ranges: a job accepted by validation cannot overflow. Inputs far outside what
//! any antenna has (the adversarial cases of a review: an enormous truss, a batten of
//! 1e308 m, a duration of 1e-300 s, a drive shortening more diagonals than the truss has)
//! are refused, each with its field named and the range stated.

use meshdeploy_engine::PreparedJob;

/// The paper's 18-bay job with `edit` applied.
fn paper_with(edit: impl FnOnce(&mut serde_json::Value)) -> String {
    let path = format!(
        "{}/../../examples/paper-18-bay.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut v);
    v.to_string()
}

/// A change to a job.
type Edit = Box<dyn FnOnce(&mut serde_json::Value)>;

/// The refusal's field and message.
fn refused(edit: impl FnOnce(&mut serde_json::Value)) -> (String, String) {
    let e = PreparedJob::from_json(&paper_with(edit)).expect_err("refused");
    (e.path, e.message)
}

#[test]
fn inputs_beyond_their_physical_range_are_refused_with_the_range() {
    let cases: Vec<(Edit, &str, &str)> = vec![
        (
            Box::new(|v| v["truss"]["bays"] = 1_000_000_000u64.into()),
            "truss.bays",
            "from 4 to 10000",
        ),
        (
            Box::new(|v| v["truss"]["batten_length"] = 1e308.into()),
            "truss.batten_length",
            "from 0.001 to 1000 m",
        ),
        (
            Box::new(|v| v["truss"]["masses"]["sleeve"] = 1e30.into()),
            "truss.masses.sleeve",
            "from 0 to 10000 kg",
        ),
        (
            Box::new(|v| v["motion"]["three_stage"]["duration"] = 1e-300.into()),
            "motion.three_stage.duration",
            "from 0.001 to 1000000000 s",
        ),
        (
            Box::new(|v| v["drive"] = serde_json::json!({"diagonals": 100})),
            "drive.diagonals",
            "the truss's 18 diagonals",
        ),
        (
            Box::new(|v| v["gravity"] = serde_json::json!([0.0, -1e300, 0.0])),
            "gravity[1]",
            "m/s^2",
        ),
        (
            Box::new(|v| v["damping"] = serde_json::json!({"hinge": 1e300})),
            "damping.hinge",
            "N*m*s/rad",
        ),
        (
            Box::new(|v| {
                v["motion"] = serde_json::json!({"table": {
                    "t": [0.0, 1e-9], "phi_deg": [1.0, 90.0]}})
            }),
            "motion.table.t",
            "at least 0.001 s",
        ),
        (
            Box::new(|v| {
                v["motion"] = serde_json::json!({"plan": {"limits": {
                    "max_force": 500.0, "max_speed_deg": 1e300}}})
            }),
            "motion.plan.limits.max_speed_deg",
            "at most 1000000 deg/s",
        ),
        (
            Box::new(|v| {
                v["motion"] = serde_json::json!({"plan": {"limits": {"max_force": 1e300}}})
            }),
            "motion.plan.limits.max_force",
            "N",
        ),
        (
            Box::new(|v| v["elastic"]["polynomial"]["coefficients"][1] = 1e300.into()),
            "elastic.polynomial.coefficients[1]",
            "1000000000000 J/rad^i",
        ),
        (
            Box::new(|v| v["elastic"]["polynomial"]["onset"] = 1e300.into()),
            "elastic.polynomial.onset",
            "from -1000 to 1000 rad",
        ),
        (
            Box::new(|v| {
                v["elastic"] = serde_json::json!({"cable_net": {"generate": {
                    "rings": 2, "focal_length": 3.0, "stiffness": 1e300}}})
            }),
            "elastic.cable_net.generate.stiffness",
            "at most 1000000000000 N/m",
        ),
    ];
    for (edit, path, range) in cases {
        let (p, message) = refused(edit);
        assert_eq!(p, path, "{message}");
        assert!(message.contains(range), "{path}: {message}");
    }
}

#[test]
fn the_paper_job_and_its_neighbours_stay_accepted() {
    for edit in [
        Box::new(|_: &mut serde_json::Value| {}) as Edit,
        Box::new(|v| v["drive"] = serde_json::json!({"diagonals": 18})),
        Box::new(|v| v["gravity"] = serde_json::json!([0.0, -9.8, 0.0])),
        Box::new(|v| v["truss"]["bays"] = 10_000.into()),
    ] {
        PreparedJob::from_json(&paper_with(edit)).expect("accepted");
    }
}
