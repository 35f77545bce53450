//! `meshdeploy run --plot` (SVG and PNG) and `--format csv`: the plot's layout, its
//! numbers against the run's own output, and the CSV's header and values.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use super::study::read_svg;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshdeploy"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("meshdeploy-cli-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// An example job, edited, written as `name.json`.
fn job(example: &str, name: &str, edit: impl FnOnce(&mut Value)) -> PathBuf {
    let path = format!("{}/examples/{example}", env!("CARGO_MANIFEST_DIR"));
    let mut j: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut j);
    let file = tmp(&format!("{name}.json"));
    std::fs::write(&file, j.to_string()).unwrap();
    file
}

/// Runs `job` with `--plot plot`; its JSON output.
fn run_plot(job: &Path, plot: &Path) -> Value {
    let out = plot.with_extension("out.json");
    let o = bin()
        .args(["run", "-q"])
        .arg(job)
        .arg("--out")
        .arg(&out)
        .arg("--plot")
        .arg(plot)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

fn num(n: &roxmltree::Node, k: &str) -> f64 {
    n.attribute(k)
        .unwrap_or_else(|| panic!("no {k}"))
        .parse()
        .unwrap()
}

fn class<'a>(
    doc: &'a roxmltree::Document<'a>,
    class: &'a str,
) -> impl Iterator<Item = roxmltree::Node<'a, 'a>> + 'a {
    doc.descendants()
        .filter(move |n| n.attribute("class") == Some(class))
}

/// A plot area: its rectangle and its axes' data ranges.
struct PlotArea {
    panel: String,
    x_name: String,
    left: f64,
    top: f64,
    right: f64,
    bottom: f64,
    x: (f64, f64),
    y: (f64, f64),
}

impl PlotArea {
    fn px(&self, x: f64) -> f64 {
        self.left + (x - self.x.0) / (self.x.1 - self.x.0) * (self.right - self.left)
    }
    fn py(&self, y: f64) -> f64 {
        self.bottom - (y - self.y.0) / (self.y.1 - self.y.0) * (self.bottom - self.top)
    }
}

fn areas(doc: &roxmltree::Document) -> Vec<PlotArea> {
    class(doc, "plot-area")
        .map(|n| PlotArea {
            panel: n.attribute("data-panel").unwrap().into(),
            x_name: n.attribute("data-x").unwrap().into(),
            left: num(&n, "x"),
            top: num(&n, "y"),
            right: num(&n, "x") + num(&n, "width"),
            bottom: num(&n, "y") + num(&n, "height"),
            x: (num(&n, "data-x-lo"), num(&n, "data-x-hi")),
            y: (num(&n, "data-y-lo"), num(&n, "data-y-hi")),
        })
        .collect()
}

/// The points of a curve (`data-column`, `data-x`).
fn curve(doc: &roxmltree::Document, column: &str, x: &str) -> Vec<(f64, f64)> {
    let n = class(doc, "curve")
        .find(|n| n.attribute("data-column") == Some(column) && n.attribute("data-x") == Some(x))
        .unwrap_or_else(|| panic!("no curve {column} against {x}"));
    n.attribute("points")
        .unwrap()
        .split(' ')
        .map(|p| {
            let (a, b) = p.split_once(',').unwrap();
            (a.parse().unwrap(), b.parse().unwrap())
        })
        .collect()
}

fn column(out: &Value, name: &str) -> Vec<f64> {
    out["series"][name]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

fn extent(v: impl IntoIterator<Item = f64>) -> (f64, f64) {
    v.into_iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        })
}

/// That a curve's lowest and highest points are the values' extremes through the axis.
fn assert_extent(area: &PlotArea, drawn: &[(f64, f64)], values: impl IntoIterator<Item = f64>) {
    let (lo, hi) = extent(values);
    let (top, bottom) = extent(drawn.iter().map(|p| p.1));
    assert!((top - area.py(hi)).abs() < 0.01, "{top} vs {}", area.py(hi));
    assert!(
        (bottom - area.py(lo)).abs() < 0.01,
        "{bottom} vs {}",
        area.py(lo)
    );
}

