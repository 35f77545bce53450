//! The `meshdeploy run` command: outputs, and every bad input gets its one-line error
//! naming the field, exit status 2 and no output. The server commands (`submit`, `jobs`)
//! without a server: bad input is exit status 2, an unreachable server 3.

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshdeploy"))
}

fn example() -> serde_json::Value {
    let path = format!("{}/examples/paper-18-bay.json", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("meshdeploy-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Runs a job given as JSON text; returns (status, stdout, stderr, whether --out exists).
fn run_text(name: &str, text: &str) -> (i32, String, String, bool) {
    let job = tmp(&format!("{name}.json"));
    std::fs::write(&job, text).unwrap();
    let out = tmp(&format!("{name}.out.json"));
    let _ = std::fs::remove_file(&out);
    let o = bin()
        .args(["run", "-q"])
        .arg(&job)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
        out.exists(),
    )
}

fn edit(f: impl FnOnce(&mut serde_json::Value)) -> String {
    let mut j = example();
    f(&mut j);
    j.to_string()
}

#[test]
fn every_bad_input_gets_its_error() {
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "odd-bays",
            edit(|j| j["truss"]["bays"] = 17.into()),
            "truss.bays",
        ),
        (
            "few-bays",
            edit(|j| j["truss"]["bays"] = 2.into()),
            "truss.bays",
        ),
        (
            "zero-batten",
            edit(|j| j["truss"]["batten_length"] = 0.0.into()),
            "truss.batten_length",
        ),
        (
            "negative-longeron",
            edit(|j| j["truss"]["longeron_length"] = (-0.8).into()),
            "truss.longeron_length",
        ),
        (
            "negative-mass",
            edit(|j| j["truss"]["masses"]["sleeve"] = (-0.1).into()),
            "truss.masses.sleeve",
        ),
        (
            "zero-duration",
            edit(|j| j["motion"]["three_stage"]["duration"] = 0.0.into()),
            "motion.three_stage.duration",
        ),
        (
            "start-zero",
            edit(|j| j["motion"]["three_stage"]["start_deg"] = 0.0.into()),
            "motion.three_stage.start_deg",
        ),
        (
            "start-above-end",
            edit(|j| j["motion"]["three_stage"]["start_deg"] = 95.0.into()),
            "motion.three_stage.start_deg",
        ),
        (
            "end-above-90",
            edit(|j| j["motion"]["three_stage"]["end_deg"] = 91.0.into()),
            "motion.three_stage.end_deg",
        ),
        (
            "unknown-field",
            edit(|j| j["truss"]["colour"] = "red".into()),
            "truss",
        ),
        (
            "unknown-top-field",
            edit(|j| j["sampels"] = 10.into()),
            "sampels",
        ),
        (
            "table-not-increasing",
            edit(|j| {
                j["motion"] = serde_json::json!({"table": {"t": [0, 5, 5, 9],
                    "phi_deg": [1, 20, 40, 90]}})
            }),
            "motion.table.t[2]",
        ),
        (
            "wrong-type",
            edit(|j| j["truss"]["bays"] = "eighteen".into()),
            "truss.bays",
        ),
        (
            "negative-damping",
            edit(|j| j["damping"]["hinge"] = (-1.0).into()),
            "damping.hinge",
        ),
        (
            "polynomial-empty",
            edit(|j| j["elastic"]["polynomial"]["coefficients"] = serde_json::json!([])),
            "elastic.polynomial.coefficients",
        ),
        // JSON has no NaN or infinity: both are rejected while parsing, at their place.
        (
            "nan",
            example()
                .to_string()
                .replace("\"batten_length\":1.6", "\"batten_length\":NaN"),
            "line 1",
        ),
        (
            "infinite",
            example()
                .to_string()
                .replace("\"batten_length\":1.6", "\"batten_length\":1e999"),
            "truss.batten_length",
        ),
    ];
    for (name, text, field) in cases {
        let (code, stdout, stderr, wrote) = run_text(name, &text);
        assert_eq!(code, 2, "{name}: {stderr}");
        assert!(stdout.is_empty(), "{name}: printed {stdout}");
        assert!(!wrote, "{name}: wrote an output file");
        assert_eq!(stderr.trim().lines().count(), 1, "{name}: {stderr}");
        assert!(stderr.contains(field), "{name}: {stderr} lacks {field}");
        assert!(stderr.starts_with("error: "), "{name}: {stderr}");
    }
}

