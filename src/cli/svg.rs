//! Building blocks of the hand-written SVG plots (`run --plot`, `study --plot`): nice
//! ticks and their labels, linear and log axes, plot frames, legends, and the document
//! itself. Coordinates keep two decimals (no snapping to whole pixels), and every text is
//! laid out with an estimated width ([`text_width`]) so that it can be kept inside the
//! image.

use std::fmt::Write as _;

/// Font size of tick labels [px]; the title's is 18, axis titles' 13.
pub const FONT: f64 = 12.0;
/// Width of a character of the sans-serif fonts at size 1, a little over their mean, for
/// laying out text without measuring it.
const CHAR_WIDTH: f64 = 0.62;

/// A number as a label: shortest form, no trailing `.0`, exponents for the very large and
/// very small; `step` (the ticks' spacing) rounds away floating-point noise.
pub fn label(x: f64, step: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return if x.is_finite() {
            "0".into()
        } else {
            x.to_string()
        };
    }
    let decimals = if step > 0.0 {
        (-step.log10().floor()).max(0.0) as usize
    } else {
        6
    };
    let rounded: f64 = format!("{x:.decimals$}").parse().unwrap_or(x);
    let a = rounded.abs();
    if !(1e-3..1e6).contains(&a) {
        let text = format!("{rounded:e}");
        // `1.5e-5`, `2e6`: Rust's exponent form has no trailing zeros to trim.
        return text;
    }
    // Display of f64 is the shortest round-trip form and prints 5.0 as `5`.
    rounded.to_string()
}

/// Nice tick values covering [lo, hi]: 1, 2 or 5 times a power of ten apart.
pub fn ticks(lo: f64, hi: f64) -> (Vec<f64>, f64) {
    let span = hi - lo;
    if span.is_nan() || span <= 0.0 {
        return (vec![lo], 0.0);
    }
    let raw = span / 5.0;
    let power = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * power)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * power);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    ((first..=last).map(|k| k as f64 * step).collect(), step)
}

/// Ticks of a log axis: the decades in [lo, hi], with 2 and 5 between when there are few.
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let mantissas: &[f64] = if b - a <= 3 { &[1.0, 2.0, 5.0] } else { &[1.0] };
    let mut out: Vec<f64> = (a..=b)
        .flat_map(|e| mantissas.iter().map(move |m| m * 10f64.powi(e)))
        .filter(|t| *t >= lo * (1.0 - 1e-12) && *t <= hi * (1.0 + 1e-12))
        .collect();
    if out.len() < 2 {
        out = vec![lo, hi];
    }
    out
}

/// A log-axis label: its own shortest form.
pub fn log_label(x: f64) -> String {
    let e = x.log10().floor();
    label(x, 10f64.powf(e - 3.0))
}

/// An axis of the plot: its data range, linear or log, mapped to [p0, p1] pixels.
#[derive(Debug, Clone, Copy)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
    pub p0: f64,
    pub p1: f64,
}

impl Axis {
    pub fn new(values: impl IntoIterator<Item = f64>, log: bool, pad: f64) -> Axis {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values {
            if v.is_finite() && (!log || v > 0.0) {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        let f = |x: f64| if log { x.ln() } else { x };
        let g = |x: f64| if log { x.exp() } else { x };
        let (a, b) = (f(lo), f(hi));
        let span = if b > a { b - a } else { a.abs().max(1.0) * 0.1 };
        Axis {
            lo: g(a - pad * span),
            hi: g(b + pad * span),
            log,
            p0: 0.0,
            p1: 1.0,
        }
    }

    pub fn at(&self, x: f64) -> f64 {
        let f = |x: f64| if self.log { x.ln() } else { x };
        self.p0 + (f(x) - f(self.lo)) / (f(self.hi) - f(self.lo)) * (self.p1 - self.p0)
    }

    /// Width of the widest tick label [px].
    pub fn label_width(&self) -> f64 {
        self.ticks()
            .iter()
            .map(|(_, t)| text_width(t, FONT))
            .fold(0.0, f64::max)
    }

    /// Tick positions and labels.
    pub fn ticks(&self) -> Vec<(f64, String)> {
        if self.log {
            return log_ticks(self.lo, self.hi)
                .into_iter()
                .map(|t| (t, log_label(t)))
                .collect();
        }
        let (values, step) = ticks(self.lo, self.hi);
        values.into_iter().map(|t| (t, label(t, step))).collect()
    }
}

/// Width of a text in pixels, estimated.
pub fn text_width(text: &str, size: f64) -> f64 {
    text.chars().count() as f64 * size * CHAR_WIDTH
}

/// Text for SVG content or an attribute value.
pub fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The SVG being written.
pub struct Svg {
    body: String,
    width: f64,
    height: f64,
}

impl Svg {
    pub fn new(width: f64, height: f64) -> Svg {
        Svg {
            body: String::new(),
            width,
            height,
        }
    }

    pub fn raw(&mut self, text: &str) {
        self.body.push_str(text);
        self.body.push('\n');
    }

    /// Text at (x, y); `anchor` start, middle or end; `rotate` degrees about (x, y).
    pub fn text(&mut self, x: f64, y: f64, size: f64, anchor: &str, rotate: f64, text: &str) {
        let transform = if rotate == 0.0 {
            String::new()
        } else {
            format!(r#" transform="rotate({rotate} {x:.2} {y:.2})""#)
        };
        self.raw(&format!(
            r#"<text x="{x:.2}" y="{y:.2}" font-size="{size}" text-anchor="{anchor}"{transform}>{}</text>"#,
            escape(text)
        ));
    }

    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), style: &str) {
        self.raw(&format!(
            r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" {style}/>"#,
            a.0, a.1, b.0, b.1
        ));
    }

    pub fn polyline(&mut self, points: &[(f64, f64)], style: &str) {
        if points.len() < 2 {
            return;
        }
        let mut d = String::new();
        for (x, y) in points {
            let _ = write!(d, "{x:.2},{y:.2} ");
        }
        self.raw(&format!(
            r#"<polyline points="{}" fill="none" {style}/>"#,
            d.trim_end()
        ));
    }

    pub fn finish(self, title: &str) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif">"#,
            w = self.width,
            h = self.height
        );
        let _ = writeln!(
            out,
            r#"<rect x="0" y="0" width="{}" height="{}" fill="white"/>"#,
            self.width, self.height
        );
        let _ = writeln!(
            out,
            r#"<text class="title" x="{}" y="26" font-size="18" text-anchor="middle">{}</text>"#,
            self.width / 2.0,
            escape(title)
        );
        out.push_str(&self.body);
        out.push_str("</svg>\n");
        out
    }
}

