//! The model-based diagnostics `dembpo plot` draws from `model.csv`: per run, one figure per
//! group of columns and one per share of two columns; per study, the episode ends' share of
//! each variant's model data, the mean over its runs (what DEMBPO's adaptive split used to drop,
//! docs/rollout.md §1).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::ReportError;
use super::csv_table::Table;
use super::plot::lines_png;
use super::runs::Run;

/// A figure to write and how drawing it went.
pub type Picture = (PathBuf, Result<(), ReportError>);

/// Groups of `model.csv` columns drawn together, with their file name and axis label.
const MODEL_FIGURES: [(&str, &str, &[&str]); 8] = [
    ("model-lambda.png", "λ(t)", &["model/lambda"]),
    (
        "model-w2.png",
        "W2² (standardised units)",
        &[
            "model/bias_w2_before",
            "model/bias_w2_after",
            "model/shift_w2_before",
            "model/shift_w2_after",
        ],
    ),
    (
        "model-rollouts.png",
        "fraction",
        &[
            "rollout/backward_fraction",
            "rollout/pool_backward_fraction",
        ],
    ),
    (
        "model-kept.png",
        "imagined transitions kept",
        &["rollout/kept"],
    ),
    (
        "model-split.png",
        "steps per start state",
        &[
            "rollout/split_forward_mean",
            "rollout/split_backward_mean",
            "rollout/forward_mean_length",
            "rollout/backward_mean_length",
        ],
    ),
    (
        "model-growth.png",
        "open-loop error growth per step",
        &["model/forward_growth", "model/backward_growth"],
    ),
    (
        "model-open-loop-error.png",
        "open-loop error (standardised RMS)",
        &[
            "model/forward_error_1",
            "model/forward_error_h",
            "model/backward_error_1",
            "model/backward_error_h",
        ],
    ),
    (
        "model-stage2-holdout.png",
        "elite holdout MSE (standardised)",
        &[
            "model/holdout_mse",
            "model/stage2_holdout_mse_before",
            "model/stage2_holdout_mse",
        ],
    ),
];

/// Figures of one `model.csv` column as a share of another, in percent: (file, axis label,
/// series name, numerator, denominator).
const SHARE_FIGURES: [(&str, &str, &str, &str, &str); 1] = [(
    // what the adaptive split's terminal rule is about (docs/rollout.md §1, step 5)
    "model-episode-ends.png",
    "episode ends, % of the transitions kept",
    "rollout/terminal ÷ rollout/kept",
    "rollout/terminal",
    "rollout/kept",
)];

/// The share figure the study draws for all its variants at once.
const EPISODE_ENDS: usize = 0;

/// `num` as a percentage of `den`, per round of `t`: (step, %), or `None` when the table lacks
/// a column. A round whose `den` is 0 gives a non-finite share, which the figure leaves out.
pub fn share_points(t: &Table, num: &str, den: &str) -> Option<Vec<(f64, f64)>> {
    let (x, n, d) = (t.column("step")?, t.column(num)?, t.column(den)?);
    Some(
        x.into_iter()
            .zip(n.iter().zip(&d).map(|(n, d)| 100.0 * n / d))
            .collect(),
    )
}

