//! The statistics a comparison over seeds is read by (issue 19): the mean with a 95 % percentile
//! bootstrap interval, the interquartile mean where there are enough seeds, each variant's
//! return at chosen steps, and the steps it needs to reach chosen returns.
//!
//! The bootstrap resamples the seeds with replacement [`RESAMPLES`] times from a fixed RNG seed,
//! so a table is the same bytes every time it is regenerated. With 3 seeds there are only 10
//! distinct resamples, so the interval is coarse: it says how far apart the seeds are, not more.

use std::fmt::Write as _;

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::curves::{Curve, normalized_auc};
use super::runs::Run;

/// Bootstrap resamples per interval.
pub const RESAMPLES: usize = 10_000;

/// The interquartile mean is reported from this many seeds on (below it, it is the mean of one
/// or two middle values and says nothing the mean does not).
pub const IQM_MIN_SEEDS: usize = 5;

/// The mean of `xs` (NaN when empty): [`mean_ci95`]'s point estimate, without the bootstrap.
pub fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// Mean of `xs` and its 95 % percentile bootstrap interval `(mean, low, high)`; NaNs for no
/// values.
pub fn mean_ci95(xs: &[f64]) -> (f64, f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let n = xs.len();
    let mean = mean(xs);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let mut means: Vec<f64> = (0..RESAMPLES)
        .map(|_| (0..n).map(|_| xs[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    (mean, quantile(&means, 0.025), quantile(&means, 0.975))
}

/// The `q` quantile of sorted `xs`, linearly interpolated between order statistics (numpy's
/// default).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Interquartile mean: the mean of what is left after cutting ⌊n/4⌋ values from each end of the
/// sorted values (`scipy.stats.trim_mean(xs, 0.25)`, as rliable reports it); `None` below
/// [`IQM_MIN_SEEDS`] values.
pub fn iqm(xs: &[f64]) -> Option<f64> {
    if xs.len() < IQM_MIN_SEEDS {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let cut = v.len() / 4;
    let mid = &v[cut..v.len() - cut];
    Some(mid.iter().sum::<f64>() / mid.len() as f64)
}

/// A run's return at env step `step`: its last evaluation at or before `step`, if it trained
/// that far.
pub fn return_at(run: &Run, step: f64) -> Option<f64> {
    if run.steps.last().is_none_or(|&last| last < step) {
        return None;
    }
    run.steps
        .iter()
        .rposition(|&s| s <= step)
        .map(|i| run.returns[i])
}

/// The area under a run's curve from its first evaluation to env step `step` (its evaluations
/// at or before `step`), divided by that range: its mean return over those steps, comparable
/// between variants at equal steps; `None` if it did not train that far.
pub fn auc_until(run: &Run, step: f64) -> Option<f64> {
    return_at(run, step)?;
    let n = run.steps.partition_point(|&s| s <= step);
    Some(normalized_auc(&run.steps[..n], &run.returns[..n]))
}

/// The first evaluation step at which `returns` reaches `threshold`.
pub fn first_reaching(steps: &[f64], returns: &[f64], threshold: f64) -> Option<f64> {
    steps
        .iter()
        .zip(returns)
        .find(|&(_, &r)| r >= threshold)
        .map(|(&s, _)| s)
}

/// The statistics table: per variant, the final return's mean with its 95 % bootstrap interval
/// (and IQM from [`IQM_MIN_SEEDS`] seeds), the return at each step of `at`, and for each return
/// of `thresholds` the first step at which the mean curve reaches it with how many seeds reach
/// it on their own. `runs[i]` are the runs of `curves[i]`.
pub fn statistics_table(
    curves: &[Curve],
    runs: &[&[Run]],
    at: &[f64],
    thresholds: &[f64],
) -> String {
    let mut head = String::from("| variant | seeds | final return, mean [95 % CI] | IQM |");
    let mut rule = String::from("|---|---:|---:|---:|");
    for s in at {
        let _ = write!(head, " return at {s:.0} |");
        rule.push_str("---:|");
    }
    for t in thresholds {
        let _ = write!(head, " steps to {t:.0} |");
        rule.push_str("---:|");
    }
    let mut out = format!("{head}\n{rule}\n");
    for (c, runs) in curves.iter().zip(runs) {
        let (m, lo, hi) = mean_ci95(&c.finals);
        let iqm = iqm(&c.finals).map_or("—".to_string(), |v| format!("{v:.1}"));
        let _ = write!(
            out,
            "| {} | {} | {m:.1} [{lo:.1}, {hi:.1}] | {iqm} |",
            c.label, c.seeds
        );
        for &s in at {
            let _ = write!(out, " {} |", over_seeds(runs, |r| return_at(r, s)));
        }
        for &t in thresholds {
            let alone = runs
                .iter()
                .filter(|r| first_reaching(&r.steps, &r.returns, t).is_some())
                .count();
            let cell = first_reaching(&c.steps, &c.mean, t)
                .map_or("not reached".to_string(), |s| format!("{s:.0}"));
            let _ = write!(out, " {cell} ({alone}/{}) |", runs.len());
        }
        out.push('\n');
    }
    out
}

/// `value` of every run, or the table cell that says how many runs have one when not all do
/// (a run that did not train that far): `— (k/n there)`.
pub(super) fn every_seed(
    runs: &[Run],
    value: impl Fn(&Run) -> Option<f64>,
) -> Result<Vec<f64>, String> {
    let vals: Vec<f64> = runs.iter().filter_map(value).collect();
    if vals.is_empty() || vals.len() < runs.len() {
        return Err(format!("— ({}/{} there)", vals.len(), runs.len()));
    }
    Ok(vals)
}

/// A table cell: the mean of `value` over `runs` with its 95 % bootstrap interval, or
/// [`every_seed`]'s cell when not all runs have one.
fn over_seeds(runs: &[Run], value: impl Fn(&Run) -> Option<f64>) -> String {
    match every_seed(runs, value) {
        Ok(vals) => {
            let (m, lo, hi) = mean_ci95(&vals);
            format!("{m:.1} [{lo:.1}, {hi:.1}]")
        }
        Err(cell) => cell,
    }
}

/// One value of each run per column, in Markdown: per variant and column, [`over_seeds`] of the
/// column's value. Empty without columns.
type Column = (String, Box<dyn Fn(&Run) -> Option<f64>>);
fn seed_table(curves: &[Curve], runs: &[&[Run]], columns: &[Column]) -> String {
    if columns.is_empty() {
        return String::new();
    }
    let mut out = String::from("| variant | seeds |");
    for (head, _) in columns {
        let _ = write!(out, " {head} |");
    }
    out.push_str("\n|---|---:|");
    out.push_str(&"---:|".repeat(columns.len()));
    out.push('\n');
    for (c, runs) in curves.iter().zip(runs) {
        let _ = write!(out, "| {} | {} |", c.label, c.seeds);
        for (_, value) in columns {
            let _ = write!(out, " {} |", over_seeds(runs, value));
        }
        out.push('\n');
    }
    out
}

/// The area table: per variant, for each step of `at`, [`auc_until`] that step as its mean
/// with a 95 % bootstrap interval over seeds (`—` with how many runs got there when not all
/// did); empty without steps. `runs[i]` are the runs of `curves[i]`.
pub fn area_table(curves: &[Curve], runs: &[&[Run]], at: &[f64]) -> String {
    let columns: Vec<Column> = at
        .iter()
        .map(|&s| -> Column {
            (
                format!("mean return to {s:.0} (AUC) [95 % CI]"),
                Box::new(move |r: &Run| auc_until(r, s)),
            )
        })
        .collect();
    seed_table(curves, runs, &columns)
}

/// The reaching table: per variant, for each return of `thresholds`, the first evaluation step
/// at which each seed's own curve reaches it, as their mean with a 95 % bootstrap interval
/// (`—` with how many seeds reach it when not all do: a mean over those alone would flatter the
/// variant). The statistics table's "steps to" column is where the *mean* curve first gets
/// there, which one seed's high evaluation can bring forward. Empty without thresholds.
pub fn reaching_table(curves: &[Curve], runs: &[&[Run]], thresholds: &[f64]) -> String {
    let columns: Vec<Column> = thresholds
        .iter()
        .map(|&t| -> Column {
            (
                format!("first step a seed reaches {t:.0}, mean [95 % CI]"),
                Box::new(move |r: &Run| first_reaching(&r.steps, &r.returns, t)),
            )
        })
        .collect();
    seed_table(curves, runs, &columns)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(steps: &[f64], returns: &[f64]) -> Run {
        Run::from_curve(steps, returns)
    }

    #[test]
    fn bootstrap_interval_of_constant_and_two_point_data() {
        assert_eq!(mean_ci95(&[7.0, 7.0, 7.0]), (7.0, 7.0, 7.0));
        // Resample means of {0, 10}: 0, 5, 10 with probabilities ¼, ½, ¼, so the 2.5 % and
        // 97.5 % quantiles are the extremes.
        assert_eq!(mean_ci95(&[0.0, 10.0]), (5.0, 0.0, 10.0));
        let (m, lo, hi) = mean_ci95(&[100.0, 300.0, 200.0, 1000.0, 250.0]);
        assert!((m - 370.0).abs() < 1e-9);
        assert!(100.0 <= lo && lo < m && m < hi && hi <= 1000.0, "{lo} {hi}");
        // the same bytes every time
        assert_eq!(
            mean_ci95(&[100.0, 300.0, 200.0, 1000.0, 250.0]),
            (m, lo, hi)
        );
        assert!(mean_ci95(&[]).0.is_nan());
    }

    #[test]
    fn interquartile_mean_cuts_a_quarter_from_each_end() {
        assert_eq!(iqm(&[1.0, 2.0, 3.0, 4.0]), None);
        // n = 5: cut 1 from each end → mean of 2, 3, 4
        assert_eq!(iqm(&[5.0, 1.0, 3.0, 2.0, 4.0]), Some(3.0));
        // n = 8: cut 2 from each end → mean of 3, 4, 5, 6
        assert_eq!(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]), Some(4.5));
    }

    /// Evaluations at 0, 1000, 2000 and 3000 steps.
    fn four_evaluations() -> Run {
        run(
            &[0.0, 1000.0, 2000.0, 3000.0],
            &[10.0, 500.0, 1200.0, 900.0],
        )
    }

    #[test]
    fn return_at_and_first_reaching() {
        let r = four_evaluations();
        assert_eq!(return_at(&r, 2000.0), Some(1200.0));
        assert_eq!(return_at(&r, 2500.0), Some(1200.0));
        assert_eq!(return_at(&r, 3500.0), None);
        assert_eq!(first_reaching(&r.steps, &r.returns, 1000.0), Some(2000.0));
        assert_eq!(first_reaching(&r.steps, &r.returns, 2000.0), None);
    }

    #[test]
    fn the_area_to_a_step_uses_the_evaluations_up_to_it() {
        let r = four_evaluations();
        // (0–1000: 255, 1000–2000: 850) · 1000 / 2000
        assert_eq!(auc_until(&r, 2000.0), Some(552.5));
        // between evaluations: up to the last one before the step
        assert_eq!(auc_until(&r, 2500.0), Some(552.5));
        assert_eq!(auc_until(&r, 3000.0), Some((255.0 + 850.0 + 1050.0) / 3.0));
        assert_eq!(auc_until(&r, 3500.0), None);
        let short = run(&[0.0, 1000.0], &[10.0, 30.0]);
        let long = run(&[0.0, 1000.0, 2000.0], &[10.0, 50.0, 90.0]);
        let (a, b) = (run(&[0.0, 1000.0, 2000.0], &[0.0, 0.0, 0.0]), long.clone());
        let curves = [
            Curve::from_runs("x", &[short.clone(), long.clone()]),
            Curve::from_runs("y", &[a.clone(), b.clone()]),
        ];
        let t = area_table(&curves, &[&[short, long], &[a, b]], &[1000.0, 2000.0]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(
            lines[0],
            "| variant | seeds | mean return to 1000 (AUC) [95 % CI] | mean return to 2000 (AUC) [95 % CI] |"
        );
        // x at 1000: 20 and 30; at 2000 only one of its two runs is there
        assert_eq!(lines[2], "| x | 2 | 25.0 [20.0, 30.0] | — (1/2 there) |");
        // y at 2000: 0 and (30 + 70) / 2 = 50
        assert_eq!(lines[3], "| y | 2 | 15.0 [0.0, 30.0] | 25.0 [0.0, 50.0] |");
        assert_eq!(area_table(&curves, &[], &[]), "");
    }

    #[test]
    fn each_seed_reaches_a_return_on_its_own_curve() {
        // x's seeds reach 100 at 1000 and 2000; the mean curve (50, 100, 100) gets there at 2000
        let early = run(&[1000.0, 2000.0, 3000.0], &[100.0, 100.0, 100.0]);
        let late = run(&[1000.0, 2000.0, 3000.0], &[0.0, 100.0, 100.0]);
        let never = run(&[1000.0, 2000.0, 3000.0], &[0.0, 10.0, 20.0]);
        let curves = [
            Curve::from_runs("x", &[early.clone(), late.clone()]),
            Curve::from_runs("y", &[early.clone(), never.clone()]),
        ];
        let t = reaching_table(
            &curves,
            &[&[early.clone(), late], &[early, never]],
            &[100.0],
        );
        assert_eq!(
            t,
            "| variant | seeds | first step a seed reaches 100, mean [95 % CI] |\n|---|---:|---:|\n\
             | x | 2 | 1500.0 [1000.0, 2000.0] |\n| y | 2 | — (1/2 there) |\n"
        );
        assert_eq!(reaching_table(&curves, &[], &[]), "");
    }

    #[test]
    fn the_table_has_a_column_per_step_and_threshold() {
        let runs = [
            run(&[0.0, 10.0, 20.0], &[0.0, 10.0, 20.0]),
            run(&[0.0, 10.0, 20.0], &[0.0, 30.0, 40.0]),
        ];
        let c = Curve::from_runs("dembpo", &runs);
        let t = statistics_table(&[c], &[&runs], &[10.0, 30.0], &[25.0, 50.0]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(
            lines[0],
            "| variant | seeds | final return, mean [95 % CI] | IQM | return at 10 | return at 30 | steps to 25 | steps to 50 |"
        );
        // mean curve 0, 20, 30: reaches 25 at step 20, where one seed alone reached it at 10
        assert_eq!(
            lines[2],
            "| dembpo | 2 | 30.0 [20.0, 40.0] | — | 20.0 [10.0, 30.0] | — (0/2 there) | 20 (1/2) | not reached (0/2) |"
        );
    }
}
