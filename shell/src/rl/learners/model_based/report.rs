//! What a model round writes: `model.csv` (deterministic, one row per round) and `timing.csv`
//! (wall-clock seconds per phase, never compared).

use dembpo_core::Direction;
use std::time::Instant;

use dembpo_core::rollout::PathState;

use crate::model::TrainReport;
use crate::model::growth::Growth;
use crate::model::stage2::Stage2Report;
use crate::rl::run_dir::Cell;

/// What one model round did, as its `model.csv` row records it.
#[derive(Clone, Debug)]
pub struct RoundReport {
    /// The round's index, from 0.
    pub round: u32,
    /// The env step it ran after.
    pub step: u64,
    /// The MBPO epoch (counted from the end of the random steps).
    pub epoch: u64,
    /// The rollout horizon of this epoch.
    pub horizon: u32,
    /// λ of stage 2, when stage 2 ran.
    pub lambda: Option<f64>,
    /// Stage 1 of the forward and (with backward rollouts) backward ensembles.
    pub forward: TrainReport,
    pub backward: Option<TrainReport>,
    /// Stage 2 of each, when it ran.
    pub forward_stage2: Option<Stage2Report>,
    pub backward_stage2: Option<Stage2Report>,
    /// The mean reverse-policy loss since the previous round.
    pub reverse_nll: Option<f64>,
    /// ε of adaptive-error.
    pub epsilon: Option<f64>,
    pub rollouts: RolloutReport,
    /// `D_model`'s transitions inside its window, and the fraction from backward steps.
    pub pool_size: usize,
    pub pool_backward_fraction: f64,
    /// adaptive-split's split of the start states' budgets (`None` in the other modes).
    pub split: Option<SplitSummary>,
    /// Each model's open-loop error growth on held-out real segments (docs/rollout.md).
    pub forward_growth: Growth,
    pub backward_growth: Option<Growth>,
}

/// adaptive-split's split over one round's start states.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitSummary {
    /// Mean steps given to each direction.
    pub mean: [f64; 2],
    /// Fraction of start states whose whole budget went to one direction.
    pub only: [f64; 2],
}

impl SplitSummary {
    /// `None` when no path was split (the other modes).
    pub fn of(paths: &[PathState]) -> Option<Self> {
        let k = |p: &PathState| [p.split(Direction::Forward), p.split(Direction::Backward)];
        let n = paths.iter().filter(|p| k(p) != [0, 0]).count();
        if n == 0 {
            return None;
        }
        let (mut sum, mut only) = ([0u64; 2], [0u64; 2]);
        for p in paths {
            let [f, b] = k(p);
            sum[0] += u64::from(f);
            sum[1] += u64::from(b);
            only[0] += u64::from(f > 0 && b == 0);
            only[1] += u64::from(b > 0 && f == 0);
        }
        let m = n as f64;
        Some(Self {
            mean: sum.map(|x| x as f64 / m),
            only: only.map(|x| x as f64 / m),
        })
    }
}

/// The rollouts of one round.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutReport {
    /// Start states.
    pub starts: usize,
    /// Transitions stored, per direction (forward, backward).
    pub stored: [usize; 2],
    /// Mean kept length of the paths that kept any step, per direction (NaN when none did).
    pub mean_length: [f64; 2],
    /// Their mean accumulated error, measured only by the modes that need it.
    pub mean_error: [Option<f64>; 2],
    /// Kept terminal transitions.
    pub terminal: u64,
    /// Predicted values clipped to the model's sane range.
    pub clipped: u64,
}

impl RolloutReport {
    /// The kept lengths and accumulated errors of `paths`, per direction.
    pub fn path_means(paths: &[PathState], with_error: bool) -> ([f64; 2], [Option<f64>; 2]) {
        let per_dir = |d: Direction| {
            let (mut k, mut len, mut err) = (0usize, 0u64, 0.0f64);
            for p in paths {
                let kept = p.kept(d);
                if kept > 0 {
                    k += 1;
                    len += u64::from(kept);
                    err += f64::from(p.accumulated_error(d));
                }
            }
            if k == 0 {
                (f64::NAN, f64::NAN)
            } else {
                (len as f64 / k as f64, err / k as f64)
            }
        };
        let (fwd_len, fwd_err) = per_dir(Direction::Forward);
        let (bwd_len, bwd_err) = per_dir(Direction::Backward);
        // Accumulated error is measured only by the mode that needs it (adaptive-error); the
        // other modes leave it empty rather than write a zero they did not measure.
        let err = |e: f64| with_error.then_some(e);
        ([fwd_len, bwd_len], [err(fwd_err), err(bwd_err)])
    }

    /// The fraction of stored transitions that came from backward steps.
    pub fn backward_fraction(&self) -> f64 {
        let total = (self.stored[0] + self.stored[1]).max(1) as f64;
        self.stored[1] as f64 / total
    }
}

