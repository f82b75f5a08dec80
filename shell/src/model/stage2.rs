//! Stage 2 of the model update, DEMBPO's first enhancement (docs/design.md §1.3): starting from the
//! stage-1 weights M2, minimise
//!
//!   L(M2) = λ(t) · bias(M2) + (1 − λ(t)) · shift(M1, M2)
//!
//! per member, with W2² between diagonal Gaussians in closed form (the core's formula, through
//! [`crate::nn::loss::w2_squared_with_grad`]), everything in M2's standardised target units:
//!
//! - `shift`: mean over inputs (s, a) from `d^π_{M1}` of W2²(M1_i(s,a), M2_i(s,a)), member i
//!   matched to member i. M1's predictions are converted from M1's own standardisation to M2's.
//! - `bias` ("data", the default): mean over real transitions of W2²(M2_i(s,a), N(y, σ̂_i²)), with
//!   σ̂_i the stage-1 member's predicted σ, held fixed — the stage-1 fit stands in for the
//!   environment's noise, so the term pulls means to the data without collapsing variances.
//!   "disagreement" (USB-PO-like): mean W2² from member i to the other members.
//!
//! `bias = "usbpo"` replaces the whole objective by USB-PO's published one (`stage2/usbpo.rs`:
//! the plain sum of its shift and bias as W2 in raw units, on `D_model` pairs); the loop below,
//! the early stopping, the guard and the elites are the same for both.
//!
//! Up to 100 Adam steps (lr 1e-4, batch 1024 for each term), early stopping on the held-out
//! composite loss (patience 10, relative improvement 1e-4), best weights restored — the stage-1
//! weights count as the first candidate, so the objective never ends worse than stage 1 left it —
//! and elites re-selected by holdout MSE. The ensemble keeps its per-layer weight decay.
//!
//! The real holdout is stage 1's own (the rows [`DynamicsModel::train`] held out this round, never
//! trained on); batches come from the other rows, each member drawing from its own bootstrap
//! resample of them, as in stage 1. A guard keeps stage 2 from buying its objective with real
//! error: a step whose weights raise the elites' holdout MSE above stage 1's by more than
//! `guard_tolerance` is never kept as the best (stage 2 ends earlier), and if the restored
//! weights still do so on the whole stage-1 holdout, stage 2 is undone.

use rand::Rng;
use rand::seq::SliceRandom;
use thiserror::Error;

use super::dataset::Transitions;
use super::dynamics::{DynamicsError, DynamicsModel};
use crate::nn::ensemble::{EnsemblePredictWorkspace, EnsembleWorkspace};
use crate::nn::{Adam, AdamConfig, NnError};

mod dembpo;
mod usbpo;

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Stage2Error {
    #[error("stage 2 needs at least {needed} {what}, got {got}")]
    TooFew {
        what: &'static str,
        needed: usize,
        got: usize,
    },
    #[error("M1 and M2 have different shapes")]
    Shape,
    #[error("λ = {0} is outside [0, 1]")]
    Lambda(f64),
    #[error("the stage-2 loss is not finite at step {step}")]
    NotFinite { step: usize },
    #[error("stage 2's W2: {0}")]
    W2(#[from] dembpo_core::w2::W2Error),
    #[error(transparent)]
    Dynamics(#[from] DynamicsError),
    #[error(transparent)]
    Nn(#[from] NnError),
}

/// Which bias estimate stage 2 uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BiasEstimate {
    /// W2² to the observed target with the stage-1 σ (docs/design.md §1.3 default).
    Data,
    /// Mean W2² to the other members, in DEMBPO's objective (USB-PO-like).
    Disagreement,
    /// USB-PO's published objective (`stage2/usbpo.rs`): its own bias *and* shift, W2 in raw
    /// units, inputs from `D_model` only.
    Usbpo,
}

/// Settings of stage 2 (docs/design.md §1.3).
#[derive(Clone, Debug, PartialEq)]
pub struct Stage2Config {
    pub max_steps: usize,
    pub lr: f64,
    pub batch: usize,
    pub patience: usize,
    pub min_rel_improvement: f64,
    pub bias: BiasEstimate,
    /// Rows of each kind kept out of training for early stopping and the reported terms.
    pub holdout_rows: usize,
    /// Rows of each kind stage 2 draws its batches from (a random subset of what it is given).
    pub max_train_rows: usize,
    /// The guard: the largest relative rise of the elites' real holdout MSE over stage 1's that
    /// stage 2 may cause.
    pub guard_tolerance: f64,
}

impl Default for Stage2Config {
    fn default() -> Self {
        Self {
            max_steps: 100,
            lr: 1e-4,
            batch: 1024,
            patience: 10,
            min_rel_improvement: 1e-4,
            bias: BiasEstimate::Data,
            holdout_rows: 2048,
            max_train_rows: 50_000,
            guard_tolerance: 0.01,
        }
    }
}

/// What stage 2 did: its terms in standardised target units, means over members (with
/// `BiasEstimate::Usbpo`, USB-PO's W2 terms in raw units).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stage2Report {
    pub lambda: f64,
    pub bias_before: f64,
    pub shift_before: f64,
    pub bias_after: f64,
    pub shift_after: f64,
    /// Adam steps taken (the restored weights may be from an earlier one).
    pub steps: usize,
    pub best_step: usize,
    pub elites: Vec<usize>,
    /// Holdout MSE of the means on stage 1's holdout rows, per member, after stage 2.
    pub holdout_mse: Vec<f64>,
    /// The stage-1 elites' mean MSE on the same rows, before stage 2.
    pub holdout_mse_before: f64,
    /// What the guard did.
    pub guard: Guard,
}

/// What stage 2's guard did in one call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Guard {
    /// It never had to act.
    #[default]
    Quiet,
    /// It refused weights that lowered the objective but raised the holdout MSE, so stage 2
    /// kept earlier weights.
    Shortened,
    /// The restored weights still raised the holdout MSE: stage 2 was undone.
    Rejected,
}

