//! The plot of a run (`meshdeploy run --plot out.svg|out.png`): a row of panels per
//! quantity, each drawn against time (left) and against the scheduled deployment angle
//! `phi` in degrees (right), with one legend per row to the right of both.
//!
//! - The driving cable force with the feasibility threshold `min_tension`, the summary's
//!   infeasible intervals (`feasibility.infeasible_intervals`) shaded; with the actual
//!   motion also the actual force (0 while the cable is slack).
//! - The energies: of the predesigned motion, or with the actual motion those of the
//!   actual motion: `actual_kinetic_energy`, and the elastic and gravity energies at the
//!   actual angle (both depend on the angle alone; read off the predesigned series at
//!   `actual_phi`). Dissipation and drive work of the actual motion are not in the series,
//!   so they are not drawn then.
//! - With the actual motion, the scheduled and actual angles.
//!
//! The SVG is written by hand ([`super::svg`]): coordinates keep two decimals, a curve
//! keeps at most its lowest and highest point per pixel column (peaks survive), tick
//! labels are in shortest form, and every text lies inside the image. Marks carry classes
//! the tests read: `plot-area` (with its axes' ranges as `data-*`), `curve` (with its
//! series column as `data-column`), `infeasible`, `legend-box`, `title`. A PNG is the same
//! SVG rasterised with resvg at twice its size.

use std::path::Path;

use meshdeploy_engine::RunOutput;
use meshdeploy_engine::output::Interval;

use super::svg::{Area, Axis, Svg, escape, frame, legend};

/// Size of the image [px]: two columns of panels, then the legends.
const WIDTH: f64 = 1260.0;
const COLUMN: f64 = 500.0;
const LEGEND_LEFT: f64 = 2.0 * COLUMN + 24.0;
/// Height of a panel's plot area, and the room between two rows of panels [px].
const PANEL_HEIGHT: f64 = 250.0;
const GAP: f64 = 90.0;
/// A PNG's pixels per SVG pixel.
pub const PNG_SCALE: u32 = 2;

const BLUE: &str = "#1f77b4";
const ORANGE: &str = "#ff7f0e";
const GREEN: &str = "#2ca02c";
const RED: &str = "#d62728";
const PURPLE: &str = "#9467bd";
const BLACK: &str = "#000000";
const SHADE: &str = r##"fill="#d62728" fill-opacity="0.15""##;

/// The format of a plot, from its file's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Svg,
    Png,
}

impl Format {
    /// `.svg` or `.png` (any case); anything else is an error naming `--plot`.
    pub fn of(path: &Path) -> Result<Format, String> {
        let ext = path.extension().map(|e| e.to_string_lossy().to_lowercase());
        match ext.as_deref() {
            Some("svg") => Ok(Format::Svg),
            Some("png") => Ok(Format::Png),
            Some(other) => Err(format!(
                "--plot {}: the extension .{other} is neither .svg nor .png",
                path.display()
            )),
            None => Err(format!(
                "--plot {}: no extension; name a .svg or .png file",
                path.display()
            )),
        }
    }
}

/// The plot of a run as the bytes of `format`; `title` when the job has no name.
pub fn plot(out: &RunOutput, title: &str, format: Format) -> Result<Vec<u8>, String> {
    let svg = svg(out, title)?;
    match format {
        Format::Svg => Ok(svg.into_bytes()),
        Format::Png => png(&svg),
    }
}

/// Rasterises an SVG at [`PNG_SCALE`] times its size into PNG bytes.
pub fn png(svg: &str) -> Result<Vec<u8>, String> {
    use resvg::{tiny_skia, usvg};
    let fonts = usvg::FontdbResolver::new(|| {
        let mut db = usvg::fontdb::Database::new();
        db.load_system_fonts();
        // The SVG asks for `sans-serif`, which fontdb maps to Arial: where that is
        // missing, take a sans-serif face the system has.
        let family = |name: &str| {
            db.faces()
                .flat_map(|f| f.families.iter())
                .find(|(n, _)| n == name)
                .is_some()
        };
        let fallback = ["Arial", "DejaVu Sans", "Liberation Sans", "Noto Sans"]
            .into_iter()
            .find(|n| family(n))
            .map(str::to_string)
            .or_else(|| {
                let face = db.faces().next()?;
                Some(face.families.first()?.0.clone())
            });
        if let Some(name) = fallback {
            db.set_sans_serif_family(name);
        }
        db
    });
    let resolvers = usvg::Resolvers {
        font: &fonts,
        ..usvg::Resolvers::default()
    };
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default(), &resolvers)
        .map_err(|e| format!("rasterising the plot: {e}"))?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width() * PNG_SCALE, size.height() * PNG_SCALE)
        .ok_or("rasterising the plot: an empty image")?;
    let scale = PNG_SCALE as f32;
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(scale, scale),
        &mut pixmap.as_mut(),
    );
    pixmap
        .encode_png()
        .map_err(|e| format!("encoding the PNG: {e}"))
}

