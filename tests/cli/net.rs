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

/// `net formfind NET --focal-length 1.5 --out OUT`, which must succeed: its report (stdout)
/// and the net it wrote.
fn formfind_to(
    net: &std::path::Path,
    out: &std::path::Path,
) -> (serde_json::Value, serde_json::Value) {
    let run = bin()
        .args(["net", "formfind"])
        .arg(net)
        .args(["--focal-length", "1.5", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert_succeeded(&run);
    let report = serde_json::from_slice(&run.stdout).unwrap();
    let written = serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    (report, written)
}

/// The elements of two nets have the same rest lengths, to 1e-12 m.
fn assert_same_rest_lengths(a: &[serde_json::Value], b: &[serde_json::Value]) {
    assert_eq!(a.len(), b.len());
    for (a, b) in a.iter().zip(b) {
        let (la, lb) = (
            a["rest_length"].as_f64().unwrap(),
            b["rest_length"].as_f64().unwrap(),
        );
        assert!((la - lb).abs() <= 1e-12, "{la} vs {lb}");
    }
}

/// `examples/paper-12-bay-net.json` as JSON.
fn example_12_bay_net() -> serde_json::Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/paper-12-bay-net.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `net generate` of the paper's 12-bay net (1 ring, F = 1.5 m) to `out`.
fn generate_12_bay(out: &std::path::Path) {
    let run = bin()
        .args(["net", "generate", "--bays", "12", "--batten-length", "1.6"])
        .args([
            "--longeron-length",
            "1.242331",
            "--rings",
            "1",
            "--focal-length",
            "1.5",
        ])
        .args(["--quiet", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert_succeeded(&run);
    assert!(run.stderr.is_empty(), "--quiet prints nothing");
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("meshdeploy-net-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn generate_formfind_equilibrium_and_run_from_a_file() {
    // 12 bays, 1 ring: the paper's 67 elements.
    let net_path = tmp("net12.json");
    generate_12_bay(&net_path);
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
    let (report, ff) = formfind_to(&net_path, &tmp("net12-ff.json"));
    assert!(report["front_rms"].as_f64().unwrap() <= 1e-9);
    assert!(report["solve_max_displacement"].as_f64().unwrap() <= 1e-9);
    assert_same_rest_lengths(elements, ff["elements"].as_array().unwrap());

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

    let example = example_12_bay_net();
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

/// The parameter hash (the service's cache key) of `job` as the service computes it.
fn job_hash(job: &str) -> String {
    use meshdeploy::service::Engine;
    let engine = meshdeploy::service::physics::PhysicsEngine::default();
    match engine.prepare(job) {
        Ok(prepared) => prepared.hash,
        Err(e) => panic!("{}: {}", e.path, e.message),
    }
}

/// The example net jobs keep the parameter hashes they had before the generator's
/// variations (pinned from that generator), so the service's cached results still answer
/// them; spelling the variations' defaults out gives the same hashes.
#[test]
fn net_jobs_keep_their_parameter_hashes() {
    let pinned = [
        (
            "paper-12-bay-net.json",
            "4acb4221dac5bacfc3fbc56f2b2256f1e928972ab074c5d56160589314da6caf",
        ),
        (
            "paper-18-bay-net.json",
            "931c641ae581633df922e73259319ec7a46a896474a2d52a6128ea1402368641",
        ),
    ];
    for (name, hash) in pinned {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/").to_string() + name;
        let text = std::fs::read_to_string(path).unwrap();
        assert_eq!(job_hash(&text), hash, "{name}");
        let mut job: serde_json::Value = serde_json::from_str(&text).unwrap();
        job["elastic"]["cable_net"]["generate"]["ties"] = "all".into();
        job["elastic"]["cable_net"]["generate"]["edge_cables"] = "none".into();
        assert_eq!(
            job_hash(&job.to_string()),
            hash,
            "{name}: defaults spelled out"
        );
        // A variation is another job.
        job["elastic"]["cable_net"]["generate"]["ties"] = "rim".into();
        assert_ne!(job_hash(&job.to_string()), hash, "{name}: ties rim");
    }
}

/// `net import` makes a net file from two tables that `net formfind` and `run` take; its
/// errors name the file, line and column (exit 2).
#[test]
fn import_makes_a_net_file_from_tables() {
    // The paper's 12-bay net, generated, as tables without rest lengths.
    let net_path = tmp("import-source.json");
    generate_12_bay(&net_path);
    let net: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&net_path).unwrap()).unwrap();
    let mut nodes = String::from("id,x,y,z,batten,end\n");
    for n in net["nodes"].as_array().unwrap() {
        match n["position"].as_array() {
            Some(p) => nodes.push_str(&format!("{},{},{},{},,\n", n["id"], p[0], p[1], p[2])),
            None => nodes.push_str(&format!(
                "{},,,,{},{}\n",
                n["id"],
                n["attach"]["batten"],
                n["attach"]["end"].as_str().unwrap()
            )),
        }
    }
    let mut elements = String::from("id,node_a,node_b,stiffness,target_tension,group\n");
    for e in net["elements"].as_array().unwrap() {
        let target = e["target_tension"]
            .as_f64()
            .map(|t| t.to_string())
            .unwrap_or_default();
        elements.push_str(&format!(
            "{},{},{},{},{target},{}\n",
            e["id"],
            e["nodes"][0],
            e["nodes"][1],
            e["stiffness"],
            e["group"].as_str().unwrap()
        ));
    }
    let (nodes_path, elements_path) = (tmp("import-nodes.csv"), tmp("import-elements.csv"));
    std::fs::write(&nodes_path, &nodes).unwrap();
    std::fs::write(&elements_path, &elements).unwrap();
    let imported_path = tmp("import-net.json");
    let import = |nodes: &std::path::Path, elements: &std::path::Path| {
        bin()
            .args(["net", "import", "--nodes"])
            .arg(nodes)
            .arg("--elements")
            .arg(elements)
            .args([
                "--bays",
                "12",
                "--batten-length",
                "1.6",
                "--longeron-length",
                "1.242331",
            ])
            .arg("--out")
            .arg(&imported_path)
            .output()
            .unwrap()
    };
    let out = import(&nodes_path, &elements_path);
    assert_succeeded(&out);
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Form finding the imported net gives the generated rest lengths back (1e-12 m).
    let (_, ff) = formfind_to(&imported_path, &tmp("import-net-ff.json"));
    assert_same_rest_lengths(
        net["elements"].as_array().unwrap(),
        ff["elements"].as_array().unwrap(),
    );
    // A job runs with it as its net file: the example's driving force to 1e-9.
    let example = example_12_bay_net();
    let run = |job: &serde_json::Value, name: &str| {
        let path = tmp(name);
        std::fs::write(&path, job.to_string()).unwrap();
        let out = bin().arg("run").arg(&path).arg("--quiet").output().unwrap();
        assert_succeeded(&out);
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let mut job = example.clone();
    job["samples"] = 101.into();
    job["elastic"]["cable_net"]["tensions"] = "none".into();
    let generated = run(&job, "import-job-generated.json");
    job["elastic"] = serde_json::json!({"cable_net": {"file": "import-net-ff.json"}});
    let imported = run(&job, "import-job-file.json");
    let peak = |r: &serde_json::Value| {
        r["summary"]["peak_driving_force"]["value"]
            .as_f64()
            .unwrap()
    };
    assert!(
        (peak(&generated) - peak(&imported)).abs() <= 1e-9 * peak(&generated),
        "{} vs {}",
        peak(&generated),
        peak(&imported)
    );

    // Errors name the file (`in_nodes`: the node table), line and column.
    let refused = |case: &str, nodes: &str, elements: &str, in_nodes: bool, says: &str| {
        let (n, e) = (
            tmp(&format!("{case}-nodes.csv")),
            tmp(&format!("{case}-elements.csv")),
        );
        std::fs::write(&n, nodes).unwrap();
        std::fs::write(&e, elements).unwrap();
        let out = import(&n, &e);
        assert_eq!(out.status.code(), Some(2), "{case}");
        let err = String::from_utf8_lossy(&out.stderr);
        let file = if in_nodes { n } else { e };
        assert!(
            err.contains(&format!("{}{says}", file.display())),
            "{case}: {err}"
        );
    };
    let end = nodes.replacen(",,1,top", ",,1,up", 1);
    refused(
        "bad-end",
        &end,
        &elements,
        true,
        r#":2:6: end: must be "top" or "bottom""#,
    );
    // Line 4, column 4 (the stiffness of the third element) is not a number.
    let stiffness: Vec<String> = elements
        .lines()
        .enumerate()
        .map(|(i, line)| {
            let mut cells: Vec<&str> = line.split(',').collect();
            if i == 3 {
                cells[3] = "x";
            }
            cells.join(",")
        })
        .collect();
    let stiffness = stiffness.join("\n");
    refused(
        "bad-k",
        &nodes,
        &stiffness,
        false,
        ":4:4: stiffness: must be a number",
    );
    // Two nodes off the net: joined to nothing that reaches a batten end.
    refused(
        "loose",
        &format!("{nodes}900,0,1,0,,\n901,0,1.1,0,,\n"),
        &format!("{elements}900,900,901,15000,20,front\n901,901,900,15000,20,front\n"),
        true,
        ":40: free nodes 900, 901 are joined to no boundary node",
    );
}

/// `net generate`'s variation flags reach the net: ties on the rim ring only (12 of the
/// 18-bay net's nodes), a 3-ring rear lattice (37 rear free nodes), the ties' stiffness, and
/// edge cables on both rims (18 each, of the longeron's length 0.8335 m); a bad name is
/// refused naming the flag and the names it takes.
#[test]
fn generate_flags_set_the_variations() {
    let generate = |flags: &[&str]| {
        bin()
            .args(["net", "generate"])
            .args(TRUSS_18)
            .args(["--rings", "2", "--focal-length", "1.5", "--quiet"])
            .args(flags)
            .output()
            .unwrap()
    };
    let out = generate(&["--ties", "rim", "--tie-stiffness", "5000"]);
    assert_succeeded(&out);
    let net: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let elements = net["elements"].as_array().unwrap();
    let ties: Vec<_> = elements.iter().filter(|e| e["group"] == "tie").collect();
    assert_eq!(ties.len(), 12);
    assert!(ties.iter().all(|e| e["stiffness"] == 5000.0));
    let out = generate(&["--rear-rings", "3", "--edge-cables", "both"]);
    assert_succeeded(&out);
    let net: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let nodes = net["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 2 * 18 + 19 + 37);
    let elements = net["elements"].as_array().unwrap();
    for group in ["front_edge", "rear_edge"] {
        let edges: Vec<_> = elements.iter().filter(|e| e["group"] == group).collect();
        assert_eq!(edges.len(), 18, "{group}");
        for e in edges {
            // Rest length l = L - t/k with L = R2 = 0.8335 m.
            let l = e["rest_length"].as_f64().unwrap();
            let t = e["target_tension"].as_f64().unwrap();
            assert!((l + t / 15_000.0 - 0.8335).abs() <= 1e-12, "{l}");
        }
    }
    let out = generate(&["--ties", "some"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--ties") && err.contains("every_other_ring"),
        "{err}"
    );
    let out = generate(&["--edge-tension", "30"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--edge-tension: applies to edge cables only"),
        "{err}"
    );
}