impl Guard {
    /// `model.csv`'s code: 0 quiet, 1 shortened, 2 rejected.
    pub fn code(self) -> u64 {
        self as u64
    }
}

impl Stage2Report {
    pub fn objective_before(&self) -> f64 {
        self.lambda * self.bias_before + (1.0 - self.lambda) * self.shift_before
    }
    pub fn objective_after(&self) -> f64 {
        self.lambda * self.bias_after + (1.0 - self.lambda) * self.shift_after
    }
    /// Mean holdout MSE of the elites after stage 2 (the model the rollouts use), to set against
    /// stage 1's.
    pub fn elite_mse(&self) -> f64 {
        super::dynamics::elite_mean(&self.elites, &self.holdout_mse)
    }
}

/// Fixed quantities of one kind of row: standardised inputs and, per member, the Gaussian the
/// term compares M2 against (`[E][n][D]`).
struct Rows {
    x: Vec<f32>,
    ref_mean: Vec<f32>,
    ref_logvar: Vec<f32>,
    n: usize,
}

/// Runs stage 2 on `model` (M2, fresh from stage 1) against `m1` (the model as it was before this
/// round's stage 1). `real` are real transitions; `shift_inputs` are raw inputs (s, a) drawn from
/// `d^π_{M1}` (half model-pool pairs, half real states with current-policy actions).
pub fn stage2_update<R: Rng>(
    model: &mut DynamicsModel,
    m1: &DynamicsModel,
    lambda: f64,
    real: &Transitions<'_>,
    shift_inputs: &[f32],
    cfg: &Stage2Config,
    rng: &mut R,
) -> Result<Stage2Report, Stage2Error> {
    if !(0.0..=1.0).contains(&lambda) {
        return Err(Stage2Error::Lambda(lambda));
    }
    if m1.inputs() != model.inputs()
        || m1.config().members != model.config().members
        || m1.config().direction != model.config().direction
    {
        return Err(Stage2Error::Shape);
    }
    let (e, d_in, d) = (model.config().members, model.inputs(), model.targets());
    let needed = 16;
    if real.len() < needed {
        return Err(Stage2Error::TooFew {
            what: "real transitions",
            needed,
            got: real.len(),
        });
    }
    let n_shift = shift_inputs.len() / d_in;
    if n_shift < needed {
        return Err(Stage2Error::TooFew {
            what: "shift inputs",
            needed,
            got: n_shift,
        });
    }

    // Real rows: inputs and targets, standardised by M2; the reference Gaussian of the data bias
    // is N(y, σ̂²) with σ̂ the stage-1 prediction.
    // ⚠ The holdout is stage 1's own (never trained on this round): early stopping, the guard
    // and the elites are judged on rows no stage of this round has fitted.
    let (mut xr, mut yr) = (Vec::new(), Vec::new());
    real.model_rows_into(model.config().direction, &mut xr, &mut yr);
    let (real_train, real_hold_all) = split_real(real.len(), model.holdout_rows(), cfg, rng);
    // Also each stage-1 member's MSE on the rows, from the same prediction.
    let real_rows = |idx: &[usize]| -> Result<(Rows, Vec<f64>), Stage2Error> {
        let x = model.standardize_inputs(&gather(&xr, idx, d_in))?;
        let y = model.standardize_targets(&gather(&yr, idx, d))?;
        let n = idx.len();
        let (mut mean, mut logvar) = (vec![0.0; e * n * d], vec![0.0; e * n * d]);
        model.predict_standardized_into(&x, &mut mean, &mut logvar)?;
        let ref_mean: Vec<f32> = (0..e).flat_map(|_| y.iter().copied()).collect();
        let mse = member_mse(&mean, &ref_mean, e);
        let rows = Rows {
            x,
            ref_mean,
            ref_logvar: logvar,
            n,
        };
        Ok((rows, mse))
    };
    let inputs = Inputs {
        m1,
        lambda,
        shift_inputs,
        cfg,
    };
    if cfg.bias == BiasEstimate::Usbpo {
        // USB-PO's early-stopping rows: `batch` pairs drawn with replacement from the holdout,
        // once per call (`union_train`).
        let pairs: Vec<usize> = (0..cfg.batch)
            .map(|_| real_hold_all[rng.random_range(0..real_hold_all.len())])
            .collect();
        let (hold, _) = real_rows(&pairs)?;
        let (rows, mse) = real_rows(&real_hold_all)?;
        let stage1 = Stage1::of(model, rows, mse);
        let mut objective = inputs.usbpo(model, hold, &gather(&xr, &pairs, d_in), rng)?;
        return descend(model, objective.as_mut(), &inputs, stage1);
    }
    let mut real_hold_step = real_hold_all.clone();
    real_hold_step.shuffle(rng);
    real_hold_step.truncate(cfg.holdout_rows.max(1));
    let (real_train, _) = real_rows(&real_train)?;
    let (real_hold, _) = real_rows(&real_hold_step)?;
    let (real_hold_all, stage1_mse) = real_rows(&real_hold_all)?;

    // Shift rows: M1's Gaussians, converted into M2's standardised target units.
    let (shift_train, shift_hold) = split(n_shift, cfg, rng);
    let shift_rows = |idx: &[usize]| -> Result<Rows, Stage2Error> {
        let raw = gather(shift_inputs, idx, d_in);
        let n = idx.len();
        let (mut mean, mut logvar) = (vec![0.0; e * n * d], vec![0.0; e * n * d]);
        m1.predict_all_members_into(&raw, &mut mean, &mut logvar)?;
        let (mu1, sd1) = (m1.target_norm().mean(), m1.target_norm().std());
        let (mu2, sd2) = (model.target_norm().mean(), model.target_norm().std());
        for (k, (m, lv)) in mean.iter_mut().zip(logvar.iter_mut()).enumerate() {
            let j = k % d;
            *m = (*m * sd1[j] + mu1[j] - mu2[j]) / sd2[j];
            *lv += 2.0 * (sd1[j] / sd2[j]).ln();
        }
        Ok(Rows {
            x: model.standardize_inputs(&raw)?,
            ref_mean: mean,
            ref_logvar: logvar,
            n,
        })
    };
    let shift_train = shift_rows(&shift_train)?;
    let shift_hold = shift_rows(&shift_hold)?;

    // Each member's bootstrap resample of the training rows of each kind, drawn once per call
    // (stage 1 does the same); every step's batch comes from it.
    let mut bootstrap =
        |n: usize| -> Vec<usize> { (0..e * n).map(|_| rng.random_range(0..n)).collect() };
    let (boot_r, boot_s) = (bootstrap(real_train.n), bootstrap(shift_train.n));
    let ws = model.ensemble().workspace(cfg.batch);
    let hold = Holdout::new(model, &real_hold, &shift_hold);
    let stage1 = Stage1::of(model, real_hold_all, stage1_mse);
    let mut objective = Dembpo {
        lambda,
        bias: cfg.bias,
        n_elites: model.config().elites.min(e),
        idx_r: vec![0usize; e * cfg.batch],
        idx_s: vec![0usize; e * cfg.batch],
        real_train,
        real_hold,
        shift_train,
        shift_hold,
        boot_r,
        boot_s,
        ws,
        hold,
        scratch: Scratch::default(),
        hold_mse: HoldoutMse::default(),
        rng,
    };
    descend(model, &mut objective, &inputs, stage1)
}

