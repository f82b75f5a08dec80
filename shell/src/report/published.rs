//! A learning curve someone else published (a paper's figure, another implementation's runs),
//! drawn beside ours and quoted in the table: a CSV file `step,mean,low,high`, one row per point
//! that was read off the source, `low`–`high` its band (e.g. mean ± one standard deviation).
//!
//! Only the points in the file are quoted; nothing is interpolated into the table. The figure
//! joins them by straight lines, as any plot of the same points would.

use std::fmt::Write as _;
use std::path::Path;

use super::ReportError;
use super::csv_table::Table;
use super::runs::Run;
use super::stats::{every_seed, mean, return_at};

/// The columns a published-curve file must have, in any order.
pub const COLUMNS: [&str; 4] = ["step", "mean", "low", "high"];

/// A published curve: its points in increasing step order, each with its band.
#[derive(Clone, Debug, PartialEq)]
pub struct PublishedCurve {
    pub label: String,
    pub steps: Vec<f64>,
    pub mean: Vec<f64>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

impl PublishedCurve {
    /// Reads `path` (see the module notes) under the legend label `label`.
    pub fn read(path: &Path, label: &str) -> Result<Self, ReportError> {
        let table = Table::read(path)?;
        Self::from_table(&table, label, &path.display().to_string())
    }

    /// Checks `table` (from the file `name`): the four columns, at least two points, every
    /// value finite, steps ≥ 0 and strictly increasing, and `low ≤ mean ≤ high` at each point.
    pub fn from_table(table: &Table, label: &str, name: &str) -> Result<Self, ReportError> {
        let bad = |what: String| ReportError::Format {
            path: name.to_string(),
            what,
        };
        let mut cols = Vec::with_capacity(COLUMNS.len());
        for c in COLUMNS {
            cols.push(table.column(c).ok_or_else(|| {
                bad(format!(
                    "a published curve needs the columns {}; '{c}' is missing",
                    COLUMNS.join(",")
                ))
            })?);
        }
        let [steps, mean, low, high]: [Vec<f64>; 4] = cols.try_into().expect("four columns");
        if steps.len() < 2 {
            return Err(bad(format!(
                "a published curve needs at least 2 points, found {}",
                steps.len()
            )));
        }
        for i in 0..steps.len() {
            let row = i + 1;
            for (c, v) in COLUMNS.iter().zip([steps[i], mean[i], low[i], high[i]]) {
                if !v.is_finite() {
                    return Err(bad(format!("row {row}: {c} is not a number")));
                }
            }
            if steps[i] < 0.0 {
                return Err(bad(format!("row {row}: step {} is negative", steps[i])));
            }
            if i > 0 && steps[i] <= steps[i - 1] {
                return Err(bad(format!(
                    "row {row}: step {} does not come after {} (steps must increase)",
                    steps[i],
                    steps[i - 1]
                )));
            }
            if !(low[i] <= mean[i] && mean[i] <= high[i]) {
                return Err(bad(format!(
                    "row {row}: the band {}–{} does not hold the mean {}",
                    low[i], high[i], mean[i]
                )));
            }
        }
        Ok(Self {
            label: label.to_string(),
            steps,
            mean,
            low,
            high,
        })
    }

    /// `(mean, low, high)` at `step` when the file has a point there.
    pub fn at(&self, step: f64) -> Option<(f64, f64, f64)> {
        self.steps
            .iter()
            .position(|&s| s == step)
            .map(|i| (self.mean[i], self.low[i], self.high[i]))
    }

