//! The equal-steps figure (`equal-steps.png`): a grid of strip plots, one column per chosen step
//! and one row per [`Measure`], each panel a line per variant with a dot per seed, the mean as a
//! bar and the 95 % bootstrap interval as a line, in the learning curves' colours; the return
//! panels also shade published curves' bands at their step.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::ReportError;
use super::equal_steps::{Measure, Panel, Row};
use super::plot::{PALETTE, bounds, ensure_font, plot_err, tick, tick_on_axis};
use super::published::PublishedCurve;

/// A panel's width; one column alone gets more, so that the key above it fits.
const PANEL_WIDTH: u32 = 330;
const LONE_PANEL_WIDTH: u32 = 520;
const HEAD: u32 = 84;

fn caption(measure: Measure, step: f64) -> String {
    match measure {
        Measure::ReturnAt => format!("return at {}", tick(step)),
        Measure::MeanReturnTo => format!("mean return to {} (area under the curve)", tick(step)),
    }
}

/// The seeds' vertical offsets within a variant's line, spread over ±0.25 of it, so that equal
/// values stay apart.
fn offset(j: usize, k: usize) -> f64 {
    if k < 2 {
        0.0
    } else {
        (j as f64 / (k - 1) as f64 - 0.5) * 0.5
    }
}

/// Draws `panels` (from [`super::equal_steps::equal_steps`], every panel with the same variants)
/// into `path`; `published` curves are shaded where they have a point at a return panel's step.
pub fn equal_steps_png(
    path: &Path,
    title: &str,
    panels: &[Panel],
    published: &[PublishedCurve],
) -> Result<(), ReportError> {
    ensure_font()?;
    let Some(first) = panels.first() else {
        return Err(ReportError::Plot(
            "no variant reached any of the steps".into(),
        ));
    };
    let n = first.rows.len();
    let cols = panels
        .iter()
        .filter(|p| p.measure == first.measure)
        .count()
        .max(1);
    let rows = panels.len().div_ceil(cols);
    let longest = first
        .rows
        .iter()
        .map(|r| r.label.chars().count())
        .max()
        .unwrap_or(0);
    let label_width = (longest as u32 * 9 + 28).clamp(90, 280);
    let panel_height = 76 + 40 * n.max(2) as u32;
    let panel_width = if cols == 1 {
        LONE_PANEL_WIDTH
    } else {
        PANEL_WIDTH
    };
    let width = label_width + panel_width * cols as u32;
    let height = HEAD + panel_height * rows as u32;

    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let (head, body) = root.split_vertically(HEAD);
    let centred = |size: u32| {
        TextStyle::from(("sans-serif", size).into_font()).pos(Pos::new(HPos::Center, VPos::Top))
    };
    let mid = (width / 2) as i32;
    head.draw(&Text::new(title.to_string(), (mid, 8), centred(24)))
        .map_err(plot_err)?;
    let shown: Vec<&str> = published
        .iter()
        .filter(|p| {
            panels
                .iter()
                .any(|q| q.measure == Measure::ReturnAt && p.at(q.step).is_some())
        })
        .map(|p| p.label.as_str())
        .collect();
    let mut key = vec!["dots: seeds · bar: mean · line: 95 % bootstrap interval".to_string()];
    if !shown.is_empty() {
        key.push(format!("grey: {} (mean, band)", shown.join("; ")));
    }
    for (k, line) in key.into_iter().enumerate() {
        let y = 38 + 20 * k as i32;
        head.draw(&Text::new(
            line,
            (mid, y),
            centred(15).color(&BLACK.mix(0.7)),
        ))
        .map_err(plot_err)?;
    }

    let x_breaks: Vec<u32> = (1..cols as u32)
        .map(|c| label_width + panel_width * c)
        .collect();
    let y_breaks: Vec<u32> = (1..rows as u32).map(|r| panel_height * r).collect();
    let areas = body.split_by_breakpoints(x_breaks, y_breaks);
    for (i, (panel, area)) in panels.iter().zip(&areas).enumerate() {
        let marked = if panel.measure == Measure::ReturnAt {
            published.iter().filter_map(|p| p.at(panel.step)).collect()
        } else {
            Vec::new()
        };
        draw_panel(area, panel, &marked, i % cols == 0, label_width)?;
    }
    root.present().map_err(plot_err)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    published: &[(f64, f64, f64)],
    names: bool,
    label_width: u32,
) -> Result<(), ReportError> {
    let n = panel.rows.len();
    let (x0, x1) = bounds(
        panel
            .rows
            .iter()
            .flat_map(|r| {
                let ci = r.mean_ci.map(|(_, lo, hi)| [lo, hi]).into_iter().flatten();
                r.values.iter().copied().chain(ci)
            })
            .chain(published.iter().flat_map(|&(m, lo, hi)| [m, lo, hi]))
            // from zero, so that a gap reads against the returns' size (28 against 46 at 5000
            // steps is not the gap 300 against 490 is)
            .chain(std::iter::once(0.0)),
    );
    let top = n as f64 - 0.5;
    // the first variant on top, as in the legends
    let line_of = |i: usize| (n - 1 - i) as f64;
    let labels: Vec<String> = panel.rows.iter().map(|r| r.label.clone()).collect();
    let mut chart = ChartBuilder::on(area)
        .caption(caption(panel.measure, panel.step), ("sans-serif", 17))
        .margin(10)
        .margin_right(20)
        .x_label_area_size(30)
        .y_label_area_size(if names { label_width } else { 0 })
        .build_cartesian_2d(x0..x1, -0.5..top)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_labels(5)
        // a range n wide holds n ticks a whole unit apart: one on each variant's line
        .y_labels(n)
        .x_label_formatter(&|v| tick_on_axis(*v, x0, x1))
        .y_label_formatter(&|v| {
            let i = v.round();
            if (v - i).abs() < 1e-9 && (0.0..n as f64).contains(&i) {
                labels[n - 1 - i as usize].clone()
            } else {
                String::new()
            }
        })
        .label_style(("sans-serif", 15))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()
        .map_err(plot_err)?;
    for &(m, lo, hi) in published {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(lo, -0.5), (hi, top)],
                BLACK.mix(0.07).filled(),
            )))
            .map_err(plot_err)?;
        chart
            .draw_series(DashedLineSeries::new(
                vec![(m, -0.5), (m, top)],
                6,
                4,
                ShapeStyle::from(&BLACK.mix(0.5)).stroke_width(2),
            ))
            .map_err(plot_err)?;
    }
    for (i, row) in panel.rows.iter().enumerate() {
        draw_row(&mut chart, row, line_of(i), PALETTE[i % PALETTE.len()], x1)?;
    }
    Ok(())
}