#[test]
fn a_run_plot_is_unsnapped_titled_and_its_legends_stay_outside() {
    let file = job("paper-18-bay.json", "paper", |j| {
        j["samples"] = 4001.into();
    });
    let svg = tmp("paper.svg");
    let out = run_plot(&file, &svg);
    // The title is the job's name; every text inside the image; no `.0` labels; unsnapped.
    let doc = read_svg(&svg, "paper 18-bay, 10000 s (Sect. 4.1, Fig. 8)");
    let labels: Vec<&str> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text())
        .collect();
    assert!(labels.contains(&"10000"), "{labels:?}");
    assert!(
        labels.contains(&"80"),
        "the angle axis runs from 1 to 90 deg: {labels:?}"
    );
    // Two rows (force, energies), each against t and against phi.
    let areas = areas(&doc);
    let panels: Vec<(&str, &str)> = areas
        .iter()
        .map(|a| (a.panel.as_str(), a.x_name.as_str()))
        .collect();
    assert_eq!(
        panels,
        [
            ("Driving cable force", "t"),
            ("Driving cable force", "phi"),
            ("Energies", "t"),
            ("Energies", "phi")
        ]
    );
    let boxes: Vec<(f64, f64, f64, f64)> = class(&doc, "legend-box")
        .map(|n| {
            let (x, y) = (num(&n, "x"), num(&n, "y"));
            (x, y, x + num(&n, "width"), y + num(&n, "height"))
        })
        .collect();
    assert_eq!(boxes.len(), 2);
    let width = num(&doc.root_element(), "width");
    for b in &boxes {
        assert!(b.2 <= width, "legend {b:?} beyond the image");
        for a in &areas {
            let apart = b.0 >= a.right || b.2 <= a.left || b.1 >= a.bottom || b.3 <= a.top;
            assert!(apart, "legend {b:?} over the plot area of {}", a.panel);
        }
    }
    // 4001 samples over fewer than 460 pixels: at most 2 points a pixel column, and the
    // peak of the force survives, where the axis puts it.
    let force = curve(&doc, "driving_force", "t");
    let a = &areas[0];
    assert!(
        force.len() <= 2 * (a.right - a.left).ceil() as usize + 2,
        "{}",
        force.len()
    );
    assert_extent(a, &force, column(&out, "driving_force"));
    // No actual motion: the predesigned energies.
    curve(&doc, "kinetic_energy", "phi");
    assert_eq!(class(&doc, "infeasible").count(), 0);
}

#[test]
fn infeasible_intervals_are_shaded_where_the_summary_puts_them() {
    // The paper's force dips to its least around the middle of the motion; a threshold
    // above it makes that stretch infeasible.
    let file = job("paper-18-bay.json", "threshold", |j| {
        j["samples"] = 2001.into();
        j["drive"]["min_tension"] = 40.into();
        j.as_object_mut().unwrap().remove("name");
    });
    let svg = tmp("threshold.svg");
    let out = run_plot(&file, &svg);
    let intervals = out["summary"]["feasibility"]["infeasible_intervals"]
        .as_array()
        .unwrap()
        .clone();
    let force = column(&out, "driving_force");
    assert!(
        !intervals.is_empty(),
        "no infeasible interval; the force spans {:?}",
        extent(force)
    );
    // Without a name, the title is the job file's stem.
    let doc = read_svg(&svg, "threshold");
    let areas = areas(&doc);
    let shaded: Vec<roxmltree::Node> = class(&doc, "infeasible").collect();
    assert_eq!(shaded.len(), 2 * intervals.len(), "against t and phi");
    for (x_name, start, end, to_x) in [
        ("t", "t_start", "t_end", 1.0),
        ("phi", "phi_start", "phi_end", 180.0 / std::f64::consts::PI),
    ] {
        let area = areas
            .iter()
            .find(|a| a.panel == "Driving cable force" && a.x_name == x_name)
            .unwrap();
        let rects: Vec<&roxmltree::Node> = shaded
            .iter()
            .filter(|n| n.attribute("data-x") == Some(x_name))
            .collect();
        for (i, r) in intervals.iter().zip(rects) {
            let a = area.px(i[start].as_f64().unwrap() * to_x);
            let b = area.px(i[end].as_f64().unwrap() * to_x);
            let (x0, x1) = (num(r, "x"), num(r, "x") + num(r, "width"));
            assert!(
                (x0 - a).abs() < 1.0 && (x1 - b).abs() < 1.0,
                "{x0}..{x1} vs {a}..{b}"
            );
            assert!(num(r, "y") >= area.top && num(r, "y") + num(r, "height") <= area.bottom);
        }
    }
}

