//! PNG figures with plotters: learning curves (mean over seeds, shaded ± one standard deviation,
//! an optional dashed reference line, published curves with their bands) and line plots of named
//! columns (model diagnostics).

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

use super::ReportError;
use super::curves::Curve;
use super::legend::{Corner, clearest_corner};
use super::published::PublishedCurve;

/// Figure size in pixels.
pub const WIDTH: u32 = 1000;
pub const HEIGHT: u32 = 640;

/// The plots' font, shipped with the crate so that plotting needs nothing from the system:
/// DejaVu Sans 2.37 (Debian's fonts-dejavu-core; Bitstream Vera licence, DejaVu changes in the
/// public domain, `shell/assets/fonts/LICENSE-DejaVu.txt`).
static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Colour-blind-safe palette (Okabe & Ito 2008).
pub(super) const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// Registers the font once per process (plotters' ab_glyph backend needs `'static` bytes): the
/// TrueType file `$DEMBPO_FONT` names when it is set, else the embedded DejaVu Sans.
pub(super) fn ensure_font() -> Result<(), ReportError> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    let r = FONT.get_or_init(|| {
        let (bytes, what): (&'static [u8], String) = match std::env::var_os("DEMBPO_FONT") {
            Some(path) => {
                let shown = Path::new(&path).display().to_string();
                let bytes =
                    std::fs::read(&path).map_err(|e| format!("DEMBPO_FONT={shown}: {e}"))?;
                (
                    Box::leak(bytes.into_boxed_slice()),
                    format!("DEMBPO_FONT={shown}"),
                )
            }
            None => (DEJAVU_SANS, "the embedded DejaVu Sans".to_string()),
        };
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{what} is not a TrueType font"))
    });
    r.clone().map_err(ReportError::NoFont)
}

pub(super) fn plot_err<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Plot(e.to_string())
}

pub(super) fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    // A series that does not move (the transitions a horizon-1 round keeps: 100 000 every
    // round) gets an axis of ±5 % of its value, not one of a few ulps whose ticks all read alike.
    let scale = lo.abs().max(hi.abs());
    let pad = if hi - lo > 1e-6 * scale {
        (hi - lo) * 0.05
    } else if scale > 0.0 {
        scale * 0.05
    } else {
        1.0
    };
    (lo - pad, hi + pad)
}

/// Axis numbers without spurious decimals: 25k, 1.5M, 950, 0.25.
pub fn tick(v: f64) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{}M", trim(v / 1e6))
    } else if a >= 1e4 {
        format!("{}k", trim(v / 1e3))
    } else if a >= 10.0 || v == 0.0 {
        format!("{v:.0}")
    } else {
        trim(v)
    }
}

