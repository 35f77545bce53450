//! `meshdeploy study`: a small grid over the paper's 18-bay job gives, bit for bit, the
//! metrics of `meshdeploy run` on each point; the ranking follows the metrics; an invalid
//! point, a bad field and a metric that is not a scalar are refused with exit status 2.

use std::process::Command;

use serde_json::{Value, json};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshdeploy"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("meshdeploy-cli-study-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn paper() -> Value {
    let path = format!("{}/examples/paper-18-bay.json", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

const METRICS: [&str; 4] = [
    "summary.peak_driving_force.value",
    "summary.min_driving_force.value",
    "summary.feasibility.feasible",
    "summary.energy_balance_residual",
];

fn small_study() -> Value {
    json!({
        "name": "duration x samples",
        "base": paper(),
        "axes": [
            {"path": "motion.three_stage.duration", "values": [100, 1000, 10000]},
            {"path": "samples", "range": [21, 41], "steps": 2}
        ],
        "design": "grid",
        "metrics": METRICS,
        "rank": {"minimize": "summary.peak_driving_force.value",
                 "subject_to": ["summary.feasibility.feasible"]}
    })
}

/// Runs `study` on a study; returns (status, stdout, stderr).
fn study(name: &str, spec: &Value, extra: &[&str]) -> (i32, String, String) {
    let file = tmp(&format!("{name}.json"));
    std::fs::write(&file, spec.to_string()).unwrap();
    let o = bin().arg("study").arg(&file).args(extra).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

fn get<'a>(doc: &'a Value, path: &str) -> &'a Value {
    path.split('.').fold(doc, |v, k| &v[k])
}

#[test]
fn a_grid_gives_the_metrics_of_run_bit_for_bit_and_ranks_by_them() {
    let spec = small_study();
    let out = tmp("grid.out.json");
    let (code, _, stderr) = study(
        "grid",
        &spec,
        &["--workers", "2", "--out", out.to_str().unwrap()],
    );
    assert_eq!(code, 0, "{stderr}");
    let table: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    let grid = [
        (100, 21),
        (100, 41),
        (1000, 21),
        (1000, 41),
        (10000, 21),
        (10000, 41),
    ];
    for (k, (row, (duration, samples))) in rows.iter().zip(grid).enumerate() {
        assert_eq!(row["index"], json!(k));
        assert_eq!(row["motion.three_stage.duration"], json!(duration));
        assert_eq!(row["samples"], json!(samples));
        assert_eq!(row["status"], json!("succeeded"), "{row}");
        let mut job = paper();
        job["motion"]["three_stage"]["duration"] = json!(duration);
        job["samples"] = json!(samples);
        let file = tmp(&format!("point-{k}.json"));
        std::fs::write(&file, job.to_string()).unwrap();
        let o = bin()
            .args(["run", "-q", "--format", "json"])
            .arg(&file)
            .output()
            .unwrap();
        assert!(o.status.success());
        let run: Value = serde_json::from_slice(&o.stdout).unwrap();
        for m in METRICS {
            let (mine, theirs) = (&row[m], get(&run, m));
            assert!(!theirs.is_null(), "{m}");
            match theirs.as_f64() {
                Some(x) => assert_eq!(mine.as_f64().unwrap().to_bits(), x.to_bits(), "{k} {m}"),
                None => assert_eq!(mine, theirs, "{k} {m}"),
            }
        }
        assert_eq!(row["warnings"], run["summary"]["warnings"]);
    }
    // The ranking: the feasible rows by peak force, ties by index.
    let mut want: Vec<(f64, usize)> = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r["summary.feasibility.feasible"] == json!(true))
        .map(|(k, r)| (r["summary.peak_driving_force.value"].as_f64().unwrap(), k))
        .collect();
    want.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let ranked: Vec<(f64, usize)> = table["ranking"]["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["value"].as_f64().unwrap(),
                p["index"].as_u64().unwrap() as usize,
            )
        })
        .collect();
    assert_eq!(ranked, want);
    assert!(!ranked.is_empty());
    assert!(
        stderr.contains("ranking (minimize summary.peak_driving_force.value"),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("   1. points[{}] (", want[0].1)),
        "{stderr}"
    );

    // The same study as CSV: a header of the axis paths and metrics, one line per point.
    let csv = tmp("grid.out.csv");
    let (code, _, stderr) = study("grid", &spec, &["-q", "--out", csv.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        format!(
            "index,motion.three_stage.duration,samples,{},status,error,warnings",
            METRICS.join(",")
        )
    );
    assert_eq!(lines.len(), 7);
    let first: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(&first[..3], ["0", "100", "21"]);
    let peak: f64 = first[3].parse().unwrap();
    assert_eq!(
        peak.to_bits(),
        rows[0]["summary.peak_driving_force.value"]
            .as_f64()
            .unwrap()
            .to_bits()
    );
    assert_eq!(first[7], "succeeded");
}

#[test]
fn bad_studies_are_refused_naming_the_file_and_field() {
    let mut invalid_point = small_study();
    invalid_point["axes"][1] = json!({"path": "samples", "values": [21, 1]});
    let mut bad_path = small_study();
    bad_path["axes"][0]["path"] = json!("motion.spline.duration");
    let mut object_metric = small_study();
    object_metric["metrics"] = json!(["summary.feasibility"]);
    let mut unknown = small_study();
    unknown["axes"][0]["step"] = json!(2);
    let mut sobol = small_study();
    sobol["design"] = json!({"sample": "sobol", "count": 8});
    let mut too_many = small_study();
    too_many["axes"][1] = json!({"path": "samples", "range": [21, 41], "steps": 5});
    let cases = [
        (
            "invalid-point",
            invalid_point,
            vec![],
            "points[1] (motion.three_stage.duration=100, samples=1): samples: must be between 2",
        ),
        (
            "bad-path",
            bad_path,
            vec![],
            "axes[0].path: the base job has no motion.spline",
        ),
        (
            "object-metric",
            object_metric,
            vec![],
            "metrics[0]: summary.feasibility is an object",
        ),
        ("unknown", unknown, vec![], "axes[0].step: unknown field"),
        (
            "sobol",
            sobol,
            vec![],
            "design.sample: \"sobol\" is not yet supported",
        ),
        (
            "too-many",
            too_many,
            vec!["--max-points", "14"],
            "15 points, more than the limit of 14",
        ),
    ];
    for (name, spec, extra, want) in cases {
        let out = tmp(&format!("{name}.out.csv"));
        let _ = std::fs::remove_file(&out);
        let mut args = extra.clone();
        args.extend(["-q", "--out", out.to_str().unwrap()]);
        let (code, stdout, stderr) = study(name, &spec, &args);
        assert_eq!(code, 2, "{name}: {stderr}");
        assert!(stdout.is_empty(), "{name}");
        assert!(!out.exists(), "{name}");
        let line = stderr.trim();
        assert_eq!(line.lines().count(), 1, "{name}: {stderr}");
        assert!(
            line.starts_with("error: ") && line.contains(&format!("{name}.json: ")),
            "{name}: {line}"
        );
        assert!(line.contains(want), "{name}: {line}");
    }
}