fn growth(g: Option<&Growth>, f: fn(&Growth) -> Option<f64>) -> Cell {
    Cell::from(g.and_then(f))
}

fn guard(r: &Option<Stage2Report>) -> Cell {
    r.as_ref()
        .map_or(Cell::Empty, |r| Cell::Int(r.guard.code()))
}

/// One column of `model.csv`: its name and how a report fills it.
type Column = (&'static str, fn(&RoundReport) -> Cell);

fn stage2(r: &Option<Stage2Report>, f: fn(&Stage2Report) -> f64) -> Cell {
    Cell::from(r.as_ref().map(f))
}

fn backward(r: &RoundReport, f: fn(&TrainReport) -> f64) -> Cell {
    Cell::from(r.backward.as_ref().map(f))
}

/// `model.csv`'s columns, in order: the one list both the header and every row come from.
const COLUMNS: [Column; 51] = [
    ("round", |r| Cell::Int(u64::from(r.round))),
    ("step", |r| Cell::Int(r.step)),
    ("epoch", |r| Cell::Int(r.epoch)),
    ("rollout/horizon", |r| Cell::Int(u64::from(r.horizon))),
    ("model/lambda", |r| Cell::from(r.lambda)),
    ("model/epochs", |r| Cell::Int(r.forward.epochs as u64)),
    ("model/holdout_mse", |r| Cell::Float(r.forward.elite_mse())),
    ("model/holdout_nll", |r| Cell::Float(r.forward.elite_nll())),
    ("model/bwd_epochs", |r| backward(r, |b| b.epochs as f64)),
    ("model/bwd_holdout_mse", |r| {
        backward(r, TrainReport::elite_mse)
    }),
    ("model/bwd_holdout_nll", |r| {
        backward(r, TrainReport::elite_nll)
    }),
    ("model/stage2_steps", |r| {
        stage2(&r.forward_stage2, |s| s.steps as f64)
    }),
    ("model/bias_w2_before", |r| {
        stage2(&r.forward_stage2, |s| s.bias_before)
    }),
    ("model/bias_w2_after", |r| {
        stage2(&r.forward_stage2, |s| s.bias_after)
    }),
    ("model/shift_w2_before", |r| {
        stage2(&r.forward_stage2, |s| s.shift_before)
    }),
    ("model/shift_w2_after", |r| {
        stage2(&r.forward_stage2, |s| s.shift_after)
    }),
    ("model/stage2_holdout_mse", |r| {
        stage2(&r.forward_stage2, Stage2Report::elite_mse)
    }),
    ("model/bwd_bias_w2_before", |r| {
        stage2(&r.backward_stage2, |s| s.bias_before)
    }),
    ("model/bwd_bias_w2_after", |r| {
        stage2(&r.backward_stage2, |s| s.bias_after)
    }),
    ("model/bwd_shift_w2_before", |r| {
        stage2(&r.backward_stage2, |s| s.shift_before)
    }),
    ("model/bwd_shift_w2_after", |r| {
        stage2(&r.backward_stage2, |s| s.shift_after)
    }),
    ("model/bwd_stage2_holdout_mse", |r| {
        stage2(&r.backward_stage2, Stage2Report::elite_mse)
    }),
    ("model/reverse_nll", |r| Cell::from(r.reverse_nll)),
    ("rollout/epsilon", |r| Cell::from(r.epsilon)),
    ("rollout/starts", |r| Cell::Int(r.rollouts.starts as u64)),
    ("rollout/forward_count", |r| {
        Cell::Int(r.rollouts.stored[0] as u64)
    }),
    ("rollout/backward_count", |r| {
        Cell::Int(r.rollouts.stored[1] as u64)
    }),
    ("rollout/forward_mean_length", |r| {
        Cell::Float(r.rollouts.mean_length[0])
    }),
    ("rollout/backward_mean_length", |r| {
        Cell::Float(r.rollouts.mean_length[1])
    }),
    ("rollout/forward_error", |r| {
        Cell::from(r.rollouts.mean_error[0])
    }),
    ("rollout/backward_error", |r| {
        Cell::from(r.rollouts.mean_error[1])
    }),
    ("rollout/terminal", |r| Cell::Int(r.rollouts.terminal)),
    ("rollout/backward_fraction", |r| {
        Cell::Float(r.rollouts.backward_fraction())
    }),
    ("rollout/pool_size", |r| Cell::Int(r.pool_size as u64)),
    ("rollout/pool_backward_fraction", |r| {
        Cell::Float(r.pool_backward_fraction)
    }),
    ("rollout/clipped", |r| Cell::Int(r.rollouts.clipped)),
    // Imagined transitions kept this round, both directions.
    ("rollout/kept", |r| {
        Cell::Int((r.rollouts.stored[0] + r.rollouts.stored[1]) as u64)
    }),
    // adaptive-split: mean k1, mean k2 over start states, and the fractions of start states whose
    // whole budget went forward (k2 = 0) or backward (k1 = 0).
    ("rollout/split_forward_mean", |r| {
        Cell::from(r.split.map(|s| s.mean[0]))
    }),
    ("rollout/split_backward_mean", |r| {
        Cell::from(r.split.map(|s| s.mean[1]))
    }),
    ("rollout/split_forward_only", |r| {
        Cell::from(r.split.map(|s| s.only[0]))
    }),
    ("rollout/split_backward_only", |r| {
        Cell::from(r.split.map(|s| s.only[1]))
    }),
    // Open-loop error on held-out real segments (docs/rollout.md): the fitted per-step growth,
    // the error after one step and after H steps, per model.
    ("model/forward_growth", |r| {
        Cell::Float(f64::from(r.forward_growth.rate))
    }),
    ("model/forward_error_1", |r| {
        Cell::Float(
            r.forward_growth
                .per_step
                .first()
                .copied()
                .unwrap_or(f64::NAN),
        )
    }),
    ("model/forward_error_h", |r| {
        Cell::Float(
            r.forward_growth
                .per_step
                .last()
                .copied()
                .unwrap_or(f64::NAN),
        )
    }),
    ("model/backward_growth", |r| {
        growth(r.backward_growth.as_ref(), |g| Some(f64::from(g.rate)))
    }),
    ("model/backward_error_1", |r| {
        growth(r.backward_growth.as_ref(), |g| g.per_step.first().copied())
    }),
    ("model/backward_error_h", |r| {
        growth(r.backward_growth.as_ref(), |g| g.per_step.last().copied())
    }),
    // Stage 2 on stage 1's holdout rows: the stage-1 elites' MSE there before stage 2 (compare
    // with model/stage2_holdout_mse after it), and its guard (0 quiet, 1 shortened, 2 undone).
    ("model/stage2_holdout_mse_before", |r| {
        stage2(&r.forward_stage2, |s| s.holdout_mse_before)
    }),
    ("model/stage2_guard", |r| guard(&r.forward_stage2)),
    ("model/bwd_stage2_holdout_mse_before", |r| {
        stage2(&r.backward_stage2, |s| s.holdout_mse_before)
    }),
    ("model/bwd_stage2_guard", |r| guard(&r.backward_stage2)),
];

const fn column_names<const N: usize>(columns: &[Column; N]) -> [&'static str; N] {
    let mut names = [""; N];
    let mut i = 0;
    while i < N {
        names[i] = columns[i].0;
        i += 1;
    }
    names
}

/// `model.csv`'s header: one row per model round.
pub const MODEL_COLUMNS: [&str; 51] = column_names(&COLUMNS);

impl RoundReport {
    /// The report's `model.csv` row, cell by cell in [`MODEL_COLUMNS`] order.
    pub fn cells(&self) -> [Cell; 51] {
        COLUMNS.map(|(_, cell)| cell(self))
    }
}

/// `timing.csv`: wall-clock seconds per phase since the previous round.
pub(super) const TIMING_COLUMNS: [&str; 6] = [
    "round",
    "step",
    "time/model_s",
    "time/rollout_s",
    "time/policy_s",
    "time/other_s",
];

/// Wall-clock seconds per phase.
#[derive(Default)]
pub(super) struct Timing {
    pub(super) model: f64,
    pub(super) rollout: f64,
    pub(super) policy: f64,
    pub(super) last_round: Option<Instant>,
}

#[cfg(test)]
mod tests {
    use super::MODEL_COLUMNS;

    /// The names in the first column of `docs/model_based.md`'s `model.csv` table.
    fn documented_columns(doc: &str) -> Vec<String> {
        let section = doc
            .split("## `model.csv`")
            .nth(1)
            .expect("docs/model_based.md has a `model.csv` section");
        section
            .lines()
            .skip_while(|l| !l.starts_with("| column |"))
            .skip(2)
            .take_while(|l| l.starts_with('|'))
            .flat_map(|row| {
                let first = row.split('|').nth(1).unwrap_or_default();
                first
                    .split('`')
                    .skip(1)
                    .step_by(2)
                    .map(str::to_string)
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    #[test]
    fn model_csv_columns_are_documented() {
        let doc = include_str!("../../../../../docs/model_based.md");
        let documented = documented_columns(doc);
        let missing: Vec<_> = MODEL_COLUMNS
            .iter()
            .filter(|c| !documented.iter().any(|d| d == *c))
            .collect();
        let unknown: Vec<_> = documented
            .iter()
            .filter(|d| !MODEL_COLUMNS.contains(&d.as_str()))
            .collect();
        assert!(
            missing.is_empty() && unknown.is_empty(),
            "docs/model_based.md's model.csv table: missing {missing:?}, not written {unknown:?}"
        );
    }
}