/// What stage 2 minimises, as its loop ([`descend`]) sees it.
trait Objective {
    /// One Adam step's batch: accumulates its gradients into the ensemble's (zeroed by the
    /// caller) and returns its loss.
    fn train_step(&mut self, model: &mut DynamicsModel) -> Result<f64, Stage2Error>;
    /// (bias, shift, the would-be elites' real holdout MSE) on the per-step holdout rows.
    fn holdout(&mut self, model: &mut DynamicsModel) -> Result<(f64, f64, f64), Stage2Error>;
    /// The loss early stopping compares, from the holdout's bias and shift.
    fn objective(&self, bias: f64, shift: f64) -> f64;
}

/// What an objective is built from, besides M2 and the real rows.
struct Inputs<'a> {
    m1: &'a DynamicsModel,
    lambda: f64,
    shift_inputs: &'a [f32],
    cfg: &'a Stage2Config,
}

/// Stage 1's result, which stage 2 starts from and falls back to, with its whole holdout.
struct Stage1 {
    elites: Vec<usize>,
    params: crate::nn::Params<f32>,
    /// Per-member MSE on `rows`.
    mse: Vec<f64>,
    rows: Rows,
}

impl Stage1 {
    fn of(model: &DynamicsModel, rows: Rows, mse: Vec<f64>) -> Self {
        Self {
            elites: model.elites().to_vec(),
            params: model.params().clone(),
            mse,
            rows,
        }
    }
}