#[test]
fn a_missing_job_file_is_bad_input() {
    let o = bin()
        .args(["run", "/nonexistent/job.json"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/job.json"));
}

#[test]
fn json_csv_and_plot_outputs() {
    let job = tmp("ok.json");
    let mut j = example();
    j["samples"] = 201.into();
    std::fs::write(&job, j.to_string()).unwrap();
    let o = bin().args(["run", "-q"]).arg(&job).output().unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // The names, in this order in the output text.
    let text = String::from_utf8_lossy(&o.stdout);
    let series_at = text.find("\"series\"").unwrap();
    let mut names: Vec<(usize, &str)> = v["series"]
        .as_object()
        .unwrap()
        .keys()
        .map(|k| {
            (
                text[series_at..].find(&format!("\"{k}\":")).unwrap(),
                k.as_str(),
            )
        })
        .collect();
    names.sort();
    let names: Vec<&str> = names.into_iter().map(|(_, k)| k).collect();
    assert_eq!(
        names,
        [
            "t",
            "phi",
            "phi_dot",
            "phi_ddot",
            "kinetic_energy",
            "elastic_energy",
            "gravity_energy",
            "dissipated_energy",
            "drive_work",
            "generalized_moment",
            "driving_force",
            "cable_payout",
            "cable_speed",
            "feasible"
        ]
    );
    assert_eq!(v["series"]["t"].as_array().unwrap().len(), 201);
    assert_eq!(v["summary"]["samples"], 201);

    let csv = tmp("ok.csv");
    let svg = tmp("ok.svg");
    let o = bin()
        .args(["run", "-q", "--format", "csv"])
        .arg(&job)
        .arg("--out")
        .arg(&csv)
        .arg("--plot")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t [s],phi [rad],phi_dot [rad/s],phi_ddot [rad/s^2],kinetic_energy [J],\
         elastic_energy [J],gravity_energy [J],dissipated_energy [J],drive_work [J],\
         generalized_moment [N m],driving_force [N],cable_payout [m],cable_speed [m/s],\
         feasible"
    );
    assert_eq!(lines.count(), 201);
    let svg = std::fs::read_to_string(&svg).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("Driving cable force"));
}

/// Runs `meshdeploy ARGS`; returns (status, stdout, stderr).
fn run_args(args: &[&str]) -> (i32, String, String) {
    let o = bin().args(args).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

#[test]
fn the_server_commands_tell_bad_input_from_an_unreachable_server() {
    // Port 9 (discard) on loopback: nothing listens there.
    let job = tmp("submit.json");
    std::fs::write(&job, example().to_string()).unwrap();
    let job_dir = job.parent().unwrap().to_str().unwrap().to_string();
    let job = job.to_str().unwrap();
    let cases: [(&[&str], i32, &str); 6] = [
        (
            &[
                "jobs",
                "--server",
                "http://127.0.0.1:9",
                "list",
                "--status",
                "exploded",
            ],
            2,
            "--status must be one of queued, running, succeeded, failed, cancelled",
        ),
        (
            &["jobs", "--server", "not a url", "get", "x"],
            2,
            "invalid server URL",
        ),
        (
            &["jobs", "--server", "http://127.0.0.1:9", "get", "x"],
            3,
            "cannot reach the server",
        ),
        (
            &["submit", "--quiet", "--server", "http://127.0.0.1:9", job],
            3,
            "cannot reach the server",
        ),
        (
            &[
                "submit",
                "--quiet",
                "--server",
                "http://127.0.0.1:9",
                "/nonexistent/job.json",
            ],
            2,
            "/nonexistent/job.json",
        ),
        (
            // The result (DIR/submit.json) would be the job file itself.
            &[
                "submit",
                "--quiet",
                "--server",
                "http://127.0.0.1:9",
                "--out",
                &job_dir,
                job,
            ],
            2,
            "would overwrite the job file itself",
        ),
    ];
    for (args, code, message) in cases {
        let (status, stdout, stderr) = run_args(args);
        assert_eq!(status, code, "{args:?}: {stderr}");
        assert!(stdout.is_empty(), "{args:?}: printed {stdout}");
        assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
        assert!(
            stderr.contains(message),
            "{args:?}: {stderr} lacks {message}"
        );
    }
}
