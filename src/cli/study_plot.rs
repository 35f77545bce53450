//! An SVG map of a design study (`meshdeploy study --plot map.svg`).
//!
//! - One axis: one panel per numeric metric, the metric over the axis (grid and frontier
//!   points joined by a line in axis order); feasible points filled, infeasible ones
//!   (a `rank.subject_to` metric not `true`) hollow red, failed points as red crosses on
//!   the panel's floor; the frontier's crossings as dashed verticals.
//! - Two axes: a grid is a heatmap of the first numeric metric (one cell per grid point,
//!   spanning halfway to its neighbours; failed cells grey) with a colour bar, the feasible
//!   region outlined and the frontier's crossings joined line by line; a sampled design is
//!   a scatter of points coloured the same way.
//!
//! The SVG is written directly rather than through plotters, whose backend rounds every
//! coordinate to a whole pixel: here coordinates keep two decimals, so lines and cell edges
//! are antialiased as drawn. Every mark carries a class (`point feasible`, `point
//! infeasible`, `point failed`, `cell`, `cell missing`, `outline`, `frontier`), which the
//! tests count. Feasibility is the ranking's `subject_to` (all `true`); a study that has
//! none but has a frontier takes the frontier's metric; one with neither counts every
//! succeeded point feasible.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;

use super::svg::{Area, Axis, FONT, Svg, frame, legend};

use meshdeploy_engine::study::{Design, FrontierLine, PointKind, Row, Scale, StudySpec};

/// Size of the image [px].
const WIDTH: f64 = 960.0;
/// Height of one panel of a one-axis map, and of a two-axis map's plot area [px].
const PANEL_HEIGHT: f64 = 300.0;

const FEASIBLE: &str = "#1f77b4";
const INFEASIBLE: &str = "#d62728";
const MISSING: &str = "#bbbbbb";
const FRONTIER: &str = "#000000";

/// Draws the study to `path` as SVG (written atomically).
pub fn plot_study(
    spec: &StudySpec,
    rows: &[Row],
    frontier: Option<&[FrontierLine]>,
    path: &Path,
) -> Result<(), String> {
    let svg = study_svg(spec, rows, frontier)?;
    super::write_atomically(path, svg.as_bytes()).map_err(|e| e.to_string())
}