#[test]
fn the_actual_motion_plots_its_own_energies_and_angles() {
    let file = job("paper-18-bay-gravity.json", "gravity", |j| {
        j["samples"] = 1001.into();
    });
    let svg = tmp("gravity.svg");
    let out = run_plot(&file, &svg);
    let doc = read_svg(&svg, out["summary"]["name"].as_str().unwrap());
    let areas = areas(&doc);
    let energies = areas
        .iter()
        .find(|a| a.panel == "Energies of the actual motion" && a.x_name == "t")
        .unwrap();
    // The kinetic energy drawn is the actual one, not the predesigned one.
    assert!(class(&doc, "curve").all(|n| n.attribute("data-column") != Some("kinetic_energy")));
    let drawn = curve(&doc, "actual_kinetic_energy", "t");
    let actual = column(&out, "actual_kinetic_energy");
    assert_extent(energies, &drawn, actual.iter().copied());
    let planned = extent(column(&out, "kinetic_energy"));
    assert_ne!(
        planned,
        extent(actual),
        "the two kinetic energies differ here"
    );
    // The angle row, against t and against phi, with the actual angle in degrees.
    let angle: Vec<&str> = areas
        .iter()
        .filter(|a| a.panel == "Deployment angle")
        .map(|a| a.x_name.as_str())
        .collect();
    assert_eq!(angle, ["t", "phi"]);
    let area = areas
        .iter()
        .find(|a| a.panel == "Deployment angle" && a.x_name == "phi")
        .unwrap();
    let actual_phi = column(&out, "actual_phi").into_iter().map(f64::to_degrees);
    assert_extent(area, &curve(&doc, "actual_phi", "phi"), actual_phi);
}

#[test]
fn a_png_plot_is_the_svg_rasterised_at_twice_its_size() {
    let file = job("paper-18-bay.json", "raster", |j| {
        j["samples"] = 201.into();
    });
    let svg = tmp("raster.svg");
    let png = tmp("raster.png");
    run_plot(&file, &svg);
    run_plot(&file, &png);
    let doc = read_svg(&svg, "paper 18-bay, 10000 s (Sect. 4.1, Fig. 8)");
    let (w, h) = (
        num(&doc.root_element(), "width"),
        num(&doc.root_element(), "height"),
    );
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |k: usize| u32::from_be_bytes(bytes[k..k + 4].try_into().unwrap());
    assert_eq!((f64::from(be(16)), f64::from(be(20))), (2.0 * w, 2.0 * h));
    // Not blank: a compressed white page of this size would be a few kB.
    assert!(bytes.len() > 20_000, "{} bytes", bytes.len());
}

#[test]
fn a_plot_of_another_extension_is_refused_before_running() {
    let file = job("paper-18-bay.json", "pdf", |_| {});
    let pdf = tmp("plot.pdf");
    let o = bin()
        .args(["run", "-q"])
        .arg(&file)
        .arg("--plot")
        .arg(&pdf)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("--plot") && stderr.contains(".pdf"),
        "{stderr}"
    );
    assert!(o.stdout.is_empty() && !pdf.exists());
}

#[test]
fn the_csv_carries_units_and_round_trips_its_values() {
    let file = job("paper-18-bay-gravity.json", "csv", |j| {
        j["samples"] = 301.into();
    });
    let json = bin().args(["run", "-q"]).arg(&file).output().unwrap();
    assert!(json.status.success());
    let out: Value = serde_json::from_slice(&json.stdout).unwrap();
    let csv = bin()
        .args(["run", "-q", "--format", "csv"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(csv.status.success());
    let text = String::from_utf8(csv.stdout).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header,
        [
            "t [s]",
            "phi [rad]",
            "phi_dot [rad/s]",
            "phi_ddot [rad/s^2]",
            "kinetic_energy [J]",
            "elastic_energy [J]",
            "gravity_energy [J]",
            "dissipated_energy [J]",
            "drive_work [J]",
            "generalized_moment [N m]",
            "driving_force [N]",
            "cable_payout [m]",
            "cable_speed [m/s]",
            "feasible",
            "actual_phi [rad]",
            "actual_phi_dot [rad/s]",
            "actual_lead [rad]",
            "actual_driving_force [N]",
            "actual_kinetic_energy [J]",
            "cable_slack",
            "latched"
        ]
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 301);
    // Every number is the JSON's to the bit, in shortest form: `10000`, not `10000.0`.
    for (k, name) in header.iter().enumerate() {
        let name = name.split(' ').next().unwrap();
        if name == "feasible" || name == "cable_slack" || name == "latched" {
            continue;
        }
        let values = column(&out, name);
        for (row, v) in rows.iter().zip(&values) {
            assert_eq!(
                row[k].parse::<f64>().unwrap().to_bits(),
                v.to_bits(),
                "{name}"
            );
            assert!(!row[k].ends_with(".0"), "{name}: {}", row[k]);
        }
    }
    assert_eq!(rows[300][0], "10000");
}