type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn draw_row<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    row: &Row,
    y: f64,
    color: RGBColor,
    x1: f64,
) -> Result<(), ReportError> {
    if let Some((m, lo, hi)) = row.mean_ci {
        let line = color.stroke_width(2);
        let segments = [
            vec![(lo, y), (hi, y)],
            vec![(lo, y - 0.12), (lo, y + 0.12)],
            vec![(hi, y - 0.12), (hi, y + 0.12)],
        ];
        chart
            .draw_series(segments.into_iter().map(|s| PathElement::new(s, line)))
            .map_err(plot_err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(m, y - 0.34), (m, y + 0.34)],
                BLACK.stroke_width(3),
            )))
            .map_err(plot_err)?;
    }
    let complete = row.mean_ci.is_some();
    let k = row.values.len();
    chart
        .draw_series(row.values.iter().enumerate().map(|(j, &v)| {
            let style = if complete {
                color.mix(0.85).filled()
            } else {
                color.stroke_width(2)
            };
            Circle::new((v, y + offset(j, k)), 5, style)
        }))
        .map_err(plot_err)?;
    if !complete {
        let grey = BLACK.mix(0.7);
        let style = TextStyle::from(("sans-serif", 14).into_font())
            .pos(Pos::new(HPos::Right, VPos::Center))
            .color(&grey);
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{}/{} there", k, row.runs),
                (x1, y),
                style,
            )))
            .map_err(plot_err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_spread_over_half_a_line_and_one_sits_on_it() {
        assert_eq!(offset(0, 1), 0.0);
        assert_eq!(
            [offset(0, 3), offset(1, 3), offset(2, 3)],
            [-0.25, 0.0, 0.25]
        );
        assert_eq!(offset(0, 2), -0.25);
        assert_eq!(offset(1, 2), 0.25);
    }

    #[test]
    fn captions_name_the_step_as_the_axes_do() {
        assert_eq!(caption(Measure::ReturnAt, 25_000.0), "return at 25k");
        assert_eq!(
            caption(Measure::MeanReturnTo, 100_000.0),
            "mean return to 100k (area under the curve)"
        );
    }
}