/// The SVG text of the study's map.
pub fn study_svg(
    spec: &StudySpec,
    rows: &[Row],
    frontier: Option<&[FrontierLine]>,
) -> Result<String, String> {
    let map = Map::new(spec, rows, frontier);
    match spec.axes.len() {
        1 => map.one_axis(),
        2 => map.two_axes(),
        n => Err(format!(
            "--plot draws a study of one or two axes; this one has {n}"
        )),
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mark {
    Feasible,
    Infeasible,
    Failed,
}

/// A point's mark: a filled circle (feasible), a hollow circle (infeasible), a cross
/// (failed).
fn draw_mark(svg: &mut Svg, x: f64, y: f64, kind: Mark, fill: &str) {
    match kind {
        Mark::Feasible => svg.raw(&format!(
            r#"<circle class="point feasible" cx="{x:.2}" cy="{y:.2}" r="4" fill="{fill}" stroke="{FEASIBLE}" stroke-width="1"/>"#
        )),
        Mark::Infeasible => svg.raw(&format!(
            r#"<circle class="point infeasible" cx="{x:.2}" cy="{y:.2}" r="4" fill="{fill}" stroke="{INFEASIBLE}" stroke-width="1.8"/>"#
        )),
        Mark::Failed => {
            let r = 4.0;
            svg.raw(&format!(
                r#"<path class="point failed" d="M{:.2},{:.2}L{:.2},{:.2}M{:.2},{:.2}L{:.2},{:.2}" stroke="{INFEASIBLE}" stroke-width="1.8"/>"#,
                x - r,
                y - r,
                x + r,
                y + r,
                x - r,
                y + r,
                x + r,
                y - r
            ));
        }
    }
}

const LEGEND_FEASIBLE: &str =
    r##"<circle cx="8" cy="0" r="4" fill="#1f77b4" stroke="#1f77b4" stroke-width="1"/>"##;
const LEGEND_INFEASIBLE: &str =
    r##"<circle cx="8" cy="0" r="4" fill="white" stroke="#d62728" stroke-width="1.8"/>"##;
const LEGEND_FAILED: &str =
    r##"<path d="M4,-4L12,4M4,4L12,-4" stroke="#d62728" stroke-width="1.8"/>"##;
const LEGEND_FRONTIER: &str = r##"<line x1="0" y1="0" x2="16" y2="0" stroke="#000000" stroke-width="2" stroke-dasharray="5 3"/>"##;
const LEGEND_OUTLINE: &str = r##"<rect x="1" y="-6" width="14" height="12" fill="none" stroke="#ffffff" stroke-width="2.5"/><rect x="1" y="-6" width="14" height="12" fill="none" stroke="#000000" stroke-width="1"/>"##;
const LEGEND_MISSING: &str = r##"<rect x="1" y="-6" width="14" height="12" fill="#bbbbbb"/>"##;

/// A colour of the viridis map at t in [0, 1].
fn viridis(t: f64) -> String {
    const STOPS: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (71.0, 44.0, 122.0),
        (59.0, 81.0, 139.0),
        (44.0, 113.0, 142.0),
        (33.0, 144.0, 141.0),
        (39.0, 173.0, 129.0),
        (92.0, 200.0, 99.0),
        (170.0, 220.0, 50.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let k = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let c = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    format!("#{:02x}{:02x}{:02x}", c(a.0, b.0), c(a.1, b.1), c(a.2, b.2))
}

/// The study and its rows, read for drawing.
struct Map<'a> {
    spec: &'a StudySpec,
    rows: &'a [Row],
    frontier: Option<&'a [FrontierLine]>,
    columns: Vec<String>,
}

impl<'a> Map<'a> {
    fn new(spec: &'a StudySpec, rows: &'a [Row], frontier: Option<&'a [FrontierLine]>) -> Self {
        Map {
            spec,
            rows,
            frontier,
            columns: spec.columns(),
        }
    }

    fn title(&self) -> String {
        self.spec
            .name
            .clone()
            .unwrap_or_else(|| "design study".to_string())
    }

    /// The metrics whose succeeded values are numbers (at least one, none of another
    /// kind), in column order.
    fn numeric_metrics(&self) -> Vec<usize> {
        (0..self.columns.len())
            .filter(|&i| {
                let values: Vec<&Value> = self
                    .rows
                    .iter()
                    .filter(|r| r.succeeded())
                    .filter_map(|r| r.metrics.get(i))
                    .filter(|v| !v.is_null())
                    .collect();
                !values.is_empty() && values.iter().all(|v| v.is_number())
            })
            .collect()
    }

    /// Column `m` of each row, a number where the row succeeded with one.
    fn metric_values(&self, m: usize) -> Vec<Option<f64>> {
        self.rows
            .iter()
            .map(|r| {
                r.metrics
                    .get(m)
                    .and_then(Value::as_f64)
                    .filter(|_| r.succeeded())
            })
            .collect()
    }

    /// Whether a row is feasible (see the module's doc).
    fn feasible(&self, row: &Row) -> bool {
        row.succeeded()
            && self.spec.feasible_when().iter().all(|m| {
                self.columns
                    .iter()
                    .position(|c| c == m)
                    .and_then(|i| row.metrics.get(i))
                    == Some(&Value::Bool(true))
            })
    }

    fn mark(&self, row: &Row) -> Mark {
        if !row.succeeded() {
            Mark::Failed
        } else if self.feasible(row) {
            Mark::Feasible
        } else {
            Mark::Infeasible
        }
    }

    /// Whether axis `i` is drawn on a log scale: a log range.
    fn log_axis(&self, i: usize) -> bool {
        let a = &self.spec.axes[i];
        a.range.is_some() && a.scale == Scale::Log
    }

    /// The numeric value of axis `i` of a row.
    fn axis_value(&self, row: &Row, i: usize) -> Result<f64, String> {
        row.values.get(i).and_then(Value::as_f64).ok_or_else(|| {
            format!(
                "--plot draws numeric axes; {} has the value {}",
                self.spec.axes[i].path,
                row.values.get(i).unwrap_or(&Value::Null)
            )
        })
    }

    /// The frontier's crossings as (x, y) data points of a two-axis map (axis 0 across,
    /// axis 1 up), grouped by crossing number along each line.
    fn frontier_paths(&self) -> Vec<Vec<(f64, f64)>> {
        let (Some(f), Some(lines)) = (&self.spec.frontier, self.frontier) else {
            return Vec::new();
        };
        let Some(axis) = self.spec.axes.iter().position(|a| a.path == f.axis) else {
            return Vec::new();
        };
        let most = lines.iter().map(|l| l.crossings.len()).max().unwrap_or(0);
        (0..most)
            .map(|k| {
                lines
                    .iter()
                    .filter_map(|line| {
                        let c = line.crossings.get(k)?;
                        let other = line.fixed.get(1 - axis)?.as_f64()?;
                        Some(if axis == 0 {
                            (c.estimate, other)
                        } else {
                            (other, c.estimate)
                        })
                    })
                    .collect()
            })
            .collect()
    }

    /// One axis: a panel per numeric metric.
    fn one_axis(&self) -> Result<String, String> {
        let metrics = self.numeric_metrics();
        if metrics.is_empty() {
            return Err("--plot: the study has no numeric metric to draw".into());
        }
        let xs: Vec<f64> = self
            .rows
            .iter()
            .map(|r| self.axis_value(r, 0))
            .collect::<Result<_, _>>()?;
        let top = 50.0;
        let gap = 70.0;
        let height = top + metrics.len() as f64 * (PANEL_HEIGHT + gap) + 10.0;
        let mut svg = Svg::new(WIDTH, height);
        let crossings: Vec<f64> = self
            .frontier
            .unwrap_or_default()
            .iter()
            .flat_map(|l| l.crossings.iter().map(|c| c.estimate))
            .collect();
        let legend_width = 170.0;
        for (p, &m) in metrics.iter().enumerate() {
            let ys = self.metric_values(m);
            let mut y = Axis::new(ys.iter().flatten().copied(), false, 0.08);
            let y_width = y.label_width();
            let panel_top = top + p as f64 * (PANEL_HEIGHT + gap);
            let area = Area {
                left: 40.0 + y_width + 14.0,
                top: panel_top,
                right: WIDTH - legend_width - 30.0,
                bottom: panel_top + PANEL_HEIGHT,
            };
            let mut x = Axis::new(xs.iter().copied(), self.log_axis(0), 0.04);
            x.p0 = area.left;
            x.p1 = area.right;
            y.p0 = area.bottom;
            y.p1 = area.top;
            frame(
                &mut svg,
                area,
                &x,
                &y,
                &self.spec.axes[0].path,
                &self.columns[m],
            );
            for c in &crossings {
                svg.line(
                    (x.at(*c), area.top),
                    (x.at(*c), area.bottom),
                    &format!(
                        r#"class="frontier" stroke="{FRONTIER}" stroke-width="1.5" stroke-dasharray="5 3""#
                    ),
                );
            }
            let mut curve: Vec<(f64, f64)> = xs
                .iter()
                .zip(&ys)
                .filter_map(|(x, y)| Some((*x, (*y)?)))
                .collect();
            curve.sort_by(|a, b| a.0.total_cmp(&b.0));
            let curve: Vec<(f64, f64)> = curve.iter().map(|(a, b)| (x.at(*a), y.at(*b))).collect();
            svg.polyline(&curve, r##"stroke="#7f7f7f" stroke-width="1.2""##);
            let mut drawn = Vec::new();
            for ((row, px), py) in self.rows.iter().zip(&xs).zip(&ys) {
                let mark = self.mark(row);
                let (fill, py) = match (mark, py) {
                    (Mark::Feasible, Some(v)) => (FEASIBLE, y.at(*v)),
                    (Mark::Infeasible, Some(v)) => ("white", y.at(*v)),
                    _ => ("none", area.bottom),
                };
                let mark = if py == area.bottom && mark != Mark::Failed {
                    // A succeeded point without a value of this metric.
                    Mark::Failed
                } else {
                    mark
                };
                draw_mark(&mut svg, x.at(*px), py, mark, fill);
                drawn.push(mark);
            }
            let mut entries = mark_entries(&drawn, "failed (no value)");
            if !crossings.is_empty() {
                entries.push((LEGEND_FRONTIER, "frontier".to_string()));
            }
            legend(&mut svg, area.right + 20.0, area.top + 10.0, &entries);
        }
        Ok(svg.finish(&self.title()))
    }

    /// Two axes: a heatmap of a grid, a scatter of a sampled design.
    fn two_axes(&self) -> Result<String, String> {
        let metric = *self
            .numeric_metrics()
            .first()
            .ok_or("--plot: the study has no numeric metric to draw")?;
        let points: Vec<(f64, f64)> = self
            .rows
            .iter()
            .map(|r| Ok((self.axis_value(r, 0)?, self.axis_value(r, 1)?)))
            .collect::<Result<_, String>>()?;
        let values = self.metric_values(metric);
        let (lo, hi) = values
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
        let colour = |v: f64| viridis(if hi > lo { (v - lo) / (hi - lo) } else { 0.5 });
        let grid = self.spec.design().ok() == Some(Design::Grid);

        let mut bar = Axis::new([lo, hi], false, 0.0);
        let bar_labels = bar.ticks();
        let bar_width = bar.label_width();
        let legend_width = 150.0;
        let top = 50.0;
        let x_pad = if grid { 0.0 } else { 0.04 };
        let mut x = Axis::new(points.iter().map(|p| p.0), self.log_axis(0), x_pad);
        let mut y = Axis::new(points.iter().map(|p| p.1), self.log_axis(1), x_pad);
        if grid {
            // The cells span halfway to their neighbours; the outer ones as far again.
            (x.lo, x.hi) = outer_edges(&self.spec.axis_values(0), x.log);
            (y.lo, y.hi) = outer_edges(&self.spec.axis_values(1), y.log);
        }
        let y_width = y.label_width();
        let area = Area {
            left: 40.0 + y_width + 14.0,
            top,
            right: WIDTH - legend_width - bar_width - 90.0,
            bottom: top + 1.4 * PANEL_HEIGHT,
        };
        (x.p0, x.p1, y.p0, y.p1) = (area.left, area.right, area.bottom, area.top);
        let mut svg = Svg::new(WIDTH, area.bottom + 60.0);

        let (mut outlined, mut missing) = (false, false);
        if grid {
            let xe = cell_edges(&self.spec.axis_values(0), x.log);
            let ye = cell_edges(&self.spec.axis_values(1), y.log);
            let ny = ye.len() - 1;
            let grid_rows: Vec<(usize, &Row)> = self
                .rows
                .iter()
                .enumerate()
                .filter(|(_, r)| r.kind == PointKind::Grid)
                .collect();
            let mut feasible = vec![false; grid_rows.len()];
            for (k, (at, row)) in grid_rows.iter().enumerate() {
                let (i, j) = (k / ny, k % ny);
                let (x0, x1) = (x.at(xe[i]), x.at(xe[i + 1]));
                let (y0, y1) = (y.at(ye[j + 1]), y.at(ye[j]));
                let (class, fill) = match values[*at] {
                    Some(v) => ("cell", colour(v)),
                    None => {
                        missing = true;
                        ("cell missing", MISSING.to_string())
                    }
                };
                svg.raw(&format!(
                    r#"<rect class="{class}" x="{x0:.2}" y="{y0:.2}" width="{:.2}" height="{:.2}" fill="{fill}" stroke="{fill}" stroke-width="0.5"/>"#,
                    x1 - x0,
                    y1 - y0
                ));
                feasible[k] = self.feasible(row);
            }
            if feasible.len() == (xe.len() - 1) * ny {
                outlined = outline(&mut svg, &feasible, ny, &xe, &ye, &x, &y);
            }
        }
        for (k, path) in self.frontier_paths().into_iter().enumerate() {
            let pixels: Vec<(f64, f64)> = path.iter().map(|(a, b)| (x.at(*a), y.at(*b))).collect();
            let style = format!(
                r#"class="frontier" stroke="{FRONTIER}" stroke-width="2" stroke-dasharray="5 3" data-crossing="{k}""#
            );
            svg.polyline(&pixels, &style);
            for (px, py) in &pixels {
                svg.raw(&format!(
                    r#"<circle class="frontier-point" cx="{px:.2}" cy="{py:.2}" r="3" fill="{FRONTIER}"/>"#
                ));
            }
        }
        let mut drawn = Vec::new();
        if !grid {
            for ((row, (px, py)), v) in self.rows.iter().zip(&points).zip(&values) {
                let mark = self.mark(row);
                let fill = v.map_or_else(|| "none".to_string(), colour);
                draw_mark(&mut svg, x.at(*px), y.at(*py), mark, &fill);
                drawn.push(mark);
            }
        }
        frame(
            &mut svg,
            area,
            &x,
            &y,
            &self.spec.axes[0].path,
            &self.spec.axes[1].path,
        );

        // The colour bar, outside the plot area on the right.
        let bar_left = area.right + 24.0;
        let bar_right = bar_left + 16.0;
        bar.p0 = area.bottom;
        bar.p1 = area.top;
        svg.raw(r#"<defs><linearGradient id="colour-bar" x1="0" y1="1" x2="0" y2="0">"#);
        for k in 0..=16 {
            let t = f64::from(k) / 16.0;
            svg.raw(&format!(
                r#"<stop offset="{t}" stop-color="{}"/>"#,
                viridis(t)
            ));
        }
        svg.raw("</linearGradient></defs>");
        svg.raw(&format!(
            r#"<rect x="{bar_left:.2}" y="{:.2}" width="16" height="{:.2}" fill="url(#colour-bar)" stroke="black" stroke-width="0.8"/>"#,
            area.top,
            area.bottom - area.top
        ));
        for (t, text) in &bar_labels {
            let py = bar.at(*t);
            svg.line((bar_right, py), (bar_right + 4.0, py), r#"stroke="black""#);
            svg.text(bar_right + 7.0, py + 4.0, FONT, "start", 0.0, text);
        }
        svg.text(
            bar_right + 14.0 + bar_width + 6.0,
            (area.top + area.bottom) / 2.0,
            13.0,
            "middle",
            -90.0,
            &self.columns[metric],
        );
        let mut entries = mark_entries(&drawn, "failed");
        if outlined {
            entries.push((LEGEND_OUTLINE, "feasible region".into()));
        }
        if missing {
            entries.push((LEGEND_MISSING, "failed".into()));
        }
        if !self.frontier_paths().is_empty() {
            entries.push((LEGEND_FRONTIER, "frontier".into()));
        }
        legend(
            &mut svg,
            bar_right + 14.0 + bar_width + 26.0,
            area.top + 10.0,
            &entries,
        );
        Ok(svg.finish(&self.title()))
    }
}

/// The edges of a grid axis's cells: midway between neighbouring values (geometrically on
/// a log axis), the outer ones as far beyond the end values as the inner edge next to them.
fn cell_edges(values: &[Value], log: bool) -> Vec<f64> {
    let f = |x: f64| if log { x.ln() } else { x };
    let g = |x: f64| if log { x.exp() } else { x };
    let v: Vec<f64> = values.iter().filter_map(Value::as_f64).map(f).collect();
    if v.len() == 1 {
        return vec![g(v[0] - 0.5), g(v[0] + 0.5)];
    }
    let mut edges = vec![v[0] - (v[1] - v[0]) / 2.0];
    edges.extend(v.windows(2).map(|w| (w[0] + w[1]) / 2.0));
    edges.push(v[v.len() - 1] + (v[v.len() - 1] - v[v.len() - 2]) / 2.0);
    edges.into_iter().map(g).collect()
}

/// The lowest and highest cell edge of a grid axis.
fn outer_edges(values: &[Value], log: bool) -> (f64, f64) {
    let e = cell_edges(values, log);
    let (a, b) = (e[0], e[e.len() - 1]);
    (a.min(b), a.max(b))
}

/// Outlines the feasible cells of a grid (`feasible[i * ny + j]`, i across, j up): every
/// cell edge between a feasible cell and an infeasible one or the grid's border, drawn
/// white under black so it reads over any colour. Whether there was any.
fn outline(
    svg: &mut Svg,
    feasible: &[bool],
    ny: usize,
    xe: &[f64],
    ye: &[f64],
    x: &Axis,
    y: &Axis,
) -> bool {
    let nx = xe.len() - 1;
    let at = |i: isize, j: isize| {
        i >= 0
            && j >= 0
            && (i as usize) < nx
            && (j as usize) < ny
            && feasible[i as usize * ny + j as usize]
    };
    let mut d = String::new();
    for i in 0..nx as isize {
        for j in 0..ny as isize {
            if !at(i, j) {
                continue;
            }
            let (iu, ju) = (i as usize, j as usize);
            let (x0, x1) = (x.at(xe[iu]), x.at(xe[iu + 1]));
            let (y0, y1) = (y.at(ye[ju]), y.at(ye[ju + 1]));
            let mut edge = |a: (f64, f64), b: (f64, f64)| {
                let _ = write!(d, "M{:.2},{:.2}L{:.2},{:.2}", a.0, a.1, b.0, b.1);
            };
            if !at(i - 1, j) {
                edge((x0, y0), (x0, y1));
            }
            if !at(i + 1, j) {
                edge((x1, y0), (x1, y1));
            }
            if !at(i, j - 1) {
                edge((x0, y0), (x1, y0));
            }
            if !at(i, j + 1) {
                edge((x0, y1), (x1, y1));
            }
        }
    }
    if d.is_empty() {
        return false;
    }
    svg.raw(&format!(
        r#"<path d="{d}" fill="none" stroke="white" stroke-width="3.5" stroke-linecap="square"/>"#
    ));
    svg.raw(&format!(
        r#"<path class="outline" d="{d}" fill="none" stroke="black" stroke-width="1.5" stroke-linecap="square"/>"#
    ));
    true
}

/// The legend's entries for the kinds of mark drawn, in a fixed order; `failed` names
/// the failed mark.
fn mark_entries(drawn: &[Mark], failed: &str) -> Vec<(&'static str, String)> {
    [
        (Mark::Feasible, LEGEND_FEASIBLE, "feasible"),
        (Mark::Infeasible, LEGEND_INFEASIBLE, "infeasible"),
        (Mark::Failed, LEGEND_FAILED, failed),
    ]
    .into_iter()
    .filter(|(m, _, _)| drawn.contains(m))
    .map(|(_, sample, text)| (sample, text.to_string()))
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_edges_lie_midway_and_beyond_the_ends() {
        let v = [
            serde_json::json!(1),
            serde_json::json!(2),
            serde_json::json!(4),
        ];
        assert_eq!(cell_edges(&v, false), [0.5, 1.5, 3.0, 5.0]);
        let e = cell_edges(&v, true);
        for (got, want) in e
            .iter()
            .zip([0.5f64.sqrt(), 2f64.sqrt(), 8f64.sqrt(), 32f64.sqrt()])
        {
            assert!((got - want).abs() < 1e-12, "{e:?}");
        }
    }

    fn synthetic(axes: serde_json::Value) -> StudySpec {
        StudySpec::from_json(
            &serde_json::json!({
                "name": "synthetic <map> & co",
                "base": {},
                "axes": axes,
                "metrics": ["summary.force", "summary.ok"],
                "rank": {"minimize": "summary.force", "subject_to": ["summary.ok"]}
            })
            .to_string(),
        )
        .unwrap()
    }

    /// Rows of a grid: `force = x + 10 y`, ok where x < 3, failed at every fifth.
    fn rows(spec: &StudySpec) -> Vec<Row> {
        spec.point_values(1000)
            .unwrap()
            .into_iter()
            .enumerate()
            .map(|(k, values)| {
                let x = values[0].as_f64().unwrap();
                let y = values.get(1).and_then(Value::as_f64).unwrap_or(0.0);
                let failed = k % 5 == 4;
                Row {
                    index: k,
                    kind: PointKind::Grid,
                    values,
                    status: if failed { "failed" } else { "succeeded" }.into(),
                    metrics: if failed {
                        vec![Value::Null; 2]
                    } else {
                        vec![serde_json::json!(x + 10.0 * y), Value::Bool(x < 3.0)]
                    },
                    error: failed.then(|| "diverged".into()),
                    warnings: Vec::new(),
                    job_id: None,
                }
            })
            .collect()
    }

    fn count(svg: &str, class: &str) -> usize {
        svg.matches(&format!("class=\"{class}")).count()
    }

    #[test]
    fn every_point_or_cell_has_its_mark() {
        let one = synthetic(serde_json::json!([{"path": "x", "range": [0, 9], "steps": 10}]));
        let svg = study_svg(&one, &rows(&one), None).unwrap();
        assert!(svg.contains("synthetic &lt;map&gt; &amp; co"));
        // One panel (`force`; `ok` is boolean): 10 marks, 2 failed (k = 4, 9), feasible
        // x = 0, 1, 2.
        assert_eq!(count(&svg, "point"), 10);
        assert_eq!(count(&svg, "point failed"), 2);
        assert_eq!(count(&svg, "point feasible"), 3);
        assert_eq!(count(&svg, "point infeasible"), 5);

        let two = synthetic(
            serde_json::json!([{"path": "x", "range": [0, 5], "steps": 6},
                                               {"path": "y", "range": [1, 100], "steps": 3,
                                                "scale": "log"}]),
        );
        let svg = study_svg(&two, &rows(&two), None).unwrap();
        assert_eq!(count(&svg, "cell"), 18);
        assert_eq!(count(&svg, "cell missing"), 3);
        assert_eq!(count(&svg, "outline"), 1);
        assert_eq!(count(&svg, "point"), 0);
        let three = synthetic(serde_json::json!([{"path": "x", "values": [1]},
                                                 {"path": "y", "values": [1]},
                                                 {"path": "z", "values": [1]}]));
        let e = study_svg(&three, &[], None).unwrap_err();
        assert!(e.contains("one or two axes; this one has 3"), "{e}");
    }
}