/// DEMBPO's objective (the module notes): λ-weighted W2² terms in standardised units.
struct Dembpo<'r, R> {
    lambda: f64,
    bias: BiasEstimate,
    n_elites: usize,
    real_train: Rows,
    real_hold: Rows,
    shift_train: Rows,
    shift_hold: Rows,
    boot_r: Vec<usize>,
    boot_s: Vec<usize>,
    idx_r: Vec<usize>,
    idx_s: Vec<usize>,
    ws: EnsembleWorkspace<f32>,
    hold: Holdout,
    scratch: Scratch,
    hold_mse: HoldoutMse,
    rng: &'r mut R,
}

/// Stage 2's loop, the same for every objective: Adam steps from the stage-1 weights (the first
/// candidate), early stopping on the holdout objective, the guard, best weights restored,
/// elites re-selected on stage 1's whole holdout, and stage 2 undone if it still raised that
/// error.
fn descend(
    model: &mut DynamicsModel,
    obj: &mut dyn Objective,
    inputs: &Inputs<'_>,
    stage1: Stage1,
) -> Result<Stage2Report, Stage2Error> {
    let (cfg, lambda) = (inputs.cfg, inputs.lambda);
    let mut adam = Adam::new(AdamConfig::with_lr(cfg.lr), model.ensemble().params());
    let n_elites = model.config().elites.min(model.config().members);
    let before_all = super::dynamics::elite_mean(&stage1.elites, &stage1.mse);
    let (bias_before, shift_before, mse_before) = obj.holdout(model)?;
    let guard_limit = mse_before * (1.0 + cfg.guard_tolerance);
    let mut best = obj.objective(bias_before, shift_before);
    let mut best_params = model.params().clone();
    let (mut best_step, mut since, mut steps) = (0, 0, 0);
    let mut guard = Guard::Quiet;
    // the element-wise passes over every parameter on the ensemble's threads (same bits)
    let gemm = std::sync::Arc::clone(model.ensemble().mlp().gemm());
    while steps < cfg.max_steps {
        model.ensemble_mut().params_mut().zero_grad_on(&*gemm);
        let loss = obj.train_step(model)?;
        if !loss.is_finite() {
            return Err(Stage2Error::NotFinite { step: steps });
        }
        adam.step_on_ignoring_norm(model.ensemble_mut().params_mut(), &*gemm)?;
        steps += 1;

        let (b, s, mse) = obj.holdout(model)?;
        let value = obj.objective(b, s);
        if !value.is_finite() {
            return Err(Stage2Error::NotFinite { step: steps });
        }
        let improves = value < best && (best - value) > cfg.min_rel_improvement * best.abs();
        // NOTE: the guard — a lower objective bought with a higher real holdout error is not
        // an improvement.
        if improves && mse > guard_limit {
            guard = Guard::Shortened;
        }
        if improves && mse <= guard_limit {
            best = value;
            best_params.copy_values_from(model.params())?;
            best_step = steps;
            since = 0;
        } else {
            since += 1;
            if since >= cfg.patience {
                break;
            }
        }
    }
    model
        .ensemble_mut()
        .params_mut()
        .copy_values_from(&best_params)?;

    // Elites again, by MSE of the means on the whole stage-1 holdout; undo stage 2 if it still
    // raised that error.
    let mut holdout_mse = holdout_member_mse(model, &stage1.rows)?;
    let mut elites = best_members(&holdout_mse, n_elites);
    if super::dynamics::elite_mean(&elites, &holdout_mse) > before_all * (1.0 + cfg.guard_tolerance)
    {
        guard = Guard::Rejected;
        model
            .ensemble_mut()
            .params_mut()
            .copy_values_from(&stage1.params)?;
        holdout_mse = stage1.mse;
        elites = stage1.elites;
        best_step = 0;
    }
    model.set_elites(elites.clone());
    let (bias_after, shift_after, _) = obj.holdout(model)?;
    Ok(Stage2Report {
        lambda,
        bias_before,
        shift_before,
        bias_after,
        shift_after,
        steps,
        best_step,
        elites,
        holdout_mse,
        holdout_mse_before: before_all,
        guard,
    })
}

