//! The net commands end to end through the binary: `net generate`, `net formfind`,
//! `equilibrium`, and `run` with a net given by file; bad input exits with status 2 and a
//! message naming the field.

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshdeploy"))
}

/// Fails with the command's stderr unless it exited successfully.
fn assert_succeeded(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `net generate`'s flags of the paper's 18-bay truss.
const TRUSS_18: [&str; 6] = [
    "--bays",
    "18",
    "--batten-length",
    "1.6",
    "--longeron-length",
    "0.8335",
];

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("meshdeploy-net-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn generate_formfind_equilibrium_and_run_from_a_file() {
    // 12 bays, 1 ring: the paper's 67 elements.
    let net_path = tmp("net12.json");
    let out = bin()
        .args([
            "net",
            "generate",
            "--bays",
            "12",
            "--batten-length",
            "1.6",
            "--longeron-length",
            "1.242331",
            "--rings",
            "1",
            "--focal-length",
            "1.5",
            "--quiet",
            "--out",
        ])
        .arg(&net_path)
        .output()
        .unwrap();
    assert_succeeded(&out);
    assert!(out.stderr.is_empty(), "--quiet prints nothing");
    let net: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&net_path).unwrap()).unwrap();
    let elements = net["elements"].as_array().unwrap();
    assert_eq!(elements.len(), 67);
    assert!(
        elements
            .iter()
            .all(|e| e["rest_length"].as_f64().unwrap() > 0.0)
    );

    // Form finding the generated file again gives the same rest lengths.
    let ff_path = tmp("net12-ff.json");
    let out = bin()
        .args(["net", "formfind"])
        .arg(&net_path)
        .args(["--focal-length", "1.5", "--out"])
        .arg(&ff_path)
        .output()
        .unwrap();
    assert_succeeded(&out);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(report["front_rms"].as_f64().unwrap() <= 1e-9);
    assert!(report["solve_max_displacement"].as_f64().unwrap() <= 1e-9);
    let ff: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ff_path).unwrap()).unwrap();
    for (a, b) in elements.iter().zip(ff["elements"].as_array().unwrap()) {
        let (la, lb) = (
            a["rest_length"].as_f64().unwrap(),
            b["rest_length"].as_f64().unwrap(),
        );
        assert!((la - lb).abs() <= 1e-12, "{la} vs {lb}");
    }

    // The same net without its rest lengths and target tensions, the targets given by
    // group on the command line instead: the same rest lengths.
    let target = |group: &str| {
        let t: Vec<f64> = elements
            .iter()
            .filter(|e| e["group"] == group)
            .map(|e| e["target_tension"].as_f64().unwrap())
            .collect();
        assert!(t.iter().all(|&v| v == t[0]), "{group}: one target");
        t[0]
    };
    let (front, rear) = (target("front"), target("rear"));
    let mut bare = net.clone();
    for e in bare["elements"].as_array_mut().unwrap() {
        let e = e.as_object_mut().unwrap();
        e.remove("rest_length");
        e.remove("target_tension");
    }
    let bare_path = tmp("net12-bare.json");
    std::fs::write(&bare_path, bare.to_string()).unwrap();
    let formfind_bare = |flags: &[String]| {
        bin()
            .args(["net", "formfind"])
            .arg(&bare_path)
            .args(flags)
            .output()
            .unwrap()
    };
    let out = formfind_bare(&[
        "--front-tension".into(),
        front.to_string(),
        "--rear-tension".into(),
        rear.to_string(),
        "--focal-length".into(),
        "1.5".into(),
    ]);
    assert_succeeded(&out);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(report["front_rms"].as_f64().unwrap() <= 1e-9, "{report}");
    let found: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp("net12-bare.formfound.json")).unwrap())
            .unwrap();
    for (a, b) in elements.iter().zip(found["elements"].as_array().unwrap()) {
        let (la, lb) = (
            a["rest_length"].as_f64().unwrap(),
            b["rest_length"].as_f64().unwrap(),
        );
        assert!((la - lb).abs() <= 1e-12, "{la} vs {lb}");
        // The targets used are written with the rest lengths.
        assert_eq!(a["target_tension"], b["target_tension"]);
    }
    // Without targets, or with a bad one, the message names the flag.
    for (flags, says) in [
        (vec![], "--front-tension"),
        (
            vec!["--front-tension=-3".to_string()],
            "--front-tension: must be",
        ),
    ] {
        let out = formfind_bare(&flags);
        assert_eq!(out.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(says), "{stderr}");
    }

    // A job that takes the net by file, next to it.
    let example = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/paper-12-bay-net.json"
    ))
    .unwrap();
    let mut job: serde_json::Value = serde_json::from_str(&example).unwrap();
    job["elastic"] =
        serde_json::json!({"cable_net": {"file": "net12.json", "tensions": {"ids": [1, 61]}}});
    job["samples"] = 201.into();
    let job_path = tmp("job12.json");
    std::fs::write(&job_path, job.to_string()).unwrap();

    let out = bin()
        .arg("equilibrium")
        .arg(&job_path)
        .args(["--phi-deg", "90,85,82", "--quiet"])
        .output()
        .unwrap();
    assert_succeeded(&out);
    let out_quiet_stdout = out.stdout.clone();
    let eq: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let states = eq["states"].as_array().unwrap();
    assert_eq!(states.len(), 3);
    for (s, deg) in states.iter().zip([90.0, 85.0, 82.0]) {
        assert!((s["phi_deg"].as_f64().unwrap() - deg).abs() < 1e-12);
        assert!(s["max_residual"].as_f64().unwrap() <= 1e-8);
        let tensions = s["tensions"].as_object().unwrap();
        assert_eq!(tensions.len(), 67);
        assert_eq!(s["positions"].as_object().unwrap().len(), 14);
        // The energy is that of the tensions, sum t^2 / (2k).
        let e: f64 = tensions
            .values()
            .map(|t| t.as_f64().unwrap().powi(2) / (2.0 * 15_000.0))
            .sum();
        let ec = s["elastic_energy"].as_f64().unwrap();
        assert!((e - ec).abs() <= 1e-9 * ec.max(1e-12), "{e} vs {ec}");
        let slack = tensions
            .values()
            .filter(|t| t.as_f64().unwrap() == 0.0)
            .count();
        assert_eq!(slack, s["slack_elements"].as_u64().unwrap() as usize);
    }
    // At 90 deg the tensions are the form-found ones: none slack.
    assert_eq!(states[0]["slack_elements"], 0);
    // `phi` is the angle in radians, and the slope is that of the energies printed: a
    // central difference of states at 85 +- 1e-3 deg.
    let out = bin()
        .arg("equilibrium")
        .arg(&job_path)
        .args(["--phi-deg", "85.001,85,84.999", "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let eq: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let near = eq["states"].as_array().unwrap();
    let field = |i: usize, f: &str| near[i][f].as_f64().unwrap();
    for i in 0..3 {
        assert_eq!(field(i, "phi"), field(i, "phi_deg").to_radians());
    }
    let fd = (field(0, "elastic_energy") - field(2, "elastic_energy"))
        / (field(0, "phi") - field(2, "phi"));
    let slope = field(1, "elastic_energy_derivative");
    assert!(slope.abs() > 1.0, "{slope} J/rad");
    assert!((fd - slope).abs() <= 1e-5 * slope.abs(), "{fd} vs {slope}");

    // Without --quiet and with stderr not a terminal: plain progress lines.
    let out = bin()
        .arg("equilibrium")
        .arg(&job_path)
        .args(["--phi-deg", "80"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.lines()
            .any(|l| l.starts_with("progress:") && l.contains("net curve")),
        "{err}"
    );

    // RUST_LOG shows the continuation's debug events on stderr, none without it; stdout
    // is the same JSON either way.
    let logged = bin()
        .arg("equilibrium")
        .arg(&job_path)
        .args(["--phi-deg", "90,85,82", "--quiet"])
        .env("RUST_LOG", "meshdeploy_model::net=debug")
        .output()
        .unwrap();
    assert!(logged.status.success());
    let log = String::from_utf8_lossy(&logged.stderr);
    let solved = log
        .lines()
        .filter(|l| l.contains("DEBUG") && l.contains("net curve: angle solved"))
        .count();
    assert!(solved >= 2, "{log}");
    assert_eq!(logged.stdout, out_quiet_stdout);
    let quiet = bin()
        .arg("equilibrium")
        .arg(&job_path)
        .args(["--phi-deg", "85", "--quiet"])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    assert!(quiet.status.success());
    assert!(
        quiet.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&quiet.stderr)
    );

    let out = bin()
        .arg("run")
        .arg(&job_path)
        .arg("--quiet")
        .output()
        .unwrap();
    assert_succeeded(&out);
    let run: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let net = &run["summary"]["cable_net"];
    assert_eq!(net["elements"], 67);
    assert!(net["onset_angle"].as_f64().unwrap() < net["fully_taut_angle"].as_f64().unwrap());
    assert!(net["onset_slack_below"].as_f64().unwrap() < net["onset_angle"].as_f64().unwrap());
    let hist = run["net_tensions"]["elements"].as_object().unwrap();
    assert_eq!(hist.keys().collect::<Vec<_>>(), ["1", "61"]);
    assert!(
        run["summary"]["energy_balance_relative"]
            .as_f64()
            .unwrap()
            .abs()
            <= 1e-6
    );
}

/// `net generate`'s optional flags reach the net: every element's stiffness, the targets
/// of the front and rear groups, and the rear paraboloid's depth (its vertex, the centre
/// rear node, is at `y = D_r` above the batten bottoms).
#[test]
fn generate_flags_set_stiffness_targets_and_rear_depth() {
    let out = bin()
        .args(["net", "generate"])
        .args(TRUSS_18)
        .args([
            "--rings",
            "2",
            "--focal-length",
            "1.5",
            "--stiffness",
            "20000",
            "--front-tension",
            "25",
            "--rear-tension",
            "40",
            "--rear-depth",
            "0.2",
            "--quiet",
        ])
        .output()
        .unwrap();
    assert_succeeded(&out);
    let net: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let elements = net["elements"].as_array().unwrap();
    assert_eq!(elements.len(), 163);
    for e in elements {
        assert_eq!(e["stiffness"], 20000.0);
        let target = e["target_tension"].as_f64();
        match e["group"].as_str().unwrap() {
            "front" => assert_eq!(target, Some(25.0)),
            "rear" => assert_eq!(target, Some(40.0)),
            _ => assert_eq!(target, None, "ties take what equilibrium needs"),
        }
    }
    // The rear free node tied to the front centre is the rear net's vertex.
    let position = |id: &serde_json::Value| {
        net["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| &n["id"] == id)
            .and_then(|n| n["position"].as_array().cloned())
    };
    let rear_y: Vec<f64> = elements
        .iter()
        .filter(|e| e["group"] == "tie")
        .filter_map(|e| position(&e["nodes"][1]).map(|p| p[1].as_f64().unwrap()))
        .collect();
    assert_eq!(rear_y.len(), 19);
    let vertex = rear_y.iter().fold(f64::MIN, |m, &y| m.max(y));
    assert!((vertex - 0.2).abs() <= 1e-12, "rear vertex at y = {vertex}");
}

/// The README's commands on the two example files, through the binary: each runs end to
/// end with its net, in energy balance and in equilibrium at every solved angle.
#[test]
fn the_example_net_jobs_run_through_the_binary() {
    for (name, elements) in [
        ("paper-12-bay-net.json", 67),
        ("paper-18-bay-net.json", 163),
    ] {
        let out = bin()
            .arg("run")
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/").to_string() + name)
            .arg("--quiet")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let run: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let s = &run["summary"];
        assert_eq!(s["cable_net"]["elements"], elements, "{name}");
        assert!(s["energy_balance_relative"].as_f64().unwrap().abs() <= 1e-6);
        assert!(s["cable_net"]["max_residual"].as_f64().unwrap() <= 1e-8);
        let t = run["series"]["t"].as_array().unwrap();
        assert_eq!(t.len(), 1001, "{name}: the example's samples");
    }
}

#[test]
fn bad_input_exits_2_naming_the_field() {
    let out = bin()
        .args(["net", "generate"])
        .args(TRUSS_18)
        .args(["--rings", "1", "--focal-length", "1.5"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--rings"), "{err}");

    let example: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/examples/paper-12-bay-net.json"
        ))
        .unwrap(),
    )
    .unwrap();
    // `meshdeploy run --quiet` on `job`, written to a file of this name.
    let run = |name: &str, job: &serde_json::Value| {
        let job_path = tmp(name);
        std::fs::write(&job_path, job.to_string()).unwrap();
        bin()
            .arg("run")
            .arg(&job_path)
            .arg("--quiet")
            .output()
            .unwrap()
    };
    let mut job = example.clone();
    job["elastic"] = serde_json::json!({"cable_net": {"file": "missing-net.json"}});
    let out = run("job-missing.json", &job);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("elastic.cable_net.file"), "{err}");

    // The step control's error estimate: a known one runs, another is named.
    for (estimate, code) in [("quintic", 0), ("cubic", 2)] {
        let mut job = example.clone();
        job["elastic"]["cable_net"]["error_estimate"] = serde_json::json!(estimate);
        let out = run(&format!("job-estimate-{estimate}.json"), &job);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{estimate}: {err}");
        if code == 2 {
            assert!(err.contains("error_estimate"), "{err}");
        } else {
            // The paper's 12-bay curve: 36 solved angles with the quintic estimate.
            let out: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            let angles = out["summary"]["cable_net"]["solved_angles"]
                .as_u64()
                .unwrap();
            assert!((30..=45).contains(&angles), "{angles} solved angles");
        }
    }

    let out = bin()
        .args(["equilibrium"])
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/examples/paper-12-bay-net.json"
        ))
        .args(["--phi-deg", "95", "--quiet"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--phi-deg"));
}
