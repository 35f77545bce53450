//! SVG plots of a run: the driving force (with the feasibility threshold) and the energies
//! against time; with the actual motion, the scheduled and actual angles too.

use plotters::prelude::*;

use crate::engine::RunOutput;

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

/// Draws the plot and returns the SVG text.
pub fn svg(out: &RunOutput) -> Result<String, String> {
    let s = &out.series;
    let col = |n: &str| s.f64(n).ok_or_else(|| format!("series {n} missing"));
    let t = col("t")?;
    let force = col("driving_force")?;
    let energies = [
        ("kinetic", col("kinetic_energy")?, RED),
        ("elastic", col("elastic_energy")?, BLUE),
        ("gravity", col("gravity_energy")?, GREEN),
        ("dissipated", col("dissipated_energy")?, MAGENTA),
        ("drive work", col("drive_work")?, BLACK),
    ];
    let actual = s.f64("actual_phi");
    let panels = if actual.is_some() { 3 } else { 2 };
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (1000, 360 * panels)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let areas = root.split_evenly((panels as usize, 1));
        let (t0, t1) = (t[0], t[t.len() - 1]);

        let (lo, hi) = range(&[force, &[out.summary.feasibility.min_tension]]);
        let mut ch = ChartBuilder::on(&areas[0])
            .caption("Driving cable force", ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, lo..hi)
            .map_err(e)?;
        ch.configure_mesh()
            .x_desc("t [s]")
            .y_desc("force [N]")
            .draw()
            .map_err(e)?;
        ch.draw_series(LineSeries::new(
            t.iter().copied().zip(force.iter().copied()),
            &BLUE,
        ))
        .map_err(e)?
        .label("predesigned");
        let m = out.summary.feasibility.min_tension;
        ch.draw_series(LineSeries::new([(t0, m), (t1, m)], RED.stroke_width(1)))
            .map_err(e)?
            .label("min tension");
        if let Some(af) = s.f64("actual_driving_force") {
            ch.draw_series(LineSeries::new(
                t.iter().copied().zip(af.iter().copied()),
                &GREEN,
            ))
            .map_err(e)?
            .label("actual");
        }
        ch.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;

        let all: Vec<&[f64]> = energies.iter().map(|(_, v, _)| *v).collect();
        let (lo, hi) = range(&all);
        let mut ch = ChartBuilder::on(&areas[1])
            .caption("Energies", ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, lo..hi)
            .map_err(e)?;
        ch.configure_mesh()
            .x_desc("t [s]")
            .y_desc("energy [J]")
            .draw()
            .map_err(e)?;
        for (name, v, color) in energies {
            ch.draw_series(LineSeries::new(
                t.iter().copied().zip(v.iter().copied()),
                &color,
            ))
            .map_err(e)?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
        }
        ch.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;

        if let Some(ap) = actual {
            let phi = col("phi")?;
            let deg = |v: &[f64]| v.iter().map(|x| x.to_degrees()).collect::<Vec<_>>();
            let (pd, ad) = (deg(phi), deg(ap));
            let (lo, hi) = range(&[&pd, &ad]);
            let mut ch = ChartBuilder::on(&areas[2])
                .caption("Deployment angle", ("sans-serif", 20))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d(t0..t1, lo..hi)
                .map_err(e)?;
            ch.configure_mesh()
                .x_desc("t [s]")
                .y_desc("phi [deg]")
                .draw()
                .map_err(e)?;
            ch.draw_series(LineSeries::new(t.iter().copied().zip(pd), &BLUE))
                .map_err(e)?
                .label("predesigned")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
            ch.draw_series(LineSeries::new(t.iter().copied().zip(ad), &GREEN))
                .map_err(e)?
                .label("actual")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREEN));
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