/// One curve of a panel: legend label, series column (or what it is computed from),
/// values at the run's samples, colour, dashed.
struct Curve {
    label: &'static str,
    column: &'static str,
    values: Vec<f64>,
    color: &'static str,
    dashed: bool,
}

/// One row of panels: caption, y-axis title, curves, intervals to shade.
struct Panel {
    caption: &'static str,
    y_title: &'static str,
    curves: Vec<Curve>,
    shaded: Vec<Interval>,
}

fn curve(
    label: &'static str,
    column: &'static str,
    values: Vec<f64>,
    color: &'static str,
) -> Curve {
    Curve {
        label,
        column,
        values,
        color,
        dashed: false,
    }
}

/// `values` (a function of the angle `phi`, non-decreasing) at the angles `at`, linearly
/// interpolated; `None` if `phi` decreases anywhere.
fn at_angles(phi: &[f64], values: &[f64], at: &[f64]) -> Option<Vec<f64>> {
    if phi.len() < 2 || phi.windows(2).any(|w| w[1] < w[0]) {
        return None;
    }
    let last = phi.len() - 1;
    Some(
        at.iter()
            .map(|&a| {
                let k = phi.partition_point(|p| *p <= a).clamp(1, last);
                let (p0, p1) = (phi[k - 1], phi[k]);
                let f = if p1 > p0 {
                    ((a - p0) / (p1 - p0)).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                values[k - 1] + f * (values[k] - values[k - 1])
            })
            .collect(),
    )
}

/// The rows of panels of a run.
fn panels(out: &RunOutput) -> Result<Vec<Panel>, String> {
    let s = &out.series;
    let col = |n: &str| {
        s.f64(n)
            .map(<[f64]>::to_vec)
            .ok_or_else(|| format!("series {n} missing"))
    };
    let feasibility = &out
        .summary
        .evaluated()
        .ok_or("no motion to plot: the plan found none")?
        .feasibility;
    let n = s.len();
    let mut force = vec![curve(
        "predesigned",
        "driving_force",
        col("driving_force")?,
        BLUE,
    )];
    let actual_phi = s.f64("actual_phi").map(<[f64]>::to_vec);
    if actual_phi.is_some() {
        force.push(curve(
            "actual (cable slack: 0)",
            "actual_driving_force",
            col("actual_driving_force")?,
            GREEN,
        ));
    }
    force.push(Curve {
        dashed: true,
        ..curve(
            "min tension",
            "min_tension",
            vec![feasibility.min_tension; n],
            RED,
        )
    });
    let mut rows = vec![Panel {
        caption: "Driving cable force",
        y_title: "force [N]",
        curves: force,
        shaded: feasibility.infeasible_intervals.clone(),
    }];
    let phi = col("phi")?;
    match &actual_phi {
        None => rows.push(Panel {
            caption: "Energies",
            y_title: "energy [J]",
            curves: vec![
                curve("kinetic", "kinetic_energy", col("kinetic_energy")?, RED),
                curve("elastic", "elastic_energy", col("elastic_energy")?, BLUE),
                curve("gravity", "gravity_energy", col("gravity_energy")?, GREEN),
                curve(
                    "dissipated",
                    "dissipated_energy",
                    col("dissipated_energy")?,
                    PURPLE,
                ),
                curve("drive work", "drive_work", col("drive_work")?, BLACK),
            ],
            shaded: Vec::new(),
        }),
        Some(actual) => {
            let mut curves = vec![curve(
                "kinetic",
                "actual_kinetic_energy",
                col("actual_kinetic_energy")?,
                RED,
            )];
            for (label, column, source, color) in [
                (
                    "elastic",
                    "elastic_energy@actual_phi",
                    "elastic_energy",
                    BLUE,
                ),
                (
                    "gravity",
                    "gravity_energy@actual_phi",
                    "gravity_energy",
                    GREEN,
                ),
            ] {
                if let Some(v) = at_angles(&phi, &col(source)?, actual) {
                    curves.push(curve(label, column, v, color));
                }
            }
            rows.push(Panel {
                caption: "Energies of the actual motion",
                y_title: "energy [J]",
                curves,
                shaded: Vec::new(),
            });
        }
    }
    if let Some(actual) = actual_phi {
        let deg = |v: &[f64]| v.iter().map(|x| x.to_degrees()).collect();
        rows.push(Panel {
            caption: "Deployment angle",
            y_title: "phi [deg]",
            curves: vec![
                curve("scheduled", "phi", deg(&phi), BLUE),
                curve("actual", "actual_phi", deg(&actual), ORANGE),
            ],
            shaded: Vec::new(),
        });
    }
    Ok(rows)
}

/// A curve's points in pixels, at most the lowest and the highest (in their order) of each
/// pixel column: what a line of one pixel can show, with every peak kept.
fn decimate(points: impl IntoIterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    let mut column: Option<(i64, usize, usize)> = None; // pixel column, min, max
    let mut run: Vec<(f64, f64)> = Vec::new();
    let flush = |run: &mut Vec<(f64, f64)>, c: Option<(i64, usize, usize)>, out: &mut Vec<_>| {
        if let Some((_, lo, hi)) = c {
            let (a, b) = (lo.min(hi), lo.max(hi));
            out.push(run[a]);
            if b != a {
                out.push(run[b]);
            }
        }
        run.clear();
    };
    for (x, y) in points {
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        let px = x.floor() as i64;
        match column {
            Some((c, _, _)) if c == px => {}
            _ => {
                flush(&mut run, column, &mut out);
                column = Some((px, 0, 0));
            }
        }
        run.push((x, y));
        if let Some((_, lo, hi)) = column.as_mut() {
            let k = run.len() - 1;
            // y grows downwards: the lowest value is the largest pixel y.
            if y > run[*lo].1 {
                *lo = k;
            }
            if y < run[*hi].1 {
                *hi = k;
            }
        }
    }
    flush(&mut run, column, &mut out);
    out
}

/// The dash attribute of a curve drawn dashed.
fn dash(dashed: bool) -> &'static str {
    if dashed {
        r#" stroke-dasharray="6 3""#
    } else {
        ""
    }
}