fn trim(v: f64) -> String {
    let s = format!("{v:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// [`tick`] on an axis from `lo` to `hi`: with as many more decimals as ticks a tenth of the
/// axis apart need to read apart (0.021, 0.023 on an axis from 0.02 to 0.03, where [`tick`]
/// writes 0.02 for both).
pub fn tick_on_axis(v: f64, lo: f64, hi: f64) -> String {
    let a = v.abs();
    let (unit, suffix) = if a >= 1e6 {
        (1e6, "M")
    } else if a >= 1e4 {
        (1e3, "k")
    } else {
        (1.0, "")
    };
    let step = (hi - lo).abs() / 10.0 / unit;
    let needed = if step > 0.0 && step < 1.0 {
        (-step.log10()).ceil() as usize
    } else {
        0
    };
    // tick's own decimals: none from 10 to 10 000, two elsewhere (below 10, and in k or M)
    let own = if unit == 1.0 && a >= 10.0 { 0 } else { 2 };
    if needed <= own {
        return tick(v);
    }
    let s = format!("{:.*}", needed.min(9), v / unit);
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "0" || s == "-0" {
        return "0".into();
    }
    format!("{s}{suffix}")
}

/// A reference line, e.g. SAC's asymptote.
#[derive(Clone, Debug)]
pub struct Reference {
    pub value: f64,
    pub label: String,
}

/// Grey levels of published curves, in the order given (darkest first), apart from the
/// palette of our own runs.
const PUBLISHED_GREYS: [f64; 3] = [0.75, 0.5, 0.3];

/// Learning curves: x = env steps, y = evaluation return. Published curves are drawn over the
/// runs' step range only (so that a longer published curve does not squeeze ours), dashed, with
/// a marker at each point read off the source and their band shaded.
pub fn learning_curves_png(
    path: &Path,
    title: &str,
    curves: &[Curve],
    reference: Option<&Reference>,
    published: &[PublishedCurve],
) -> Result<(), ReportError> {
    ensure_font()?;
    let (x0, x1) = bounds(curves.iter().flat_map(|c| c.steps.iter().copied()));
    let clipped: Vec<_> = published
        .iter()
        .map(|p| p.clipped(x0.max(0.0), x1))
        .collect();
    let (y0, y1) = bounds(
        curves
            .iter()
            .flat_map(|c| c.mean.iter().zip(&c.std).flat_map(|(m, s)| [m - s, m + s]))
            .chain(reference.map(|r| r.value))
            .chain(clipped.iter().flatten().flat_map(|p| [p.2, p.3])),
    );
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0.max(0.0)..x1, y0..y1)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc("evaluation return")
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick_on_axis(*v, y0, y1))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()
        .map_err(plot_err)?;
    for (i, c) in curves.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        if c.seeds > 1 {
            let band: Vec<(f64, f64)> = c
                .steps
                .iter()
                .zip(c.mean.iter().zip(&c.std))
                .map(|(x, (m, s))| (*x, m + s))
                .chain(
                    c.steps
                        .iter()
                        .rev()
                        .zip(c.mean.iter().rev().zip(c.std.iter().rev()))
                        .map(|(x, (m, s))| (*x, m - s)),
                )
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band,
                    color.mix(0.18).filled(),
                )))
                .map_err(plot_err)?;
        }
        chart
            .draw_series(LineSeries::new(
                c.steps.iter().copied().zip(c.mean.iter().copied()),
                color.stroke_width(3),
            ))
            .map_err(plot_err)?
            .label(format!("{} (n={})", c.label, c.seeds))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
    }
    for (i, (p, points)) in published.iter().zip(&clipped).enumerate() {
        if points.is_empty() {
            continue;
        }
        let grey = BLACK.mix(PUBLISHED_GREYS[i % PUBLISHED_GREYS.len()]);
        let band: Vec<(f64, f64)> = points
            .iter()
            .map(|q| (q.0, q.3))
            .chain(points.iter().rev().map(|q| (q.0, q.2)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                band,
                BLACK.mix(0.07).filled(),
            )))
            .map_err(plot_err)?;
        let style = ShapeStyle::from(&grey).stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                points.iter().map(|q| (q.0, q.1)),
                8,
                5,
                style,
            ))
            .map_err(plot_err)?
            .label(p.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
        // markers at the points the source gives, not where the segments were cut
        chart
            .draw_series(
                points
                    .iter()
                    .filter(|q| p.at(q.0).is_some())
                    .map(|q| Circle::new((q.0, q.1), 4, grey.filled())),
            )
            .map_err(plot_err)?;
    }
    if let Some(r) = reference {
        let style = ShapeStyle::from(&BLACK.mix(0.6)).stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x0.max(0.0), r.value), (x1, r.value)],
                10,
                6,
                style,
            ))
            .map_err(plot_err)?
            .label(r.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    let corner = curves_legend_corner(
        curves,
        published,
        &clipped,
        reference,
        (x0.max(0.0), x1),
        (y0, y1),
    );
    chart
        .configure_series_labels()
        .position(corner.position())
        .label_font(("sans-serif", 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)
}

/// Where the learning curves' legend hides the least: it counts every curve's mean and band
/// edges, the published curves' means and bands (as clipped to the plot), and the reference.
fn curves_legend_corner(
    curves: &[Curve],
    published: &[PublishedCurve],
    clipped: &[Vec<(f64, f64, f64, f64)>],
    reference: Option<&Reference>,
    x: (f64, f64),
    y: (f64, f64),
) -> Corner {
    let mut lines: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut labels: Vec<String> = Vec::new();
    for c in curves {
        let steps = || c.steps.iter().copied();
        let band = || c.mean.iter().zip(&c.std);
        lines.push(steps().zip(c.mean.iter().copied()).collect());
        lines.push(steps().zip(band().map(|(m, s)| m + s)).collect());
        lines.push(steps().zip(band().map(|(m, s)| m - s)).collect());
        labels.push(format!("{} (n={})", c.label, c.seeds));
    }
    for (p, points) in published.iter().zip(clipped) {
        if !points.is_empty() {
            lines.push(points.iter().map(|q| (q.0, q.1)).collect());
            lines.push(points.iter().map(|q| (q.0, q.2)).collect());
            lines.push(points.iter().map(|q| (q.0, q.3)).collect());
            labels.push(p.label.clone());
        }
    }
    if let Some(r) = reference {
        lines.push(vec![(x.0, r.value), (x.1, r.value)]);
        labels.push(r.label.clone());
    }
    let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0);
    let lines: Vec<&[(f64, f64)]> = lines.iter().map(Vec::as_slice).collect();
    clearest_corner(&lines, x, y, labels.len(), longest)
}