/// A rectangle of the image: left, top, right, bottom [px].
#[derive(Debug, Clone, Copy)]
pub struct Area {
    pub left: f64,
    pub top: f64,
    pub right: f64,
    pub bottom: f64,
}

/// Frame, ticks, tick labels and axis titles of a plot area.
pub fn frame(svg: &mut Svg, area: Area, x: &Axis, y: &Axis, x_title: &str, y_title: &str) {
    svg.raw(&format!(
        r#"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="none" stroke="black" stroke-width="1"/>"#,
        area.left,
        area.top,
        area.right - area.left,
        area.bottom - area.top
    ));
    for (t, text) in x.ticks() {
        let px = x.at(t);
        svg.line(
            (px, area.bottom),
            (px, area.bottom + 5.0),
            r#"stroke="black""#,
        );
        svg.text(px, area.bottom + 18.0, FONT, "middle", 0.0, &text);
    }
    for (t, text) in y.ticks() {
        let py = y.at(t);
        svg.line((area.left - 5.0, py), (area.left, py), r#"stroke="black""#);
        svg.text(area.left - 8.0, py + 4.0, FONT, "end", 0.0, &text);
    }
    svg.text(
        (area.left + area.right) / 2.0,
        area.bottom + 38.0,
        13.0,
        "middle",
        0.0,
        x_title,
    );
    let label_width = y.label_width();
    let ty = area.left - 16.0 - label_width;
    svg.text(
        ty,
        (area.top + area.bottom) / 2.0,
        13.0,
        "middle",
        -90.0,
        y_title,
    );
}

/// A legend to the right of the plot area: (sample, text) entries from `top`. The
/// rectangle it covers.
pub fn legend(svg: &mut Svg, left: f64, top: f64, entries: &[(&str, String)]) -> Area {
    let mut right = left + 22.0;
    for (k, (sample, text)) in entries.iter().enumerate() {
        let y = top + 20.0 * k as f64;
        svg.raw(&format!(
            r#"<g transform="translate({left:.2} {y:.2})">{sample}</g>"#
        ));
        svg.text(left + 22.0, y + 4.0, FONT, "start", 0.0, text);
        right = right.max(left + 22.0 + text_width(text, FONT));
    }
    Area {
        left,
        top: top - 10.0,
        right,
        bottom: top + 20.0 * entries.len().saturating_sub(1) as f64 + 10.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_have_no_trailing_zero_and_no_noise() {
        assert_eq!(label(5.0, 1.0), "5");
        assert_eq!(label(1000.0, 200.0), "1000");
        assert_eq!(label(0.30000000000000004, 0.1), "0.3");
        assert_eq!(label(-2.5, 0.5), "-2.5");
        assert_eq!(label(2e6, 1e6), "2e6");
        assert_eq!(label(1.5e-5, 1e-6), "1.5e-5");
        assert_eq!(label(0.0, 0.2), "0");
        assert_eq!(log_label(1000.0), "1000");
        assert_eq!(log_label(0.02), "0.02");
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let (t, step) = ticks(0.0, 1.0);
        assert_eq!(step, 0.2);
        assert_eq!(t.len(), 6);
        let (t, step) = ticks(3.7, 91.2);
        assert_eq!(step, 20.0);
        assert_eq!(t, [20.0, 40.0, 60.0, 80.0]);
        assert_eq!(log_ticks(5.0, 80.0), [5.0, 10.0, 20.0, 50.0]);
        assert_eq!(log_ticks(1.0, 1e4), [1.0, 10.0, 100.0, 1000.0, 10000.0]);
    }

    #[test]
    fn a_legend_covers_its_entries() {
        let mut svg = Svg::new(200.0, 100.0);
        let a = legend(
            &mut svg,
            10.0,
            20.0,
            &[("", "ab".into()), ("", "abcd".into())],
        );
        assert_eq!((a.left, a.top, a.bottom), (10.0, 10.0, 50.0));
        assert!((a.right - (32.0 + 4.0 * FONT * CHAR_WIDTH)).abs() < 1e-9);
    }
}