/// The legend's sample of a curve.
fn line_sample(color: &str, dashed: bool) -> String {
    format!(
        r#"<line x1="0" y1="0" x2="16" y2="0" stroke="{color}" stroke-width="2"{}/>"#,
        dash(dashed)
    )
}

/// Draws the run's plot; `title` when the job has no name.
pub fn svg(out: &RunOutput, title: &str) -> Result<String, String> {
    let rows = panels(out)?;
    let t = out.series.f64("t").ok_or("series t missing")?;
    let phi_deg: Vec<f64> = out
        .series
        .f64("phi")
        .ok_or("series phi missing")?
        .iter()
        .map(|p| p.to_degrees())
        .collect();
    let top = 76.0;
    let height = top + rows.len() as f64 * (PANEL_HEIGHT + GAP) - 10.0;
    let mut svg = Svg::new(WIDTH, height);
    for (r, row) in rows.iter().enumerate() {
        let row_top = top + r as f64 * (PANEL_HEIGHT + GAP);
        svg.text(COLUMN, row_top - 12.0, 15.0, "middle", 0.0, row.caption);
        let mut y = Axis::new(
            row.curves.iter().flat_map(|c| c.values.iter().copied()),
            false,
            0.05,
        );
        let y_width = y.label_width();
        (y.p0, y.p1) = (row_top + PANEL_HEIGHT, row_top);
        for (c, (xs, x_name, x_title)) in [
            (t, "t", "t [s]"),
            (phi_deg.as_slice(), "phi", "scheduled angle phi [deg]"),
        ]
        .into_iter()
        .enumerate()
        {
            let left = c as f64 * COLUMN;
            let area = Area {
                left: left + 40.0 + y_width + 14.0,
                top: row_top,
                right: left + COLUMN - 24.0,
                bottom: row_top + PANEL_HEIGHT,
            };
            let mut x = Axis::new(xs.iter().copied(), false, 0.0);
            (x.p0, x.p1) = (area.left, area.right);
            svg.raw(&format!(
                r#"<rect class="plot-area" x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="none" stroke="none" data-panel="{}" data-x="{x_name}" data-x-lo="{}" data-x-hi="{}" data-y-lo="{}" data-y-hi="{}"/>"#,
                area.left,
                area.top,
                area.right - area.left,
                area.bottom - area.top,
                escape(row.caption),
                x.lo,
                x.hi,
                y.lo,
                y.hi
            ));
            for i in &row.shaded {
                let (a, b) = if c == 0 {
                    (i.t_start, i.t_end)
                } else {
                    (i.phi_start.to_degrees(), i.phi_end.to_degrees())
                };
                let (a, b) = (
                    x.at(a).clamp(area.left, area.right),
                    x.at(b).clamp(area.left, area.right),
                );
                svg.raw(&format!(
                    r#"<rect class="infeasible" x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" {SHADE} data-x="{x_name}" data-t-start="{}" data-t-end="{}"/>"#,
                    a.min(b),
                    area.top,
                    (b - a).abs(),
                    area.bottom - area.top,
                    i.t_start,
                    i.t_end
                ));
            }
            for curve in &row.curves {
                let points = decimate(
                    xs.iter()
                        .zip(&curve.values)
                        .map(|(a, b)| (x.at(*a), y.at(*b))),
                );
                svg.polyline(
                    &points,
                    &format!(
                        r#"class="curve" data-column="{}" data-x="{x_name}" stroke="{}" stroke-width="1.5" stroke-linejoin="round"{}"#,
                        curve.column,
                        curve.color,
                        dash(curve.dashed)
                    ),
                );
            }
            frame(&mut svg, area, &x, &y, x_title, row.y_title);
        }
        let mut entries: Vec<(String, String)> = row
            .curves
            .iter()
            .map(|c| (line_sample(c.color, c.dashed), c.label.to_string()))
            .collect();
        if !row.shaded.is_empty() {
            entries.push((
                format!(r#"<rect x="0" y="-6" width="16" height="12" {SHADE}/>"#),
                "infeasible (< min tension)".to_string(),
            ));
        }
        let entries: Vec<(&str, String)> = entries
            .iter()
            .map(|(s, t)| (s.as_str(), t.clone()))
            .collect();
        let covered = legend(&mut svg, LEGEND_LEFT + 8.0, row_top + 16.0, &entries);
        svg.raw(&format!(
            r##"<rect class="legend-box" x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="none" stroke="#999999" stroke-width="0.8"/>"##,
            covered.left - 8.0,
            covered.top - 4.0,
            covered.right - covered.left + 16.0,
            covered.bottom - covered.top + 8.0
        ));
    }
    let name = out.summary.name.as_deref().unwrap_or(title);
    Ok(svg.finish(name))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_each_columns_extremes_in_order() {
        let points = [
            (0.1, 5.0),
            (0.5, 9.0),
            (0.7, 1.0),
            (0.9, 4.0),
            (1.2, 3.0),
            (2.5, f64::NAN),
            (3.0, 2.0),
        ];
        assert_eq!(
            decimate(points),
            [(0.5, 9.0), (0.7, 1.0), (1.2, 3.0), (3.0, 2.0)]
        );
    }

    #[test]
    fn values_of_the_angle_are_read_at_other_angles() {
        let phi = [0.0, 1.0, 2.0];
        let e = [0.0, 10.0, 30.0];
        assert_eq!(
            at_angles(&phi, &e, &[0.5, 1.5, 2.0, -1.0]).unwrap(),
            [5.0, 20.0, 30.0, 0.0]
        );
        assert!(at_angles(&[0.0, 2.0, 1.0], &e, &[0.5]).is_none());
    }

    #[test]
    fn the_extension_chooses_the_format() {
        assert_eq!(Format::of(Path::new("a/b.svg")), Ok(Format::Svg));
        assert_eq!(Format::of(Path::new("b.PNG")), Ok(Format::Png));
        let e = Format::of(Path::new("b.pdf")).unwrap_err();
        assert!(e.contains("--plot") && e.contains(".pdf"), "{e}");
        assert!(Format::of(Path::new("b")).unwrap_err().contains("--plot"));
    }
}
