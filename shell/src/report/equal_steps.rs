//! The variants side by side at chosen env steps, seed by seed: each run's return at the step
//! and its mean return up to it (the area under its curve), with the mean and 95 % bootstrap
//! interval over seeds. These are the numbers of the statistics and area tables (`stats`),
//! laid out for the strip figure (`strip_plot`).

use super::runs::Run;
use super::stats::{auc_until, mean_ci95, return_at};

/// What a panel measures at its step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Measure {
    /// The evaluation at the step ([`return_at`]).
    ReturnAt,
    /// The area under the curve to the step, divided by its range ([`auc_until`]).
    MeanReturnTo,
}

impl Measure {
    pub const ALL: [Measure; 2] = [Measure::ReturnAt, Measure::MeanReturnTo];

    fn of(self, run: &Run, step: f64) -> Option<f64> {
        match self {
            Measure::ReturnAt => return_at(run, step),
            Measure::MeanReturnTo => auc_until(run, step),
        }
    }
}

/// One variant in a panel.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub label: String,
    /// The value of each run that trained that far, in seed order.
    pub values: Vec<f64>,
    /// How many runs the variant has.
    pub runs: usize,
    /// Mean, low, high over seeds; `None` unless every run got there.
    pub mean_ci: Option<(f64, f64, f64)>,
}

/// One measure at one step, a row per variant.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    pub measure: Measure,
    pub step: f64,
    pub rows: Vec<Row>,
}

/// The panels for `at`: each measure at each step where at least one variant has every run
/// there (a later stage not yet reached draws nothing), measures in [`Measure::ALL`]'s order,
/// then steps in `at`'s order. `groups` are the variants' labels and runs, in the figures'
/// order (their colours).
pub fn equal_steps(groups: &[(&str, &[Run])], at: &[f64]) -> Vec<Panel> {
    let reached = |step: f64| {
        groups
            .iter()
            .any(|(_, runs)| !runs.is_empty() && runs.iter().all(|r| return_at(r, step).is_some()))
    };
    let steps: Vec<f64> = at.iter().copied().filter(|&s| reached(s)).collect();
    let mut panels = Vec::new();
    for measure in Measure::ALL {
        for &step in &steps {
            let rows = groups
                .iter()
                .map(|(label, runs)| {
                    let values: Vec<f64> =
                        runs.iter().filter_map(|r| measure.of(r, step)).collect();
                    let mean_ci = (values.len() == runs.len() && !values.is_empty())
                        .then(|| mean_ci95(&values));
                    Row {
                        label: (*label).to_string(),
                        values,
                        runs: runs.len(),
                        mean_ci,
                    }
                })
                .collect();
            panels.push(Panel {
                measure,
                step,
                rows,
            });
        }
    }
    panels
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(steps: &[f64], returns: &[f64]) -> Run {
        Run::from_curve(steps, returns)
    }

    #[test]
    fn panels_come_per_measure_and_reached_step_with_the_tables_numbers() {
        let a = [
            run(&[1000.0, 2000.0, 3000.0], &[100.0, 300.0, 500.0]),
            run(&[1000.0, 2000.0, 3000.0], &[200.0, 500.0, 700.0]),
        ];
        // b's second run stopped at 2000: at 3000 only its first run is drawn, without a mean
        let b = [
            run(&[1000.0, 2000.0, 3000.0], &[50.0, 60.0, 70.0]),
            run(&[1000.0, 2000.0], &[10.0, 20.0]),
        ];
        let groups: [(&str, &[Run]); 2] = [("a", &a), ("b", &b)];
        // nobody reached 4000, so it gets no panel
        let panels = equal_steps(&groups, &[2000.0, 3000.0, 4000.0]);
        let heads: Vec<(Measure, f64)> = panels.iter().map(|p| (p.measure, p.step)).collect();
        assert_eq!(
            heads,
            [
                (Measure::ReturnAt, 2000.0),
                (Measure::ReturnAt, 3000.0),
                (Measure::MeanReturnTo, 2000.0),
                (Measure::MeanReturnTo, 3000.0),
            ]
        );
        let at_3000 = &panels[1].rows;
        assert_eq!(at_3000[0].values, [500.0, 700.0]);
        assert_eq!(at_3000[0].mean_ci, Some(mean_ci95(&[500.0, 700.0])));
        assert_eq!(
            (at_3000[1].values.as_slice(), at_3000[1].runs),
            (&[70.0][..], 2)
        );
        assert_eq!(at_3000[1].mean_ci, None);
        // the area to 2000: the trapezoid over 1000–2000 over its range
        let area = &panels[2].rows[0];
        assert_eq!(area.values, [200.0, 350.0]);
        assert_eq!(area.values[0], auc_until(&a[0], 2000.0).unwrap());
    }

    #[test]
    fn no_reached_step_gives_no_panel() {
        let a = [run(&[1000.0], &[1.0])];
        let groups: [(&str, &[Run]); 1] = [("a", &a)];
        assert!(equal_steps(&groups, &[5000.0]).is_empty());
        assert!(equal_steps(&groups, &[]).is_empty());
        let none: [(&str, &[Run]); 1] = [("empty", &[])];
        assert!(equal_steps(&none, &[1000.0]).is_empty());
    }
}