/// Several named series of (x, y) points, one line each; points with a non-finite y are left
/// out.
pub fn lines_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), ReportError> {
    ensure_font()?;
    let finite = || {
        series
            .iter()
            .flat_map(|(_, points)| points.iter().filter(|(_, y)| y.is_finite()))
    };
    let (x0, x1) = bounds(finite().map(|&(x, _)| x));
    let (y0, y1) = bounds(finite().map(|&(_, y)| y));
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick_on_axis(*v, y0, y1))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()
        .map_err(plot_err)?;
    for (i, (_, points)) in series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let points: Vec<(f64, f64)> = points
            .iter()
            .copied()
            .filter(|(_, y)| y.is_finite())
            .collect();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(plot_err)?
            .label(legend_label(series, i))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2))
            });
    }
    let lines: Vec<&[(f64, f64)]> = series.iter().map(|(_, p)| p.as_slice()).collect();
    let longest = (0..series.len())
        .map(|i| legend_label(series, i).chars().count())
        .max()
        .unwrap_or(0);
    let corner = clearest_corner(&lines, (x0, x1), (y0, y1), series.len(), longest);
    chart
        .configure_series_labels()
        .position(corner.position())
        .label_font(("sans-serif", 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)
}

/// Series `i`'s legend entry, saying which earlier series it lies on when their points are the
/// same (its line is then drawn over that one's and hides it: forward's and backward's growth at
/// horizon 1, both 1).
fn legend_label(series: &[(String, Vec<(f64, f64)>)], i: usize) -> String {
    let (name, points) = &series[i];
    let same = |other: &Vec<(f64, f64)>| {
        let finite = |p: &Vec<(f64, f64)>| -> Vec<(u64, u64)> {
            p.iter()
                .filter(|(_, y)| y.is_finite())
                .map(|(x, y)| (x.to_bits(), y.to_bits()))
                .collect()
        };
        finite(other) == finite(points)
    };
    match series[..i].iter().find(|(_, other)| same(other)) {
        Some((first, _)) => format!("{name} (= {first})"),
        None => name.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_series_hidden_under_an_earlier_one_says_so() {
        let s = |name: &str, ys: &[f64]| {
            let points = ys.iter().enumerate().map(|(i, &y)| (i as f64, y)).collect();
            (name.to_string(), points)
        };
        let series = [
            s("forward", &[1.0, 1.0]),
            s("backward", &[1.0, 1.0]),
            s("other", &[1.0, 2.0]),
        ];
        assert_eq!(legend_label(&series, 0), "forward");
        assert_eq!(legend_label(&series, 1), "backward (= forward)");
        assert_eq!(legend_label(&series, 2), "other");
    }

    #[test]
    fn ticks_read_apart_on_a_narrow_axis() {
        // the holdout MSEs of model-stage2-holdout.png: tick wrote 0.02 or 0.03 for every one
        let labels: Vec<String> = [0.020, 0.022, 0.024, 0.026, 0.028, 0.030]
            .iter()
            .map(|&v| tick_on_axis(v, 0.019, 0.031))
            .collect();
        assert_eq!(labels, ["0.02", "0.022", "0.024", "0.026", "0.028", "0.03"]);
        assert_eq!(tick_on_axis(100_200.0, 99_500.0, 100_500.0), "100.2k");
        // where tick's decimals suffice it is tick
        assert_eq!(tick_on_axis(2_500.0, 0.0, 3_500.0), "2500");
        assert_eq!(tick_on_axis(0.25, 0.0, 1.0), "0.25");
        assert_eq!(tick_on_axis(-0.0001, -0.01, 0.01), "0");
    }

    #[test]
    fn a_constant_series_gets_an_axis_around_its_value() {
        let (lo, hi) = bounds([100_000.0; 12].into_iter());
        assert!((lo - 95_000.0).abs() < 1e-6 && (hi - 105_000.0).abs() < 1e-6);
        assert_eq!(bounds([0.0, 0.0].into_iter()), (-1.0, 1.0));
        let (lo, hi) = bounds([1.0, 3.0].into_iter());
        assert!((lo - 0.9).abs() < 1e-12 && (hi - 3.1).abs() < 1e-12);
    }

    #[test]
    fn ticks() {
        assert_eq!(tick(25_000.0), "25k");
        assert_eq!(tick(1_500_000.0), "1.5M");
        assert_eq!(tick(950.0), "950");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(0.0), "0");
        assert_eq!(tick(-2.5), "-2.5");
    }
}