/// Per-member MSE of predicted means `[E][n][D]` against `reference` (same layout).
fn member_mse(mean: &[f32], reference: &[f32], e: usize) -> Vec<f64> {
    let mut out = Vec::new();
    member_mse_into(mean, reference, e, &mut out);
    out
}

/// [`member_mse`] into `out` (cleared first).
fn member_mse_into(mean: &[f32], reference: &[f32], e: usize, out: &mut Vec<f64>) {
    let block = mean.len() / e.max(1);
    out.clear();
    out.extend((0..e).map(|m| {
        let r = m * block..(m + 1) * block;
        let se: f64 = mean[r.clone()]
            .iter()
            .zip(&reference[r])
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum();
        se / block.max(1) as f64
    }));
}

/// Buffers of the would-be elites' holdout MSE that every step's holdout evaluation reports,
/// reused from step to step.
#[derive(Default)]
struct HoldoutMse {
    mse: Vec<f64>,
    ranked: Vec<usize>,
}

impl HoldoutMse {
    /// The mean over the `k` members of lowest MSE of the means `[E][n][D]` against
    /// `reference`: the elites' MSE if they were chosen now (as [`best_members`] chooses them).
    fn best_k(&mut self, mean: &[f32], reference: &[f32], e: usize, k: usize) -> f64 {
        member_mse_into(mean, reference, e, &mut self.mse);
        best_members_into(&self.mse, k, &mut self.ranked);
        super::dynamics::elite_mean(&self.ranked, &self.mse)
    }
}

/// Per-member MSE of the means on `rows` (real rows: the reference is the target).
fn holdout_member_mse(model: &DynamicsModel, rows: &Rows) -> Result<Vec<f64>, Stage2Error> {
    let (e, d) = (model.config().members, model.targets());
    let (mut mean, mut logvar) = (vec![0.0; e * rows.n * d], vec![0.0; e * rows.n * d]);
    model.predict_standardized_into(&rows.x, &mut mean, &mut logvar)?;
    Ok(member_mse(&mean, &rows.ref_mean, e))
}

/// The `k` members of lowest MSE, ascending by index.
fn best_members(mse: &[f64], k: usize) -> Vec<usize> {
    let mut out = Vec::new();
    best_members_into(mse, k, &mut out);
    out
}

/// [`best_members`] into `out` (cleared first; ties go to the lower index).
fn best_members_into(mse: &[f64], k: usize, out: &mut Vec<usize>) {
    out.clear();
    out.extend(0..mse.len());
    out.sort_unstable_by(|&a, &b| mse[a].total_cmp(&mse[b]).then(a.cmp(&b)));
    out.truncate(k.min(mse.len()));
    out.sort_unstable();
}

/// Buffers of [`evaluate`], sized on first use and reused by every later step, so that stage 2's
/// inner loop does not allocate.
#[derive(Default)]
struct Scratch {
    x: Vec<f32>,
    ref_mean: Vec<f32>,
    ref_logvar: Vec<f32>,
    term: TermScratch,
}

