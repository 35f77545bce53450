//! `meshdeploy study`: a small grid over the paper's 18-bay job gives, bit for bit, the
//! metrics of `meshdeploy run` on each point; the ranking follows the metrics; an invalid
//! point, a bad field and a metric that is not a scalar are refused with exit status 2;
//! the frontier's bisection finds the feasibility flip of a dense grid within its
//! tolerance; `--plot` draws one mark per point or cell, its text inside the image.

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

/// Runs `spec` with `--out` CSV; returns the table's text.
fn csv_table(name: &str, spec: &Value) -> String {
    let csv = tmp(&format!("{name}.out.csv"));
    let (code, _, stderr) = study(name, spec, &["-q", "--out", csv.to_str().unwrap()]);
    assert_eq!(code, 0, "{name}: {stderr}");
    std::fs::read_to_string(&csv).unwrap()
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
        assert_eq!(row["kind"], json!("grid"));
        assert_eq!(row["job_id"], Value::Null);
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

    // The same study as CSV: a header of the axis paths and columns, one line per point.
    let text = csv_table("grid", &spec);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        format!(
            "index,kind,motion.three_stage.duration,samples,{},status,error,warnings,job_id",
            METRICS.join(",")
        )
    );
    assert_eq!(lines.len(), 7);
    let first: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(&first[..4], ["0", "grid", "100", "21"]);
    let peak: f64 = first[4].parse().unwrap();
    assert_eq!(
        peak.to_bits(),
        rows[0]["summary.peak_driving_force.value"]
            .as_f64()
            .unwrap()
            .to_bits()
    );
    assert_eq!(first[8], "succeeded");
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
    let mut frontier = small_study();
    frontier["frontier"] = json!({"axis": "damping.hinge", "metric": "summary.feasibility.feasible",
                                  "tolerance": 1});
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
            "axes[0].values: a sampled design takes `range` axes only",
        ),
        (
            "frontier",
            frontier,
            vec![],
            "frontier.axis: must be the path of one of the axes",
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

/// The paper's job under gravity along +y, 201 samples: the truss's weight loads the drive
/// cable, so the cable force stays above zero, its least value F_min (about 163 N) at the
/// end of the deployment. Feasible exactly while `drive.min_tension` <= F_min, which does
/// not change the dynamics: a clean step to locate.
fn loaded_job() -> Value {
    let mut job = paper();
    job["gravity"] = json!([0, 9.81, 0]);
    job["samples"] = json!(201);
    job
}

const FEASIBLE: &str = "summary.feasibility.feasible";
const LEAST_FORCE: &str = "summary.min_driving_force.value";

/// Runs `spec` with `--out` JSON (and `extra`); returns the table and stderr.
fn table(name: &str, spec: &Value, extra: &[&str]) -> (Value, String) {
    let out = tmp(&format!("{name}.out.json"));
    let mut args = vec!["-q", "--out", out.to_str().unwrap()];
    args.extend(extra);
    let (code, _, stderr) = study(name, spec, &args);
    assert_eq!(code, 0, "{name}: {stderr}");
    let table = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    (table, stderr)
}

#[test]
fn a_frontier_finds_the_feasibility_flip_of_a_dense_grid_within_its_tolerance() {
    // The dense grid: min_tension 100, 101, ..., 200 N.
    let dense = json!({
        "base": loaded_job(),
        "axes": [{"path": "drive.min_tension", "range": [100, 200], "steps": 101}],
        "metrics": [FEASIBLE, LEAST_FORCE]
    });
    let (dense, _) = table("dense", &dense, &[]);
    let rows = dense["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 101);
    let flips: Vec<(f64, f64)> = rows
        .windows(2)
        .filter(|w| w[0][FEASIBLE] != w[1][FEASIBLE])
        .map(|w| {
            assert_eq!(
                (&w[0][FEASIBLE], &w[1][FEASIBLE]),
                (&json!(true), &json!(false))
            );
            let x = |r: &Value| r["drive.min_tension"].as_f64().unwrap();
            (x(&w[0]), x(&w[1]))
        })
        .collect();
    let [(a, b)] = flips[..] else {
        panic!("one flip on the dense grid: {flips:?}")
    };
    assert_eq!(b - a, 1.0);
    let least = rows[0][LEAST_FORCE].as_f64().unwrap();
    assert!(a <= least && least < b, "F_min {least} in [{a}, {b})");

    // A grid of spacing 100 N and a frontier of tolerance 0.5 N: 8 bisection rounds of one
    // point each (100 / 2^8 = 0.39 <= 0.5 < 0.78).
    let tol = 0.5;
    let coarse = json!({
        "name": "paper 18-bay under gravity: least drive tension",
        "base": loaded_job(),
        "axes": [{"path": "drive.min_tension", "range": [0, 400], "steps": 5}],
        "metrics": ["summary.peak_driving_force.value", LEAST_FORCE],
        "rank": {"minimize": "summary.peak_driving_force.value", "subject_to": [FEASIBLE]},
        "frontier": {"axis": "drive.min_tension", "metric": FEASIBLE, "tolerance": tol}
    });
    let svg = tmp("frontier-1d.svg");
    let (t, stderr) = table("coarse", &coarse, &["--plot", svg.to_str().unwrap()]);
    let rows = t["rows"].as_array().unwrap();
    let kinds: Vec<&str> = rows.iter().map(|r| r["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, [["grid"; 5].as_slice(), &["frontier"; 8]].concat());
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row["index"], json!(k));
        assert_eq!(row["status"], json!("succeeded"), "{row}");
        // The frontier metric is a column although only rank and frontier name it.
        let x = row["drive.min_tension"].as_f64().unwrap();
        assert_eq!(row[FEASIBLE], json!(x <= least), "{row}");
    }
    let f = &t["frontier"];
    assert_eq!(f["axis"], json!("drive.min_tension"));
    assert_eq!(f["metric"], json!(FEASIBLE));
    assert_eq!(f["tolerance"], json!(tol));
    let lines = f["lines"].as_array().unwrap();
    assert_eq!(lines.len(), 1);
    assert_eq!(lines[0]["fixed"], json!([null]));
    let crossings = lines[0]["crossings"].as_array().unwrap();
    assert_eq!(crossings.len(), 1, "{crossings:?}");
    let c = &crossings[0];
    let num = |k: &str| c[k].as_f64().unwrap();
    assert_eq!(
        (&c["from"], &c["to"], &c["converged"]),
        (&json!(true), &json!(false), &json!(true))
    );
    assert!(num("above") - num("below") <= tol, "{c}");
    assert!(
        num("below") <= least && least < num("above"),
        "F_min {least} in {c}"
    );
    // Against the dense grid: the estimate within the tolerance of its bracket.
    let estimate = num("estimate");
    assert!(
        a - tol <= estimate && estimate <= b + tol,
        "{estimate} vs [{a}, {b}]"
    );
    assert!(
        (estimate - least).abs() <= tol / 2.0,
        "{estimate} vs F_min {least}"
    );
    assert!(
        stderr.contains(&format!(
            "true -> false between {} and {}: drive.min_tension = {estimate}",
            num("below"),
            num("above")
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains("13 points (8 of the frontier): 13 succeeded, 0 failed"),
        "{stderr}"
    );
    // The ranking counts the frontier's feasible points too (all with the same peak force:
    // min_tension leaves the dynamics alone), ties by index.
    let ranked: Vec<u64> = t["ranking"]["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["index"].as_u64().unwrap())
        .collect();
    let feasible: Vec<u64> = (0..13u64)
        .filter(|&k| rows[k as usize][FEASIBLE] == json!(true))
        .collect();
    assert_eq!(ranked, feasible);

    // The plot: two panels (the numeric metrics), one mark per point in each, the
    // feasible ones filled, a frontier line in each.
    let doc = read_svg(&svg, "paper 18-bay under gravity: least drive tension");
    let count = |class: &str| count_class(&doc, class);
    assert_eq!(count("point"), 2 * 13);
    assert_eq!(count("point feasible"), 2 * feasible.len());
    assert_eq!(count("point infeasible"), 2 * (13 - feasible.len()));
    assert_eq!(count("frontier"), 2);

    // The CSV table: the kind column and the frontier's rows.
    let text = csv_table("coarse", &coarse);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        format!(
            "index,kind,drive.min_tension,summary.peak_driving_force.value,{LEAST_FORCE},\
             {FEASIBLE},status,error,warnings,job_id"
        )
    );
    assert_eq!(lines.len(), 14);
    assert!(lines[6].starts_with("5,frontier,150,"), "{}", lines[6]);
}

#[test]
fn a_line_without_a_flip_is_reported_and_a_two_axis_grid_is_a_heatmap() {
    // Without gravity the cable force starts at 0 N: no min_tension from 50 N up is
    // feasible, so that line has no flip; under gravity the flip is at F_min.
    let spec = json!({
        "name": "gravity x min tension",
        "base": loaded_job(),
        "axes": [{"path": "gravity[1]", "values": [0, 9.81]},
                 {"path": "drive.min_tension", "range": [50, 400], "steps": 8}],
        "metrics": ["summary.peak_driving_force.value"],
        "rank": {"minimize": "summary.peak_driving_force.value", "subject_to": [FEASIBLE]},
        "frontier": {"axis": "drive.min_tension", "metric": FEASIBLE, "tolerance": 1}
    });
    let svg = tmp("frontier-2d.svg");
    let (t, stderr) = table("heatmap", &spec, &["--plot", svg.to_str().unwrap()]);
    let lines = t["frontier"]["lines"].as_array().unwrap();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["fixed"], json!([0, null]));
    assert_eq!(lines[0]["crossings"], json!([]));
    assert_eq!(lines[1]["fixed"], json!([9.81, null]));
    let c = &lines[1]["crossings"][0];
    assert!(
        c["above"].as_f64().unwrap() - c["below"].as_f64().unwrap() <= 1.0,
        "{c}"
    );
    assert!(
        stderr.contains("gravity[1]=0: no flip on this line"),
        "{stderr}"
    );
    assert!(
        stderr.contains("gravity[1]=9.81: true -> false between "),
        "{stderr}"
    );
    // 50 N spacing to 1 N: 6 rounds, on the loaded line only.
    let rows = t["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 16 + 6);

    // The heatmap: a cell per grid point (not per frontier point), the feasible region
    // outlined (the loaded line's 50..150 N), one frontier crossing.
    let doc = read_svg(&svg, "gravity x min tension");
    assert_eq!(count_class(&doc, "cell"), 16);
    assert_eq!(count_class(&doc, "cell missing"), 0);
    assert_eq!(count_class(&doc, "outline"), 1);
    assert_eq!(count_class(&doc, "frontier-point"), 1);
    assert!(
        doc.descendants()
            .any(|n| n.attribute("id") == Some("colour-bar"))
    );

    // A Sobol' design over the same axes' ranges: a scatter, one mark per point.
    let sobol = json!({
        "name": "sobol",
        "base": loaded_job(),
        "axes": [{"path": "gravity[1]", "range": [0, 9.81]},
                 {"path": "motion.three_stage.duration", "range": [1000, 20000], "scale": "log"}],
        "design": {"sample": "sobol", "count": 8, "seed": 1},
        "metrics": ["summary.peak_driving_force.value", FEASIBLE]
    });
    let svg = tmp("sobol.svg");
    let (t, _) = table("sobol", &sobol, &["--plot", svg.to_str().unwrap()]);
    assert_eq!(t["rows"].as_array().unwrap().len(), 8);
    let doc = read_svg(&svg, "sobol");
    assert_eq!(count_class(&doc, "point"), 8);
    assert_eq!(count_class(&doc, "cell"), 0);
}

/// Width of a character of the plot's text at size 1, as the plot estimates it.
const CHAR_WIDTH: f64 = 0.62;

/// Reads an SVG file: XML whose root is an `svg` element with its size, the study's name
/// as the first text, every text inside the image, no number label ending in `.0`, and
/// fractional (unsnapped) coordinates in its lines.
pub(super) fn read_svg(path: &std::path::Path, title: &str) -> roxmltree::Document<'static> {
    let text: &'static str = Box::leak(std::fs::read_to_string(path).unwrap().into_boxed_str());
    let doc = roxmltree::Document::parse(text).unwrap();
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    assert_eq!(
        root.tag_name().namespace(),
        Some("http://www.w3.org/2000/svg")
    );
    let size = |k: &str| root.attribute(k).unwrap().parse::<f64>().unwrap();
    let (w, h) = (size("width"), size("height"));
    let texts: Vec<roxmltree::Node> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .collect();
    assert_eq!(texts[0].text(), Some(title));
    for t in &texts {
        let s = t.text().unwrap_or("");
        let num = |k: &str| t.attribute(k).unwrap().parse::<f64>().unwrap();
        let (x, y, size) = (num("x"), num("y"), num("font-size"));
        let width = s.chars().count() as f64 * size * CHAR_WIDTH;
        let (along, across) = match t.attribute("transform") {
            // Rotated by -90 degrees: the text runs up from (x, y).
            Some(_) => ((y - width / 2.0, y + width / 2.0), (x - size, x)),
            None => {
                let left = match t.attribute("text-anchor") {
                    Some("middle") => x - width / 2.0,
                    Some("end") => x - width,
                    _ => x,
                };
                ((left, left + width), (y - size, y))
            }
        };
        let (x_span, y_span) = if t.attribute("transform").is_some() {
            (across, along)
        } else {
            (along, across)
        };
        assert!(
            x_span.0 >= 0.0 && x_span.1 <= w,
            "{s:?} at x {x_span:?} in width {w}"
        );
        assert!(
            y_span.0 >= 0.0 && y_span.1 <= h,
            "{s:?} at y {y_span:?} in height {h}"
        );
        if s.parse::<f64>().is_ok() {
            assert!(!s.ends_with(".0"), "{s:?}");
        }
    }
    let geometry = [
        "points", "d", "x", "y", "cx", "cy", "x1", "y1", "width", "height",
    ];
    let fractional = doc
        .descendants()
        .filter(|n| n.is_element() && !n.has_tag_name("text"))
        .flat_map(|n| geometry.iter().filter_map(move |k| n.attribute(*k)))
        .flat_map(|p| p.split([' ', ',', 'M', 'L']))
        .filter_map(|c| c.parse::<f64>().ok())
        .any(|c| c.fract() != 0.0);
    assert!(fractional, "coordinates snapped to whole pixels");
    assert!(!text.contains("crispEdges"));
    doc
}

/// The number of elements whose class list starts with `class` (`point` counts `point
/// feasible` too).
fn count_class(doc: &roxmltree::Document, class: &str) -> usize {
    doc.descendants()
        .filter(|n| {
            n.attribute("class")
                .is_some_and(|c| c == class || c.starts_with(&format!("{class} ")))
        })
        .count()
}
