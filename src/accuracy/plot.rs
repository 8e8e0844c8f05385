//! Small SVG plots of the sweep, written by hand: a scatter with the Pareto
//! front and a line plot of trajectories. (plotters would add a font stack
//! and several crates for two static charts; SVG text needs none.)

use std::fmt::Write;

const W: f64 = 880.0;
const H: f64 = 460.0;
/// left, right, top, bottom; the legend is in the right margin, off the data.
const MARGIN: (f64, f64, f64, f64) = (80.0, 190.0, 30.0, 50.0);
const COLORS: [&str; 6] = ["#000000", "#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e"];

struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
}

impl Axis {
    fn of(values: impl Iterator<Item = f64>, log: bool) -> Self {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if !lo.is_finite() {
            (lo, hi) = (if log { 1.0 } else { 0.0 }, if log { 10.0 } else { 1.0 });
        }
        if log {
            (lo, hi) = (lo.log10().floor(), hi.log10().ceil().max(lo.log10().floor() + 1.0));
        } else if hi - lo <= 0.0 {
            hi = lo + 1.0;
        } else {
            let pad = 0.05 * (hi - lo);
            (lo, hi) = (lo - pad, hi + pad);
        }
        Self { lo, hi, log }
    }

    /// 0..1 position of a value.
    fn frac(&self, v: f64) -> f64 {
        let x = if self.log { v.max(1e-300).log10() } else { v };
        (x - self.lo) / (self.hi - self.lo)
    }

    fn ticks(&self) -> Vec<(f64, String)> {
        if self.log {
            (self.lo as i32..=self.hi as i32)
                .map(|e| (10f64.powi(e), format!("1e{e}")))
                .collect()
        } else {
            (0..=5)
                .map(|i| self.lo + (self.hi - self.lo) * i as f64 / 5.0)
                .map(|v| (v, format!("{v:.3}")))
                .collect()
        }
    }
}

fn frame(svg: &mut String, x: &Axis, y: &Axis, title: &str, xlabel: &str, ylabel: &str) {
    let (l, r, t, b) = MARGIN;
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="white"/><text x="{}" y="18" text-anchor="middle" font-size="14">{title}</text><rect x="{l}" y="{t}" width="{}" height="{}" fill="none" stroke="black"/>"#,
        W / 2.0,
        W - l - r,
        H - t - b
    );
    for (v, label) in x.ticks() {
        let px = l + x.frac(v) * (W - l - r);
        let _ = write!(
            svg,
            r#"<line x1="{px}" y1="{}" x2="{px}" y2="{}" stroke="black"/><text x="{px}" y="{}" text-anchor="middle">{label}</text>"#,
            H - b,
            H - b + 5.0,
            H - b + 18.0
        );
    }
    for (v, label) in y.ticks() {
        let py = H - b - y.frac(v) * (H - t - b);
        let _ = write!(
            svg,
            r#"<line x1="{}" y1="{py}" x2="{l}" y2="{py}" stroke="black"/><text x="{}" y="{}" text-anchor="end">{label}</text>"#,
            l - 5.0,
            l - 8.0,
            py + 4.0
        );
    }
    let _ = write!(
        svg,
        r#"<text x="{}" y="{}" text-anchor="middle">{xlabel}</text><text transform="translate(16,{}) rotate(-90)" text-anchor="middle">{ylabel}</text>"#,
        l + (W - l - r) / 2.0,
        H - 12.0,
        t + (H - t - b) / 2.0
    );
}

/// Legend entries (a swatch drawn by `swatch(x, y)`, a text) in the right margin.
fn legend(svg: &mut String, entries: &[(String, String)]) {
    let x = W - MARGIN.1 + 12.0;
    for (k, (swatch, text)) in entries.iter().enumerate() {
        let y = MARGIN.2 + 14.0 + 18.0 * k as f64;
        let _ = write!(
            svg,
            r#"<g transform="translate({x},{y})">{swatch}</g><text x="{}" y="{}" font-size="11">{text}</text>"#,
            x + 18.0,
            y + 4.0
        );
    }
}

fn to_px(x: &Axis, y: &Axis, vx: f64, vy: f64) -> (f64, f64) {
    let (l, r, t, b) = MARGIN;
    (l + x.frac(vx) * (W - l - r), H - b - y.frac(vy) * (H - t - b))
}

/// One configuration of a Pareto plot: (time, error), whether it is on the
/// front, and its label (written beside it when it is).
pub type ParetoPoint = (f64, f64, bool, String);

