//! `meshdeploy plan JOB.json`: plans the job's `plan` motion, prints the plan report,
//! writes the motion (`--out`, `{"motion": {"phase": ...}}`, ready to paste into a job)
//! and draws the phase plane (`--plot`). Exit status 4 when no motion meets the limits.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::{CliError, run, write_atomically};
use meshdeploy_engine::plan::PlanSummary;
use meshdeploy_engine::spec::MotionSpec;

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The job file (JSON) with a `"motion": {"plan": {...}}`.
    pub job: PathBuf,
    /// Write the planned motion here as `{"motion": {"phase": {...}}}`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Draw the phase plane (corridor, planned speed, latch limit) and the planned force
    /// over angle into this SVG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn plan(args: &PlanArgs) -> Result<(), CliError> {
    let job = run::prepare_job(&args.job)?;
    let MotionSpec::Plan(spec) = &job.spec().motion else {
        return Err(CliError::Input(format!(
            "{}: motion: `meshdeploy plan` needs a \"plan\" motion",
            args.job.display()
        )));
    };
    let latch_limit = spec.limits.latch_speed_deg;
    let bounds = (
        spec.limits
            .min_force
            .unwrap_or(job.spec().drive.min_tension),
        spec.limits.max_force,
    );
    let out = run::compute(&job, args.quiet)?;
    let reference = match &out.summary.plan {
        Some(plan) => spec
            .reference_speeds_deg(&plan.corridor.phi_deg)
            .map_err(|e| CliError::Input(format!("{}: {e}", args.job.display())))?,
        None => None,
    };
    let plan = out
        .summary
        .plan
        .as_ref()
        .ok_or_else(|| CliError::Failure("the run returned no plan".into()))?;
    // Files first, each written whole; then the report.
    if let Some(p) = &args.plot {
        let force = out.series.f64("driving_force").unwrap_or_default();
        let phi = out.series.f64("phi").unwrap_or_default();
        let speed = out.series.f64("phi_dot").unwrap_or_default();
        let curves = Curves {
            reference: reference.as_deref(),
            phi,
            speed,
            force,
        };
        let svg = svg(plan, latch_limit, bounds, &curves).map_err(CliError::Failure)?;
        write_atomically(p, svg.as_bytes())?;
    }
    if let (Some(p), Some(motion)) = (&args.out, &plan.motion) {
        let mut bytes = serde_json::to_vec_pretty(&serde_json::json!({ "motion": motion }))
            .map_err(|e| CliError::Failure(format!("serialising the motion: {e}")))?;
        bytes.push(b'\n');
        write_atomically(p, &bytes)?;
    }
    print!("{}", report(plan, latch_limit));
    if plan.feasible {
        Ok(())
    } else {
        Err(CliError::NoMotion(
            plan.reason
                .clone()
                .unwrap_or_else(|| "no motion meets the limits".into()),
        ))
    }
}

/// The plan report, for people.
pub fn report(plan: &PlanSummary, latch_limit: Option<f64>) -> String {
    let mut s = String::new();
    let verdict = if plan.feasible {
        "feasible: a motion meets every limit"
    } else {
        "infeasible: no motion meets every limit"
    };
    let _ = writeln!(s, "plan: {verdict}");
    if let Some(reason) = &plan.reason {
        let _ = writeln!(s, "  why: {reason}");
    }
    if let Some(at) = plan.closes_at_deg {
        let _ = writeln!(s, "  the corridor closes at {at:.4} deg");
    }
    match plan.least_latch_speed_deg {
        Some(v) => {
            let _ = write!(s, "least latch speed: {v:.6} deg/s");
            if let Some(l) = latch_limit {
                let _ = write!(s, " (latch_speed_deg {l} deg/s)");
            }
            let _ = writeln!(s);
        }
        None => {
            let _ = writeln!(s, "least latch speed: none (no motion reaches the latch)");
        }
    }
    if let (Some(d), Some(v)) = (plan.duration, plan.latch_speed_deg) {
        let _ = writeln!(s, "duration: {d:.6} s, latching at {v:.6} deg/s");
    }
    if let (Some(d), Some(t)) = (plan.reference_distance_deg, plan.reference_duration) {
        let _ = writeln!(
            s,
            "reference: {t:.6} s; RMS speed difference from it {d:.6} deg/s"
        );
    }
    if let Some(f) = &plan.peak_force {
        let _ = writeln!(s, "peak force: {:.6} N at {:.4} deg", f.value, f.phi_deg);
    }
    if let Some(m) = &plan.least_force_margin {
        // At a limit to rounding (1e-9 of the force range) is at the limit.
        let (value, fraction) = if m.fraction > -1e-9 {
            (m.value.max(0.0), m.fraction.max(0.0))
        } else {
            (m.value, m.fraction)
        };
        let _ = writeln!(
            s,
            "least force margin: {value:.6} N ({:.4} % of the force range) at {:.4} deg",
            100.0 * fraction,
            m.phi_deg
        );
    }
    if !plan.arcs.is_empty() {
        let _ = writeln!(s, "active limits:");
        for a in &plan.arcs {
            let _ = writeln!(
                s,
                "  {:>10.4} .. {:>10.4} deg  {}",
                a.from_deg, a.to_deg, a.limit
            );
        }
    }
    let _ = writeln!(s, "grid: {} points", plan.grid);
    s
}