    /// The curve within steps `x0..=x1`, as `(step, mean, low, high)` points for drawing: the
    /// file's points inside, and where the curve runs on past an end, the point on the straight
    /// segment at that end. Empty when the curve lies wholly outside.
    pub fn clipped(&self, x0: f64, x1: f64) -> Vec<(f64, f64, f64, f64)> {
        let n = self.steps.len();
        let point = |i: usize| (self.steps[i], self.mean[i], self.low[i], self.high[i]);
        let on_segment = |i: usize, x: f64| {
            let (a, b) = (point(i), point(i + 1));
            let t = (x - a.0) / (b.0 - a.0);
            let lerp = |p: f64, q: f64| p + (q - p) * t;
            (x, lerp(a.1, b.1), lerp(a.2, b.2), lerp(a.3, b.3))
        };
        if x1 < x0 || self.steps[n - 1] < x0 || self.steps[0] > x1 {
            return Vec::new();
        }
        let mut out = Vec::with_capacity(n + 2);
        for i in 0..n {
            let s = self.steps[i];
            if s < x0 && i + 1 < n && self.steps[i + 1] > x0 {
                out.push(on_segment(i, x0));
            }
            if (x0..=x1).contains(&s) {
                out.push(point(i));
            }
            if s < x1 && i + 1 < n && self.steps[i + 1] > x1 {
                out.push(on_segment(i, x1));
            }
        }
        out
    }
}

/// The published points as a Markdown table, one row per curve and step: at the steps of `at`
/// where a curve has a point, or at all its points when `at` is empty; then, per variant of
/// `ours` (label and runs), the mean over its seeds of [`return_at`] that step and where it lies
/// against the published band (`below band`, `in band`, `above band`; `—` with how many runs got
/// there when not all did). Empty when there are no curves.
pub fn published_table(
    published: &[PublishedCurve],
    at: &[f64],
    ours: &[(&str, &[Run])],
) -> String {
    if published.is_empty() {
        return String::new();
    }
    let mut md = String::from("| published curve | step | return | band (as published) |");
    for (label, _) in ours {
        let _ = write!(md, " {label}: mean |");
    }
    md.push_str("\n|---|---:|---:|---:|");
    md.push_str(&"---:|".repeat(ours.len()));
    md.push('\n');
    for p in published {
        let steps: Vec<f64> = if at.is_empty() {
            p.steps.clone()
        } else {
            at.to_vec()
        };
        for step in steps {
            let point = p.at(step);
            let cell = match point {
                Some((mean, low, high)) => format!("{mean:.0} | {low:.0} – {high:.0}"),
                None => "— | —".to_string(),
            };
            let _ = write!(md, "| {} | {step:.0} | {cell} |", p.label);
            for (_, runs) in ours {
                let _ = write!(md, " {} |", against(runs, step, point));
            }
            md.push('\n');
        }
    }
    md
}

/// A variant's cell in [`published_table`]: its mean return at `step` and, when the curve has a
/// point there, which side of the band it falls on.
fn against(runs: &[Run], step: f64, point: Option<(f64, f64, f64)>) -> String {
    let values = match every_seed(runs, |r| return_at(r, step)) {
        Ok(values) => values,
        Err(cell) => return cell,
    };
    let mean = mean(&values);
    match point {
        Some((_, low, _)) if mean < low => format!("{mean:.1} (below band)"),
        Some((_, _, high)) if mean > high => format!("{mean:.1} (above band)"),
        Some(_) => format!("{mean:.1} (in band)"),
        None => format!("{mean:.1}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<PublishedCurve, ReportError> {
        let t = Table::parse(text, "p.csv")?;
        PublishedCurve::from_table(&t, "paper", "p.csv")
    }

    #[test]
    fn reads_points_in_any_column_order() {
        let c = parse("step,low,mean,high\n25000,360,600,810\n50000,850,1700,2550\n").unwrap();
        assert_eq!(c.steps, vec![25_000.0, 50_000.0]);
        assert_eq!(c.mean, vec![600.0, 1700.0]);
        assert_eq!(c.at(50_000.0), Some((1700.0, 850.0, 2550.0)));
        assert_eq!(c.at(30_000.0), None);
    }

    #[test]
    fn refuses_what_is_not_a_curve() {
        for (text, why) in [
            (
                "step,mean,high\n1,2,3\n2,3,4\n",
                "p.csv: a published curve needs the columns step,mean,low,high; 'low' is missing",
            ),
            (
                "step,mean,low,high\n1,2,1,3\n",
                "p.csv: a published curve needs at least 2 points, found 1",
            ),
            (
                "step,mean,low,high\n1,2,1,3\n2,x,1,3\n",
                "p.csv: row 2: mean is not a number",
            ),
            (
                "step,mean,low,high\n-1,2,1,3\n2,2,1,3\n",
                "p.csv: row 1: step -1 is negative",
            ),
            (
                "step,mean,low,high\n5,2,1,3\n5,2,1,3\n",
                "p.csv: row 2: step 5 does not come after 5 (steps must increase)",
            ),
            (
                "step,mean,low,high\n1,2,1,3\n2,5,1,3\n",
                "p.csv: row 2: the band 1–3 does not hold the mean 5",
            ),
        ] {
            assert_eq!(parse(text).unwrap_err().to_string(), why, "{text}");
        }
    }

    #[test]
    fn table_quotes_points_only() {
        let c = parse("step,mean,low,high\n25000,600,360,810\n50000,1700,850,2550\n").unwrap();
        assert_eq!(
            published_table(std::slice::from_ref(&c), &[25_000.0, 30_000.0], &[]),
            "| published curve | step | return | band (as published) |\n|---|---:|---:|---:|\n\
             | paper | 25000 | 600 | 360 – 810 |\n| paper | 30000 | — | — |\n"
        );
        assert!(
            published_table(std::slice::from_ref(&c), &[], &[])
                .contains("| paper | 50000 | 1700 | 850 – 2550 |")
        );
        assert_eq!(published_table(&[], &[25_000.0], &[]), "");
    }

    #[test]
    fn each_variant_is_placed_against_the_band() {
        let c = parse("step,mean,low,high\n25000,600,360,810\n50000,1700,850,2550\n").unwrap();
        let run = |r25: f64, r50: f64| Run::from_curve(&[25_000.0, 50_000.0], &[r25, r50]);
        // means at 25k: 300 (below), 600 (in), 1200 (above); at 50k 1900, 1900, and one run short
        let low = [run(200.0, 1800.0), run(400.0, 2000.0)];
        let level = [run(600.0, 1900.0)];
        let high = [run(1200.0, 1900.0), Run::from_curve(&[25_000.0], &[1200.0])];
        let ours: [(&str, &[Run]); 3] = [("low", &low), ("level", &level), ("high", &high)];
        assert_eq!(
            published_table(
                std::slice::from_ref(&c),
                &[25_000.0, 50_000.0, 60_000.0],
                &ours
            ),
            "| published curve | step | return | band (as published) | low: mean | level: mean | high: mean |\n\
             |---|---:|---:|---:|---:|---:|---:|\n\
             | paper | 25000 | 600 | 360 – 810 | 300.0 (below band) | 600.0 (in band) | 1200.0 (above band) |\n\
             | paper | 50000 | 1700 | 850 – 2550 | 1900.0 (in band) | 1900.0 (in band) | — (1/2 there) |\n\
             | paper | 60000 | — | — | — (0/2 there) | — (0/1 there) | — (0/2 there) |\n"
        );
    }

    #[test]
    fn clipping_keeps_inner_points_and_cuts_segments_at_the_ends() {
        let c = parse("step,mean,low,high\n0,0,0,0\n100,100,50,150\n200,300,200,400\n").unwrap();
        // inside: all points
        assert_eq!(c.clipped(0.0, 200.0).len(), 3);
        // cut at both ends of the first and second segments
        assert_eq!(
            c.clipped(50.0, 150.0),
            vec![
                (50.0, 50.0, 25.0, 75.0),
                (100.0, 100.0, 50.0, 150.0),
                (150.0, 200.0, 125.0, 275.0)
            ]
        );
        // an end exactly on a point adds nothing
        assert_eq!(c.clipped(100.0, 100.0), vec![(100.0, 100.0, 50.0, 150.0)]);
        // wholly outside
        assert!(c.clipped(250.0, 300.0).is_empty());
        assert!(c.clipped(-50.0, -10.0).is_empty());
    }
}