/// Scatter of (time, error) with the Pareto points drawn red, joined and
/// labelled, and a legend beside the plot.
pub fn pareto_svg(points: &[ParetoPoint], title: &str, xlabel: &str, ylabel: &str) -> String {
    let x = Axis::of(points.iter().map(|p| p.0), true);
    let y = Axis::of(points.iter().map(|p| p.1), true);
    let mut svg = String::new();
    frame(&mut svg, &x, &y, title, xlabel, ylabel);
    for (px, py, on_front, _) in points.iter().filter(|p| p.0 > 0.0 && p.1 > 0.0) {
        let (cx, cy) = to_px(&x, &y, *px, *py);
        let color = if *on_front { "#d62728" } else { "#1f77b4" };
        let _ = write!(
            svg,
            r#"<circle cx="{cx:.1}" cy="{cy:.1}" r="3.5" fill="{color}" fill-opacity="0.7"/>"#
        );
    }
    let mut front: Vec<&ParetoPoint> = points.iter().filter(|p| p.2 && p.0 > 0.0 && p.1 > 0.0).collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    let path: Vec<String> = front
        .iter()
        .map(|p| to_px(&x, &y, p.0, p.1))
        .map(|(cx, cy)| format!("{cx:.1},{cy:.1}"))
        .collect();
    let _ = write!(
        svg,
        r##"<polyline points="{}" fill="none" stroke="#d62728"/>"##,
        path.join(" ")
    );
    // labels alternate above and below the front, so neighbours do not overlap
    for (k, p) in front.iter().enumerate() {
        let (cx, cy) = to_px(&x, &y, p.0, p.1);
        let dy = if k % 2 == 0 { -7.0 } else { 14.0 };
        let _ = write!(
            svg,
            r##"<text x="{:.1}" y="{:.1}" font-size="10" fill="#8c1c1c">{}</text>"##,
            cx + 5.0,
            cy + dy,
            p.3
        );
    }
    legend(
        &mut svg,
        &[
            (
                r##"<circle cx="6" cy="0" r="3.5" fill="#d62728"/>"##.into(),
                "Pareto front (labelled)".into(),
            ),
            (
                r##"<circle cx="6" cy="0" r="3.5" fill="#1f77b4"/>"##.into(),
                "other configurations".into(),
            ),
        ],
    );
    svg.push_str("</svg>\n");
    svg
}

/// Lines y(t) for several named series sampled every `dt`.
pub fn lines_svg(series: &[(String, Vec<f64>)], dt: f64, title: &str, ylabel: &str) -> String {
    let n = series.iter().map(|s| s.1.len()).max().unwrap_or(0);
    let x = Axis::of([0.0, dt * n.max(1) as f64].into_iter(), false);
    let y = Axis::of(series.iter().flat_map(|s| s.1.iter().copied()), false);
    let mut svg = String::new();
    frame(&mut svg, &x, &y, title, "time (s)", ylabel);
    for (k, (_, values)) in series.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let pts: Vec<String> = values
            .iter()
            .enumerate()
            .map(|(i, &v)| to_px(&x, &y, i as f64 * dt, v))
            .map(|(a, b)| format!("{a:.1},{b:.1}"))
            .collect();
        let _ = write!(
            svg,
            r#"<polyline points="{}" fill="none" stroke="{color}" stroke-width="1.5"/>"#,
            pts.join(" ")
        );
    }
    line_legend(&mut svg, series.iter().map(|s| &s.0));
    svg.push_str("</svg>\n");
    svg
}

/// A legend of line series, coloured in series order.
fn line_legend<'a>(svg: &mut String, names: impl Iterator<Item = &'a String>) {
    let entries: Vec<(String, String)> = names
        .enumerate()
        .map(|(k, name)| {
            let color = COLORS[k % COLORS.len()];
            (
                format!(r#"<line x1="0" y1="0" x2="14" y2="0" stroke="{color}" stroke-width="2"/>"#),
                name.clone(),
            )
        })
        .collect();
    legend(svg, &entries);
}

/// Named series of (x, y) points on log-log axes, joined by lines and
/// marked (the scaling bench: stage time against fine tets).
pub fn loglog_svg(series: &[(String, Vec<(f64, f64)>)], title: &str, xlabel: &str, ylabel: &str) -> String {
    let x = Axis::of(series.iter().flat_map(|s| s.1.iter().map(|p| p.0)), true);
    let y = Axis::of(series.iter().flat_map(|s| s.1.iter().map(|p| p.1)), true);
    let mut svg = String::new();
    frame(&mut svg, &x, &y, title, xlabel, ylabel);
    for (k, (_, points)) in series.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let pts: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.0 > 0.0 && p.1 > 0.0)
            .map(|&(a, b)| to_px(&x, &y, a, b))
            .collect();
        let path: Vec<String> = pts.iter().map(|(a, b)| format!("{a:.1},{b:.1}")).collect();
        let _ = write!(
            svg,
            r#"<polyline points="{}" fill="none" stroke="{color}" stroke-width="1.5"/>"#,
            path.join(" ")
        );
        for (a, b) in pts {
            let _ = write!(svg, r#"<circle cx="{a:.1}" cy="{b:.1}" r="3" fill="{color}"/>"#);
        }
    }
    line_legend(&mut svg, series.iter().map(|s| &s.0));
    svg.push_str("</svg>\n");
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_well_formed_svg() {
        let p = |t: f64, e: f64, front: bool, label: &str| (t, e, front, label.to_string());
        let svg = pareto_svg(
            &[p(1.0, 0.1, true, "a"), p(2.0, 0.05, true, "b"), p(3.0, 0.2, false, "c")],
            "t",
            "x",
            "y",
        );
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        // three points and the legend's two swatches
        assert_eq!(svg.matches("<circle").count(), 5);
        // the front's points are labelled, the others not
        assert!(svg.contains(">a</text>") && svg.contains(">b</text>") && !svg.contains(">c</text>"));
        let svg = lines_svg(&[("fine".into(), vec![0.0, 1.0, 0.5])], 0.1, "t", "y");
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert!(!svg.contains("NaN"));
        // the legend is right of the plot area, so it covers no data
        let at = svg.find(">fine</text>").expect("a legend entry");
        let x: f64 = svg[..at]
            .rsplit("x=\"")
            .next()
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(x > W - MARGIN.1, "legend at x = {x}");
    }
}