/// The run's figures, written into `dir` (none when it has no `model.csv`). A column the run
/// never fills (e.g. the split of a forward rollout) is left out of its figure, and a figure
/// with nothing left is not drawn.
pub fn run_figures(dir: &Path, label: &str) -> Result<Vec<Picture>, ReportError> {
    let model_csv = dir.join("model.csv");
    if !model_csv.is_file() {
        return Ok(Vec::new());
    }
    let t = Table::read(&model_csv)?;
    let Some(x) = t.column("step") else {
        return Ok(Vec::new());
    };
    let columns = MODEL_FIGURES.iter().map(|&(file, y_label, cols)| {
        let series = cols
            .iter()
            .filter_map(|c| {
                let ys = t.column(c)?;
                Some((c.to_string(), x.iter().copied().zip(ys).collect()))
            })
            .collect::<Vec<_>>();
        (file, y_label, series)
    });
    let shares = SHARE_FIGURES
        .iter()
        .map(|&(file, y_label, name, num, den)| {
            let series = share_points(&t, num, den)
                .map(|points| (name.to_string(), points))
                .into_iter()
                .collect::<Vec<_>>();
            (file, y_label, series)
        });
    let mut pictures = Vec::new();
    for (file, y_label, series) in columns.chain(shares) {
        let series: Vec<(String, Vec<(f64, f64)>)> = series
            .into_iter()
            .filter(|(_, points)| points.iter().any(|(_, y)| y.is_finite()))
            .collect();
        if series.is_empty() {
            continue;
        }
        let path = dir.join(file);
        let picture = lines_png(
            &path,
            &format!("{label}: {y_label}"),
            "environment steps",
            y_label,
            &series,
        );
        pictures.push((path, picture));
    }
    Ok(pictures)
}

/// The mean over runs at each step every run has reached, in step order.
pub fn mean_over_runs(runs: &[Vec<(f64, f64)>]) -> Vec<(f64, f64)> {
    let Some((first, rest)) = runs.split_first() else {
        return Vec::new();
    };
    first
        .iter()
        .filter_map(|&(step, y)| {
            let others: Option<Vec<f64>> = rest
                .iter()
                .map(|r| r.iter().find(|(s, _)| *s == step).map(|&(_, y)| y))
                .collect();
            let others = others?;
            let n = (others.len() + 1) as f64;
            Some((step, (y + others.iter().sum::<f64>()) / n))
        })
        .collect()
}

/// `episode-ends.png` in `out`: per variant with model data, the mean over its runs of the
/// episode ends' share of the transitions kept; `None` when no run has that data.
pub fn study_episode_ends(
    out: &Path,
    groups: &BTreeMap<String, Vec<Run>>,
) -> Result<Option<Picture>, ReportError> {
    let (_, y_label, _, num, den) = SHARE_FIGURES[EPISODE_ENDS];
    let mut series = Vec::new();
    for (label, runs) in groups {
        let mut per_run = Vec::new();
        for run in runs {
            let model_csv = run.dir.join("model.csv");
            if !model_csv.is_file() {
                continue;
            }
            if let Some(points) = share_points(&Table::read(&model_csv)?, num, den) {
                per_run.push(points);
            }
        }
        let mean = mean_over_runs(&per_run);
        if mean.iter().any(|(_, y)| y.is_finite()) {
            series.push((format!("{label} (n={})", per_run.len()), mean));
        }
    }
    if series.is_empty() {
        return Ok(None);
    }
    let path = out.join("episode-ends.png");
    let picture = lines_png(
        &path,
        "episode ends in the model data, mean over seeds",
        "environment steps",
        y_label,
        &series,
    );
    Ok(Some((path, picture)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_are_percentages_per_round() {
        let t = Table::parse(
            "round,step,rollout/kept,rollout/terminal\n0,5000,100000,2500\n1,5250,0,0\n",
            "model.csv",
        )
        .unwrap();
        let points = share_points(&t, "rollout/terminal", "rollout/kept").unwrap();
        assert_eq!(points[0], (5000.0, 2.5));
        assert!(!points[1].1.is_finite());
        assert!(share_points(&t, "rollout/terminal", "rollout/none").is_none());
    }

    #[test]
    fn the_mean_is_taken_where_every_run_has_a_value() {
        let a = vec![(1.0, 1.0), (2.0, 2.0), (3.0, 3.0)];
        let b = vec![(1.0, 3.0), (2.0, 4.0)];
        assert_eq!(mean_over_runs(&[a.clone(), b]), [(1.0, 2.0), (2.0, 3.0)]);
        assert_eq!(mean_over_runs(std::slice::from_ref(&a)), a);
        assert!(mean_over_runs(&[]).is_empty());
    }
}
