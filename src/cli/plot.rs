//! SVG plots of a run: the driving force (with the feasibility threshold) and the energies
//! against time; with the actual motion, the scheduled and actual angles too.

use plotters::prelude::*;

use meshdeploy_engine::RunOutput;

fn range(values: &[&[f64]]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.iter().flat_map(|s| s.iter()) {
        if v.is_finite() {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-12 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

/// One curve of a panel: legend label, values over the run's times, colour.
struct Curve {
    label: &'static str,
    values: Vec<f64>,
    color: RGBColor,
}

/// One panel: caption, y-axis label, curves.
struct Panel {
    caption: &'static str,
    y_desc: &'static str,
    curves: Vec<Curve>,
}

/// The panels of a run: force, energies and, with the actual motion, the angle.
fn panels(out: &RunOutput) -> Result<(Vec<f64>, Vec<Panel>), String> {
    let s = &out.series;
    let col = |n: &str| {
        s.f64(n)
            .map(<[f64]>::to_vec)
            .ok_or_else(|| format!("series {n} missing"))
    };
    let curve = |label, values, color| Curve {
        label,
        values,
        color,
    };
    let t = col("t")?;
    let min_tension = out
        .summary
        .evaluated()
        .ok_or("no motion to plot: the plan found none")?
        .feasibility
        .min_tension;
    let mut force = vec![
        curve("predesigned", col("driving_force")?, BLUE),
        curve("min tension", vec![min_tension; t.len()], RED),
    ];
    if let Ok(actual) = col("actual_driving_force") {
        force.push(curve("actual (cable slack: 0)", actual, GREEN));
    }
    let mut out_panels = vec![
        Panel {
            caption: "Driving cable force",
            y_desc: "force [N]",
            curves: force,
        },
        Panel {
            caption: "Energies",
            y_desc: "energy [J]",
            curves: vec![
                curve("kinetic", col("kinetic_energy")?, RED),
                curve("elastic", col("elastic_energy")?, BLUE),
                curve("gravity", col("gravity_energy")?, GREEN),
                curve("dissipated", col("dissipated_energy")?, MAGENTA),
                curve("drive work", col("drive_work")?, BLACK),
            ],
        },
    ];
    if let Ok(actual) = col("actual_phi") {
        let deg = |v: Vec<f64>| v.into_iter().map(f64::to_degrees).collect();
        out_panels.push(Panel {
            caption: "Deployment angle",
            y_desc: "phi [deg]",
            curves: vec![
                curve("predesigned", deg(col("phi")?), BLUE),
                curve("actual", deg(actual), GREEN),
            ],
        });
    }
    Ok((t, out_panels))
}

/// Draws the plot and returns the SVG text.
pub fn svg(out: &RunOutput) -> Result<String, String> {
    let (t, panels) = panels(out)?;
    let mut text = String::new();
    {
        let height = 360 * u32::try_from(panels.len()).unwrap_or(3);
        let root = SVGBackend::with_string(&mut text, (1000, height)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let areas = root.split_evenly((panels.len(), 1));
        let (t0, t1) = (t[0], t[t.len() - 1]);
        for (panel, area) in panels.iter().zip(&areas) {
            let all: Vec<&[f64]> = panel.curves.iter().map(|c| c.values.as_slice()).collect();
            let (lo, hi) = range(&all);
            let mut ch = ChartBuilder::on(area)
                .caption(panel.caption, ("sans-serif", 20))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d(t0..t1, lo..hi)
                .map_err(e)?;
            ch.configure_mesh()
                .x_desc("t [s]")
                .y_desc(panel.y_desc)
                .draw()
                .map_err(e)?;
            for c in &panel.curves {
                let color = c.color;
                ch.draw_series(LineSeries::new(
                    t.iter().copied().zip(c.values.iter().copied()),
                    &color,
                ))
                .map_err(e)?
                .label(c.label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
            }
            ch.configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    Ok(text)
}