/// Buffers of one term's value and gradients.
#[derive(Default)]
struct TermScratch {
    sa: Vec<f32>,
    sb: Vec<f32>,
    grad_mean: Vec<f32>,
    grad_logvar: Vec<f32>,
    /// The disagreement term's per-pair buffers: two scratch rows and both sides' gradients.
    pair: [Vec<f32>; 6],
}

/// The per-step holdout rows' inputs, standardised and repeated for every member (the same
/// every step, so built once), and the buffers of their prediction.
struct Holdout {
    x_real: Vec<f32>,
    x_shift: Vec<f32>,
    mean: Vec<f32>,
    logvar: Vec<f32>,
    ws: EnsemblePredictWorkspace<f32>,
}

impl Holdout {
    fn new(model: &DynamicsModel, real: &Rows, shift: &Rows) -> Self {
        let e = model.config().members;
        let repeat = |x: &[f32]| -> Vec<f32> { (0..e).flat_map(|_| x.iter().copied()).collect() };
        let n = e * real.n.max(shift.n) * model.targets();
        Self {
            x_real: repeat(&real.x),
            x_shift: repeat(&shift.x),
            mean: vec![0.0; n],
            logvar: vec![0.0; n],
            ws: model.ensemble().predict_workspace(real.n.max(shift.n)),
        }
    }
}

fn gather(src: &[f32], idx: &[usize], w: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(idx.len() * w);
    for &i in idx {
        out.extend_from_slice(&src[i * w..(i + 1) * w]);
    }
    out
}

/// Stage 1's holdout rows `holdout` (ascending indices into the `n` real rows) and a random
/// training subset of at most `max_train_rows` of the others; a random split as [`split`] when
/// the model holds no holdout for these rows (it was not trained on them).
fn split_real<R: Rng>(
    n: usize,
    holdout: &[u32],
    cfg: &Stage2Config,
    rng: &mut R,
) -> (Vec<usize>, Vec<usize>) {
    if holdout.is_empty() || holdout.len() >= n || holdout.iter().any(|&h| h as usize >= n) {
        return split(n, cfg, rng);
    }
    let mut held = vec![false; n];
    for &h in holdout {
        held[h as usize] = true;
    }
    let mut train: Vec<usize> = (0..n).filter(|&i| !held[i]).collect();
    train.shuffle(rng);
    train.truncate(cfg.max_train_rows);
    (train, holdout.iter().map(|&h| h as usize).collect())
}