/// Rendering scale: the SVG is drawn at this multiple of its size and shown at its size
/// (a `viewBox`), so that curves keep a quarter pixel of resolution instead of snapping
/// to whole pixels.
const SCALE: u32 = 4;

/// The series a plan's plot draws besides its summary.
struct Curves<'a> {
    /// The reference's speed at the corridor's angles [deg/s] (`closest`).
    reference: Option<&'a [f64]>,
    /// The run's angles [rad], speeds [rad/s] and driving force [N].
    phi: &'a [f64],
    speed: &'a [f64],
    force: &'a [f64],
}

fn svg(
    plan: &PlanSummary,
    latch_limit: Option<f64>,
    (min_force, max_force): (f64, f64),
    curves: &Curves<'_>,
) -> Result<String, String> {
    let (phi, force) = (curves.phi, curves.force);
    let (w, h) = (1000 * SCALE, 800 * SCALE);
    let px = |v: u32| v * SCALE;
    let font = |size: u32| ("sans-serif", size * SCALE);
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (w, h)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let (top, bottom) = root.split_vertically(px(480));
        let (top_chart, top_legend) = top.split_horizontally(px(800));
        let (bottom_chart, bottom_legend) = bottom.split_horizontally(px(800));
        let c = &plan.corridor;
        let (a0, a1) = (c.phi_deg[0], c.phi_deg[c.phi_deg.len() - 1]);
        // The planned motion as evaluated: its arcs between the table's nodes too.
        let planned: Vec<(f64, f64)> = phi
            .iter()
            .zip(curves.speed)
            .map(|(p, v)| (p.to_degrees(), v.to_degrees()))
            .collect();
        let speeds = c
            .speed_max_deg
            .iter()
            .chain(&c.speed_min_deg)
            .flatten()
            .chain(planned.iter().map(|p| &p.1))
            .chain(curves.reference.unwrap_or_default())
            .copied()
            .filter(|v| v.is_finite());
        let top_speed = speeds.fold(0.0, f64::max).max(latch_limit.unwrap_or(0.0)) * 1.05;
        let mut ch = chart(
            &top_chart,
            "Phase plane: speed over angle",
            "speed [deg/s]",
            a0..a1,
            0.0..top_speed.max(1e-12),
        )
        .map_err(e)?;
        // The force-limited arcs as a strip along the top: they often span most of the
        // range, and full-height shading would hide the corridor.
        let at_max = RGBColor(240, 150, 40);
        let at_min = RGBColor(150, 80, 200);
        for arc in &plan.arcs {
            let color = match arc.limit.as_str() {
                "max_force" => at_max,
                "min_force" => at_min,
                _ => continue,
            };
            ch.draw_series(std::iter::once(Rectangle::new(
                [(arc.from_deg, 0.96 * top_speed), (arc.to_deg, top_speed)],
                color.filled(),
            )))
            .map_err(e)?;
        }
        let band: Vec<(f64, f64)> = c
            .phi_deg
            .iter()
            .zip(&c.speed_max_deg)
            .filter_map(|(p, v)| Some((*p, (*v)?)))
            .chain(
                c.phi_deg
                    .iter()
                    .zip(&c.speed_min_deg)
                    .rev()
                    .filter_map(|(p, v)| Some((*p, (*v)?))),
            )
            .collect();
        let corridor = RGBColor(120, 160, 230);
        ch.draw_series(std::iter::once(Polygon::new(
            band,
            corridor.mix(0.3).filled(),
        )))
        .map_err(e)?;
        let reference_color = RGBColor(60, 160, 60);
        if let Some(reference) = curves.reference {
            ch.draw_series(LineSeries::new(
                c.phi_deg.iter().copied().zip(reference.iter().copied()),
                reference_color.stroke_width(2 * SCALE),
            ))
            .map_err(e)?;
        }
        if !planned.is_empty() {
            ch.draw_series(LineSeries::new(
                planned.iter().copied(),
                BLUE.stroke_width(2 * SCALE),
            ))
            .map_err(e)?;
        }
        if let Some(l) = latch_limit {
            ch.draw_series(std::iter::once(Circle::new(
                (a1, l),
                5 * SCALE,
                RED.filled(),
            )))
            .map_err(e)?;
        }
        let mut entries = vec![
            ("corridor", corridor.mix(0.3).filled()),
            ("planned motion", BLUE.filled()),
            ("at max_force (strip)", at_max.filled()),
            ("at min_force (strip)", at_min.filled()),
        ];
        if latch_limit.is_some() {
            entries.push(("latch limit", RED.filled()));
        }
        if curves.reference.is_some() {
            entries.push(("reference", reference_color.filled()));
        }
        legend(&top_legend, &entries, font(14)).map_err(e)?;

        let deg: Vec<f64> = phi.iter().map(|p| p.to_degrees()).collect();
        let all = force.iter().copied().chain([min_force, max_force]);
        let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        let pad = ((hi - lo) * 0.05).max(1e-12);
        let mut ch = chart(
            &bottom_chart,
            "Planned cable force over angle",
            "force [N]",
            a0..a1,
            (lo - pad)..(hi + pad),
        )
        .map_err(e)?;
        for (bound, color) in [(max_force, RED), (min_force, MAGENTA)] {
            ch.draw_series(LineSeries::new(
                [(a0, bound), (a1, bound)],
                color.stroke_width(SCALE),
            ))
            .map_err(e)?;
        }
        if !deg.is_empty() {
            ch.draw_series(LineSeries::new(
                deg.iter().copied().zip(force.iter().copied()),
                BLUE.stroke_width(2 * SCALE),
            ))
            .map_err(e)?;
        }
        let entries = [
            ("planned force", BLUE.filled()),
            ("max_force", RED.filled()),
            ("min_force", MAGENTA.filled()),
        ];
        legend(&bottom_legend, &entries, font(14)).map_err(e)?;
        root.present().map_err(e)?;
    }
    // Shown at a quarter of the drawn size (the backend writes the viewBox).
    let header = format!(r#"<svg width="{w}" height="{h}""#);
    let scaled = format!(r#"<svg width="{}" height="{}""#, w / SCALE, h / SCALE);
    Ok(text.replacen(&header, &scaled, 1))
}

/// Chart coordinates: angle [deg] against a quantity.
type AngleChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart over angle with its mesh, axis labels (units) and trimmed tick labels.
fn chart<'a, DB: DrawingBackend + 'a>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    y_desc: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<AngleChart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    let font = |size: u32| ("sans-serif", size * SCALE);
    let mut ch = ChartBuilder::on(area)
        .caption(caption, font(20))
        .margin(10 * SCALE)
        .x_label_area_size(40 * SCALE)
        .y_label_area_size(80 * SCALE)
        .build_cartesian_2d(x, y)?;
    ch.configure_mesh()
        .x_desc("phi [deg]")
        .y_desc(y_desc)
        .label_style(font(14))
        .axis_desc_style(font(16))
        .x_label_formatter(&|v| trim(*v))
        .y_label_formatter(&|v| trim(*v))
        .draw()?;
    Ok(ch)
}

/// A legend beside the chart (so it covers no curve): a swatch and a label per entry.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(&str, ShapeStyle)],
    font: (&str, u32),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let size = i32::try_from(font.1).unwrap_or(14);
    for (k, (label, style)) in entries.iter().enumerate() {
        let y = size * 3 + i32::try_from(k).unwrap_or(0) * size * 2;
        area.draw(&Rectangle::new(
            [(size, y - size / 2), (size * 3, y + size / 2)],
            *style,
        ))?;
        area.draw(&Text::new(
            label.to_string(),
            (size * 4, y - size / 2),
            font,
        ))?;
    }
    Ok(())
}

/// A tick label without a trailing `.0` and without float noise.
fn trim(v: f64) -> String {
    let s = format!("{:.6}", v);
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}
