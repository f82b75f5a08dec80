//! Learning curves over seeds: mean and standard deviation of the evaluation return at each
//! evaluation step, and the summary numbers of the table (final return, area under the curve).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::runs::Run;

/// A variant's curve on the steps every one of its runs evaluated at.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    pub label: String,
    pub steps: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub seeds: usize,
    /// Per run: last evaluation return, and the area under its curve divided by its step range
    /// (the mean return over training, comparable across budgets).
    pub finals: Vec<f64>,
    pub aucs: Vec<f64>,
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    // Population standard deviation over seeds (shaded band of ± one std).
    let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, v.sqrt())
}

/// Trapezoid area under (steps, returns) divided by the step range; the single value when there
/// is one point.
pub fn normalized_auc(steps: &[f64], returns: &[f64]) -> f64 {
    if steps.len() < 2 {
        return returns.first().copied().unwrap_or(f64::NAN);
    }
    let mut area = 0.0;
    for i in 1..steps.len() {
        area += (steps[i] - steps[i - 1]) * (returns[i] + returns[i - 1]) / 2.0;
    }
    area / (steps[steps.len() - 1] - steps[0])
}

impl Curve {
    /// Aggregates `runs` on the evaluation steps they share (a run cut short shortens the curve).
    pub fn from_runs(label: &str, runs: &[Run]) -> Self {
        let mut steps: Vec<f64> = runs.first().map(|r| r.steps.clone()).unwrap_or_default();
        steps.retain(|s| runs.iter().all(|r| r.steps.contains(s)));
        let (mut mean, mut std) = (Vec::new(), Vec::new());
        for s in &steps {
            let at: Vec<f64> = runs
                .iter()
                .map(|r| r.returns[r.steps.iter().position(|x| x == s).unwrap()])
                .collect();
            let (m, d) = mean_std(&at);
            mean.push(m);
            std.push(d);
        }
        let finals = runs
            .iter()
            .map(|r| r.returns.last().copied().unwrap_or(f64::NAN))
            .collect();
        let aucs = runs
            .iter()
            .map(|r| normalized_auc(&r.steps, &r.returns))
            .collect();
        Self {
            label: label.to_string(),
            steps,
            mean,
            std,
            seeds: runs.len(),
            finals,
            aucs,
        }
    }
}

pub fn curves(groups: &BTreeMap<String, Vec<Run>>) -> Vec<Curve> {
    groups
        .iter()
        .map(|(label, runs)| Curve::from_runs(label, runs))
        .collect()
}

/// The Markdown table: one row per variant, final and AUC returns as mean ± std over seeds.
pub fn markdown_table(curves: &[Curve]) -> String {
    let mut s = String::from(
        "| variant | seeds | final return | AUC return | last step |\n|---|---:|---:|---:|---:|\n",
    );
    for c in curves {
        let (fm, fs) = mean_std(&c.finals);
        let (am, as_) = mean_std(&c.aucs);
        let last = c.steps.last().copied().unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {} | {} | {fm:.1} ± {fs:.1} | {am:.1} ± {as_:.1} | {last:.0} |",
            c.label, c.seeds
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(steps: &[f64], returns: &[f64]) -> Run {
        Run::from_curve(steps, returns)
    }

    #[test]
    fn mean_std_auc_and_table() {
        let runs = [
            run(&[0.0, 10.0, 20.0], &[0.0, 10.0, 20.0]),
            run(&[0.0, 10.0, 20.0], &[0.0, 30.0, 40.0]),
        ];
        let c = Curve::from_runs("dembpo", &runs);
        assert_eq!(c.mean, vec![0.0, 20.0, 30.0]);
        assert_eq!(c.std, vec![0.0, 10.0, 10.0]);
        assert_eq!(c.finals, vec![20.0, 40.0]);
        assert_eq!(c.aucs, vec![10.0, 25.0]);
        let t = markdown_table(&[c]);
        assert!(
            t.contains("| dembpo | 2 | 30.0 ± 10.0 | 17.5 ± 7.5 | 20 |"),
            "{t}"
        );
    }

    #[test]
    fn a_short_run_shortens_the_curve() {
        let runs = [
            run(&[0.0, 10.0, 20.0], &[1.0, 2.0, 3.0]),
            run(&[0.0, 10.0], &[1.0, 4.0]),
        ];
        let c = Curve::from_runs("x", &runs);
        assert_eq!(c.steps, vec![0.0, 10.0]);
        assert_eq!(c.mean, vec![1.0, 3.0]);
    }
}