/// A random holdout of at most `holdout_rows` (and at most a fifth of the data) and a training
/// subset of at most `max_train_rows` from the rest.
fn split<R: Rng>(n: usize, cfg: &Stage2Config, rng: &mut R) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    let hold = cfg.holdout_rows.min(n / 5).max(1);
    let (h, t) = order.split_at(hold);
    (t[..t.len().min(cfg.max_train_rows)].to_vec(), h.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::DynamicsConfig;
    use crate::nn::Gemm;
    use dembpo_core::Direction;
    use dembpo_core::schedule::LambdaSchedule;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;
    use std::sync::Arc;

    struct Data {
        obs: Vec<f32>,
        act: Vec<f32>,
        rew: Vec<f32>,
        next: Vec<f32>,
    }

    impl Data {
        fn view(&self) -> Transitions<'_> {
            Transitions {
                obs: &self.obs,
                actions: &self.act,
                rewards: &self.rew,
                next_obs: &self.next,
                obs_dim: 3,
                act_dim: 1,
            }
        }
        /// Raw model inputs (s, a) of these transitions (stand-ins for d^π_{M1} samples).
        fn inputs(&self) -> Vec<f32> {
            (0..self.rew.len())
                .flat_map(|i| {
                    self.obs[i * 3..i * 3 + 3]
                        .iter()
                        .copied()
                        .chain([self.act[i]])
                })
                .collect()
        }
    }

    /// s' = A s + B a + N(0, 0.05²) with a nonlinearity in the reward.
    fn system(n: usize, seed: u64) -> Data {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut d = Data {
            obs: vec![],
            act: vec![],
            rew: vec![],
            next: vec![],
        };
        for _ in 0..n {
            let s: [f32; 3] = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ];
            let u: f32 = rng.random_range(-1.0..1.0);
            let mut z = [0.0f32; 3];
            dembpo_core::random::fill_standard_normal(&mut rng, &mut z);
            let next = [
                0.8 * s[0] + 0.1 * s[1] + 0.3 * u,
                -0.1 * s[0] + 0.9 * s[1],
                0.2 * s[1] + 0.7 * s[2] - 0.2 * u,
            ];
            d.obs.extend(s);
            d.act.push(u);
            d.rew.push(s[0] * s[1]);
            d.next.extend(next.iter().zip(z).map(|(v, e)| v + 0.05 * e));
        }
        d
    }

    /// M1 after a first round on `first`, M2 after a deliberately short stage 1 on `second`.
    fn models(first: &Data, second: &Data) -> (DynamicsModel, DynamicsModel) {
        let gemm: Arc<dyn Gemm<f32>> =
            crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap();
        let cfg = DynamicsConfig {
            hidden: vec![32, 32],
            members: 4,
            elites: 3,
            max_epochs: Some(8),
            ..DynamicsConfig::mbpo(Direction::Forward)
        };
        let mut m = DynamicsModel::new(cfg, 3, 1, gemm, 11).unwrap();
        m.train(&first.view()).unwrap();
        let m1 = m.clone();
        m.train(&second.view()).unwrap();
        (m1, m)
    }

    /// Stage 2 on `second` of the models [`models`] makes, its shift inputs from `shift`.
    fn update(
        first: &Data,
        second: &Data,
        shift: &Data,
        lambda: f64,
        c: &Stage2Config,
        seed: u64,
    ) -> (Result<Stage2Report, Stage2Error>, DynamicsModel) {
        let (m1, mut m2) = models(first, second);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let r = stage2_update(
            &mut m2,
            &m1,
            lambda,
            &second.view(),
            &shift.inputs(),
            c,
            &mut rng,
        );
        (r, m2)
    }

    fn cfg() -> Stage2Config {
        Stage2Config {
            holdout_rows: 512,
            ..Stage2Config::default()
        }
    }

    #[test]
    fn lambda_one_lowers_the_bias() {
        let (first, second) = (system(1500, 1), system(3000, 2));
        let (r, m2) = update(&first, &second, &second, 1.0, &cfg(), 3);
        let r = r.unwrap();
        assert!(r.bias_after < r.bias_before, "{r:?}");
        assert!(r.steps > 0 && r.best_step > 0, "{r:?}");
        assert_eq!(m2.elites(), r.elites.as_slice());
    }

    #[test]
    fn lambda_zero_stays_close_to_m1() {
        let (first, second) = (system(1500, 1), system(3000, 2));
        let unguarded = Stage2Config {
            guard_tolerance: f64::INFINITY,
            ..cfg()
        };
        let (r, _) = update(&first, &second, &first, 0.0, &unguarded, 4);
        let r = r.unwrap();
        assert!(r.shift_after < r.shift_before, "{r:?}");
        // Pulled most of the way back to M1 within stage 2's 100 small steps.
        assert!(r.shift_after < 0.7 * r.shift_before, "{r:?}");
        // The data fit pays for it: λ = 0 does not care about the bias.
        assert!(r.bias_after >= 0.9 * r.bias_before, "{r:?}");
    }

    #[test]
    fn the_guard_keeps_stage_two_from_raising_the_holdout_error() {
        // λ = 0 pulls M2 back to M1, which was fitted to other data: unguarded, the real
        // holdout error rises (the test above); guarded, it may not rise by more than 1 %.
        let (first, second) = (system(1500, 1), system(3000, 2));
        let run = |tolerance: f64| {
            let (m1, mut m2) = models(&first, &second);
            let c = Stage2Config {
                guard_tolerance: tolerance,
                ..cfg()
            };
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
            stage2_update(
                &mut m2,
                &m1,
                0.0,
                &second.view(),
                &first.inputs(),
                &c,
                &mut rng,
            )
            .unwrap()
        };
        let free = run(f64::INFINITY);
        assert_eq!(free.guard, Guard::Quiet);
        assert!(
            free.elite_mse() > 1.01 * free.holdout_mse_before,
            "unguarded λ = 0 should raise the error: {free:?}"
        );
        let guarded = run(0.01);
        assert_ne!(guarded.guard, Guard::Quiet, "{guarded:?}");
        assert!(
            guarded.elite_mse() <= 1.01 * guarded.holdout_mse_before,
            "{guarded:?}"
        );
        assert!(guarded.best_step < free.best_step, "{guarded:?} {free:?}");
    }

    #[test]
    fn the_holdout_is_stage_one_s_and_never_a_training_row() {
        let (first, second) = (system(1500, 3), system(3000, 4));
        let (m1, mut m2) = models(&first, &second);
        let holdout = m2.holdout_rows().to_vec();
        assert_eq!(holdout.len(), 600, "20 % of 3000");
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let (train, hold) = split_real(3000, &holdout, &cfg(), &mut rng);
        assert_eq!(
            hold,
            holdout.iter().map(|&h| h as usize).collect::<Vec<_>>()
        );
        assert_eq!(train.len(), 2400);
        assert!(
            train
                .iter()
                .all(|i| holdout.binary_search(&(*i as u32)).is_err())
        );
        // Stage 1 reported its elites' MSE on the same rows: stage 2's "before" is that figure.
        let mut again = m1.clone();
        let report = again.train(&second.view()).unwrap();
        let r = stage2_update(
            &mut m2,
            &m1,
            0.8,
            &second.view(),
            &first.inputs(),
            &cfg(),
            &mut rng,
        )
        .unwrap();
        assert!(
            (r.holdout_mse_before - report.elite_mse()).abs() <= 1e-5 * report.elite_mse(),
            "{} vs stage 1's {}",
            r.holdout_mse_before,
            report.elite_mse()
        );
    }

    #[test]
    fn default_schedule_never_ends_worse_than_stage_one() {
        let (first, second) = (system(1500, 5), system(3000, 6));
        let lambda = LambdaSchedule::DECAY.lambda(1).unwrap();
        assert!((0.79..0.8).contains(&lambda), "λ(1) = {lambda}");
        let (r, _) = update(&first, &second, &first, lambda, &cfg(), 5);
        let r = r.unwrap();
        assert!(r.objective_after() <= r.objective_before(), "{r:?}");
        assert!(
            r.objective_after() < r.objective_before(),
            "stage 2 should find some improvement: {r:?}"
        );
    }

    #[test]
    fn disagreement_bias_pulls_members_together() {
        let (first, second) = (system(1500, 7), system(3000, 8));
        let c = Stage2Config {
            bias: BiasEstimate::Disagreement,
            ..cfg()
        };
        let (r, _) = update(&first, &second, &first, 1.0, &c, 6);
        let r = r.unwrap();
        assert!(r.bias_after < r.bias_before, "{r:?}");
    }

    #[test]
    fn usbpo_objective_lowers_its_sum_and_the_guard_holds_it_to_stage_one() {
        let (first, second) = (system(1500, 9), system(3000, 10));
        let run = |guard_tolerance: f64| {
            let c = Stage2Config {
                bias: BiasEstimate::Usbpo,
                guard_tolerance,
                ..cfg()
            };
            let (r, m2) = update(&first, &second, &first, 0.5, &c, 7);
            let r = r.unwrap();
            assert_eq!(m2.elites(), r.elites.as_slice());
            r
        };
        let free = run(f64::INFINITY);
        assert!(
            free.bias_before > 0.0 && free.shift_before > 0.0,
            "{free:?}"
        );
        assert!(free.objective_after() < free.objective_before(), "{free:?}");
        assert!(free.steps > 0 && free.best_step > 0, "{free:?}");
        // Its bias has no pull towards the data: unguarded, the real error rises; the guard
        // holds this objective to stage 1's error as it does DEMBPO's.
        assert!(
            free.elite_mse() > 1.01 * free.holdout_mse_before,
            "{free:?}"
        );
        let guarded = run(0.01);
        assert_ne!(guarded.guard, Guard::Quiet, "{guarded:?}");
        assert!(
            guarded.elite_mse() <= 1.01 * guarded.holdout_mse_before,
            "{guarded:?}"
        );
    }

    #[test]
    fn bad_lambda_and_too_little_data_are_errors() {
        let (first, second) = (system(1500, 1), system(300, 2));
        let (m1, mut m2) = models(&first, &second);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let e = stage2_update(
            &mut m2,
            &m1,
            1.5,
            &second.view(),
            &first.inputs(),
            &cfg(),
            &mut rng,
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "λ = 1.5 is outside [0, 1]");
        let e = stage2_update(
            &mut m2,
            &m1,
            0.5,
            &second.view(),
            &first.inputs()[..40],
            &cfg(),
            &mut rng,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "stage 2 needs at least 16 shift inputs, got 10"
        );
    }
}
