//! A probabilistic dynamics ensemble with its normalisers, elites and optimizer, and its stage-1
//! training (docs/design.md §1.2, after MBPO's `BNN.train`, `mbpo/models/bnn.py`):
//!
//! 1. split off a holdout set: a random 20% of the data, at most 5 000 rows;
//! 2. refit the input standardiser (and the target standardiser: the network works in
//!    standardised target units, which is also where stage 2 measures W2) on the training split;
//! 3. draw each member's bootstrap sample once (N indices with replacement), reshuffled every
//!    epoch, and train on batches of 256 per member;
//! 4. after each epoch, a member whose holdout MSE improved by more than 1% on its best snapshots
//!    its weights; training stops once no member has improved for 5 epochs;
//! 5. restore each member's best snapshot and pick the elites: the lowest holdout MSE.
//!
//! The ensemble is warm-started between rounds: the same networks (and Adam state) carry on.

use dembpo_core::Direction;
use std::sync::Arc;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use thiserror::Error;

use super::dataset::Transitions;
use crate::nn::ensemble::{EnsemblePredictWorkspace, EnsembleWorkspace};
use crate::nn::{
    Adam, AdamConfig, EnsembleSpec, GaussianEnsemble, Gemm, NnError, Params, Standardizer,
};

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DynamicsError {
    #[error("dynamics training needs at least {needed} transitions, got {got}")]
    TooFewTransitions { needed: usize, got: usize },
    #[error("transitions are inconsistent: columns of different lengths")]
    Inconsistent,
    #[error("{what} is not finite during dynamics training (epoch {epoch})")]
    NotFinite { what: &'static str, epoch: usize },
    #[error(transparent)]
    Nn(#[from] NnError),
}

/// Settings of a dynamics ensemble and its training. Defaults: docs/design.md §1.2 (MBPO's
/// `mbpo/models/constructor.py` and `bnn.py`).
#[derive(Clone, Debug, PartialEq)]
pub struct DynamicsConfig {
    pub direction: Direction,
    /// E = 7 members.
    pub members: usize,
    /// 5 elites.
    pub elites: usize,
    /// 4 × 200 (Humanoid: 4 × 400).
    pub hidden: Vec<usize>,
    /// Adam 1e-3.
    pub lr: f64,
    /// 256 rows per member per step.
    pub batch: usize,
    /// 20% of the data held out ...
    pub holdout_ratio: f64,
    /// ... but at most 5 000 rows.
    pub max_holdout: usize,
    /// A member improves when its holdout MSE drops by more than 1% of its best.
    pub improvement: f64,
    /// Stop once more than 5 epochs in a row improved no member: MBPO's `_save_best` breaks when
    /// `epochs_since_update > max_epochs_since_update = 5`, on the 6th such epoch.
    pub patience: usize,
    /// Optional hard cap on epochs per round (MBPO has none).
    pub max_epochs: Option<usize>,
}

impl DynamicsConfig {
    pub fn mbpo(direction: Direction) -> Self {
        Self {
            direction,
            members: 7,
            elites: 5,
            hidden: vec![200; 4],
            lr: 1e-3,
            batch: 256,
            holdout_ratio: 0.2,
            max_holdout: 5000,
            improvement: 0.01,
            patience: 5,
            max_epochs: None,
        }
    }
}

/// What one round of training did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainReport {
    pub epochs: usize,
    pub train_rows: usize,
    pub holdout_rows: usize,
    /// Per member, after restoring the best snapshots, in standardised target units.
    pub holdout_mse: Vec<f64>,
    pub holdout_nll: Vec<f64>,
    pub elites: Vec<usize>,
    /// Mean training NLL (Σ over members) of the last epoch.
    pub last_train_nll: f64,
}

impl TrainReport {
    /// Mean holdout MSE over the elites.
    pub fn elite_mse(&self) -> f64 {
        elite_mean(&self.elites, &self.holdout_mse)
    }
    pub fn elite_nll(&self) -> f64 {
        elite_mean(&self.elites, &self.holdout_nll)
    }
}

/// Mean of a per-member quantity over the elites (NaN when there are none).
pub(crate) fn elite_mean(elites: &[usize], per_member: &[f64]) -> f64 {
    if elites.is_empty() {
        return f64::NAN;
    }
    elites.iter().map(|&i| per_member[i]).sum::<f64>() / elites.len() as f64
}

/// A forward or backward dynamics ensemble.
#[derive(Clone)]
pub struct DynamicsModel {
    cfg: DynamicsConfig,
    obs_dim: usize,
    act_dim: usize,
    ensemble: GaussianEnsemble<f32>,
    adam: Adam<f32>,
    input_norm: Standardizer<f32>,
    target_norm: Standardizer<f32>,
    elites: Vec<usize>,
    /// Rounds trained so far.
    rounds: usize,
    rng: Xoshiro256PlusPlus,
    train_ws: EnsembleWorkspace<f32>,
    /// The sane range of a prediction, per predicted state dimension then the reward: the real
    /// data's range widened by its own width plus one on each side (see [`Self::sane_range`]).
    pred_low: Vec<f32>,
    pred_high: Vec<f32>,
    /// The rows (indices into the data of the last [`Self::train`] call) of that call's holdout
    /// split, ascending: never trained on that round, so stage 2 and the error-growth
    /// measurement are held out on them. Not checkpointed: it is used within the round only.
    holdout_rows: Vec<u32>,
}

impl DynamicsModel {
    pub fn new(
        cfg: DynamicsConfig,
        obs_dim: usize,
        act_dim: usize,
        gemm: Arc<dyn Gemm<f32>>,
        seed: u64,
    ) -> Result<Self, DynamicsError> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let spec = EnsembleSpec {
            hidden: cfg.hidden.clone(),
            weight_decay: weight_decay_for(cfg.hidden.len()),
            ..EnsembleSpec::mbpo(cfg.members, obs_dim + act_dim, obs_dim + 1)
        };
        let ensemble = GaussianEnsemble::new(&spec, gemm, &mut rng)?;
        let adam = Adam::new(AdamConfig::with_lr(cfg.lr), ensemble.params());
        let train_ws = ensemble.workspace(cfg.batch);
        Ok(Self {
            elites: (0..cfg.elites.min(cfg.members)).collect(),
            input_norm: Standardizer::identity(obs_dim + act_dim),
            target_norm: Standardizer::identity(obs_dim + 1),
            cfg,
            obs_dim,
            act_dim,
            ensemble,
            adam,
            rounds: 0,
            rng,
            train_ws,
            pred_low: vec![f32::MIN; obs_dim + 1],
            pred_high: vec![f32::MAX; obs_dim + 1],
            holdout_rows: Vec::new(),
        })
    }

    pub fn config(&self) -> &DynamicsConfig {
        &self.cfg
    }
    pub fn ensemble(&self) -> &GaussianEnsemble<f32> {
        &self.ensemble
    }
    pub fn ensemble_mut(&mut self) -> &mut GaussianEnsemble<f32> {
        &mut self.ensemble
    }
    pub fn input_norm(&self) -> &Standardizer<f32> {
        &self.input_norm
    }
    pub fn target_norm(&self) -> &Standardizer<f32> {
        &self.target_norm
    }
    /// The holdout rows of the last [`Self::train`] call (ascending indices into its data).
    pub fn holdout_rows(&self) -> &[u32] {
        &self.holdout_rows
    }
    pub fn elites(&self) -> &[usize] {
        &self.elites
    }
    pub fn set_elites(&mut self, elites: Vec<usize>) {
        self.elites = elites;
    }
    pub fn rounds(&self) -> usize {
        self.rounds
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    pub fn inputs(&self) -> usize {
        self.obs_dim + self.act_dim
    }
    pub fn targets(&self) -> usize {
        self.obs_dim + 1
    }
    /// Bounds `(low, high)` of a sane prediction: per state dimension (the predicted next or
    /// previous state), then the reward. From the last round's real data: `[min − w, max + w]`
    /// with `w = max − min + 1`. Rollouts clip predictions to them and count what they clipped.
    pub fn sane_range(&self) -> (&[f32], &[f32]) {
        (&self.pred_low, &self.pred_high)
    }

    /// Widened per-dimension ranges of the states (first `obs_dim` input columns: states of
    /// the same space as the predictions in both directions) and of the reward target.
    fn fit_sane_range(&mut self, inputs: &[f32], targets: &[f32]) {
        let (s, d_in, d_out) = (self.obs_dim, self.inputs(), self.targets());
        let (lo, hi) = (&mut self.pred_low, &mut self.pred_high);
        lo.fill(f32::INFINITY);
        hi.fill(f32::NEG_INFINITY);
        let mut widen = |k: usize, v: f32| {
            lo[k] = lo[k].min(v);
            hi[k] = hi[k].max(v);
        };
        for row in inputs.chunks_exact(d_in) {
            for (k, &v) in row[..s].iter().enumerate() {
                widen(k, v);
            }
        }
        for row in targets.chunks_exact(d_out) {
            widen(s, row[s]);
        }
        for (l, h) in lo.iter_mut().zip(hi.iter_mut()) {
            let w = *h - *l + 1.0;
            *l -= w;
            *h += w;
        }
    }

    /// One round of stage-1 training on all real transitions so far.
    pub fn train(&mut self, data: &Transitions<'_>) -> Result<TrainReport, DynamicsError> {
        if !data.is_consistent() {
            return Err(DynamicsError::Inconsistent);
        }
        let needed = 2 * self.cfg.members.max(2);
        if data.len() < needed {
            return Err(DynamicsError::TooFewTransitions {
                needed,
                got: data.len(),
            });
        }
        let (d_in, d_out) = (self.inputs(), self.targets());
        let (mut inputs, mut targets) = (Vec::new(), Vec::new());
        data.model_rows_into(self.cfg.direction, &mut inputs, &mut targets);
        self.fit_sane_range(&inputs, &targets);

        // 1. Holdout split on a fresh permutation.
        let n = data.len();
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut self.rng);
        let holdout = ((n as f64 * self.cfg.holdout_ratio) as usize)
            .min(self.cfg.max_holdout)
            .max(1);
        let (hold_idx, train_idx) = order.split_at(holdout);
        self.holdout_rows.clear();
        self.holdout_rows.extend(hold_idx.iter().map(|&i| i as u32));
        self.holdout_rows.sort_unstable();
        let gather = |idx: &[usize], src: &[f32], w: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(idx.len() * w);
            for &i in idx {
                out.extend_from_slice(&src[i * w..(i + 1) * w]);
            }
            out
        };
        let (mut x_train, mut y_train) = (
            gather(train_idx, &inputs, d_in),
            gather(train_idx, &targets, d_out),
        );
        let (mut x_hold, mut y_hold) = (
            gather(hold_idx, &inputs, d_in),
            gather(hold_idx, &targets, d_out),
        );

        // 2. Refit the standardisers on the training split, then standardise both splits.
        self.input_norm.fit(&x_train)?;
        self.target_norm.fit(&y_train)?;
        standardize_in_place(&self.input_norm, &mut x_train)?;
        standardize_in_place(&self.target_norm, &mut y_train)?;
        standardize_in_place(&self.input_norm, &mut x_hold)?;
        standardize_in_place(&self.target_norm, &mut y_hold)?;

        // 3. Each member's bootstrap sample, drawn once per round.
        let e = self.cfg.members;
        let n_train = train_idx.len();
        let mut boot: Vec<Vec<usize>> = (0..e)
            .map(|_| {
                (0..n_train)
                    .map(|_| self.rng.random_range(0..n_train))
                    .collect()
            })
            .collect();

        let holdout_x_rep = replicate(&x_hold, e);
        let mut pred_ws = self.ensemble.predict_workspace(holdout);
        let mut best_mse = vec![f64::INFINITY; e];
        let mut best = self.ensemble.params().clone();
        let mut since_update = 0;
        let mut epochs = 0;
        let mut last_train_nll;
        let batch = self.cfg.batch;
        let mut xb = vec![0.0f32; e * batch * d_in];
        let mut yb = vec![0.0f32; e * batch * d_out];
        loop {
            // 3. One epoch over every member's (reshuffled) bootstrap sample.
            for b in boot.iter_mut() {
                b.shuffle(&mut self.rng);
            }
            let (mut nll_sum, mut steps) = (0.0, 0usize);
            for start in (0..n_train).step_by(batch) {
                let rows = batch.min(n_train - start);
                for (m, b) in boot.iter().enumerate() {
                    for (r, &i) in b[start..start + rows].iter().enumerate() {
                        let xo = (m * rows + r) * d_in;
                        xb[xo..xo + d_in].copy_from_slice(&x_train[i * d_in..(i + 1) * d_in]);
                        let yo = (m * rows + r) * d_out;
                        yb[yo..yo + d_out].copy_from_slice(&y_train[i * d_out..(i + 1) * d_out]);
                    }
                }
                let stats = self.ensemble.nll_step_with_workspace(
                    &xb[..e * rows * d_in],
                    &yb[..e * rows * d_out],
                    &mut self.train_ws,
                    &mut self.adam,
                )?;
                if !stats.total().is_finite() {
                    return Err(DynamicsError::NotFinite {
                        what: "the training loss",
                        epoch: epochs,
                    });
                }
                nll_sum += stats.nll;
                steps += 1;
            }
            epochs += 1;
            last_train_nll = nll_sum / steps.max(1) as f64;

            // 4. Holdout MSE per member; snapshot the members that improved by more than 1%.
            let (mse, _) = self.holdout_losses(&holdout_x_rep, &y_hold, &mut pred_ws)?;
            let mut improved = false;
            for m in 0..e {
                if !mse[m].is_finite() {
                    return Err(DynamicsError::NotFinite {
                        what: "the holdout MSE",
                        epoch: epochs,
                    });
                }
                let gain = if best_mse[m].is_finite() {
                    (best_mse[m] - mse[m]) / best_mse[m]
                } else {
                    f64::INFINITY
                };
                if gain > self.cfg.improvement {
                    best_mse[m] = mse[m];
                    best.copy_member_from(m, self.ensemble.params())?;
                    improved = true;
                }
            }
            since_update = if improved { 0 } else { since_update + 1 };
            if since_update > self.cfg.patience
                || self.cfg.max_epochs.is_some_and(|cap| epochs >= cap)
            {
                break;
            }
        }

        // 5. Best snapshots back in place; elites by holdout MSE.
        self.ensemble.params_mut().copy_values_from(&best)?;
        let (holdout_mse, holdout_nll) =
            self.holdout_losses(&holdout_x_rep, &y_hold, &mut pred_ws)?;
        let mut ranked: Vec<usize> = (0..e).collect();
        ranked.sort_by(|&a, &b| holdout_mse[a].total_cmp(&holdout_mse[b]));
        self.elites = ranked[..self.cfg.elites.min(e)].to_vec();
        self.elites.sort_unstable();
        self.rounds += 1;
        Ok(TrainReport {
            epochs,
            train_rows: n_train,
            holdout_rows: holdout,
            holdout_mse,
            holdout_nll,
            elites: self.elites.clone(),
            last_train_nll,
        })
    }

    /// Per-member holdout MSE of the mean and Gaussian NLL (mean over rows and dimensions,
    /// without the log 2π constant), in standardised target units. `x_rep` is the standardised
    /// holdout input replicated for every member (`[E][H][in]`).
    fn holdout_losses(
        &self,
        x_rep: &[f32],
        y: &[f32],
        ws: &mut EnsemblePredictWorkspace<f32>,
    ) -> Result<(Vec<f64>, Vec<f64>), DynamicsError> {
        let e = self.cfg.members;
        let d = self.targets();
        let h = y.len() / d;
        let mut mean = vec![0.0f32; e * h * d];
        let mut logvar = vec![0.0f32; e * h * d];
        self.ensemble
            .predict_with_workspace(x_rep, ws, &mut mean, &mut logvar)?;
        let mut mse = vec![0.0; e];
        let mut nll = vec![0.0; e];
        for m in 0..e {
            let (mut se, mut ll) = (0.0f64, 0.0f64);
            for (k, &target) in y.iter().enumerate() {
                let i = m * h * d + k;
                let err = f64::from(mean[i]) - f64::from(target);
                let lv = f64::from(logvar[i]);
                se += err * err;
                ll += 0.5 * (err * err * (-lv).exp() + lv);
            }
            mse[m] = se / (h * d) as f64;
            nll[m] = ll / (h * d) as f64;
        }
        Ok((mse, nll))
    }

    /// Standardises raw inputs `x` (`[n][S + A]`) with this model's input statistics.
    pub fn standardize_inputs(&self, x: &[f32]) -> Result<Vec<f32>, DynamicsError> {
        let mut xs = x.to_vec();
        standardize_in_place(&self.input_norm, &mut xs)?;
        Ok(xs)
    }

    /// Standardises raw targets `y` (`[n][S + 1]`) with this model's target statistics.
    pub fn standardize_targets(&self, y: &[f32]) -> Result<Vec<f32>, DynamicsError> {
        let mut ys = y.to_vec();
        standardize_in_place(&self.target_norm, &mut ys)?;
        Ok(ys)
    }

    /// Per-member mean and log-variance (`[E][n][S + 1]`, standardised target units) for
    /// already standardised inputs `xs` (`[n][S + A]`, the same rows for every member).
    pub fn predict_standardized_into(
        &self,
        xs: &[f32],
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<(), DynamicsError> {
        let n = xs.len() / self.inputs().max(1);
        let mut ws = self.ensemble.predict_workspace(n.min(CHUNK));
        let (e, d, d_in) = (self.cfg.members, self.targets(), self.inputs());
        let mut rep = Vec::new();
        let (mut cm, mut cl) = (Vec::new(), Vec::new());
        for start in (0..n).step_by(CHUNK) {
            let rows = CHUNK.min(n - start);
            rep.clear();
            for _ in 0..e {
                rep.extend_from_slice(&xs[start * d_in..(start + rows) * d_in]);
            }
            cm.resize(e * rows * d, 0.0);
            cl.resize(e * rows * d, 0.0);
            self.ensemble
                .predict_with_workspace(&rep, &mut ws, &mut cm, &mut cl)?;
            for m in 0..e {
                let dst = (m * n + start) * d..(m * n + start + rows) * d;
                mean[dst.clone()].copy_from_slice(&cm[m * rows * d..(m + 1) * rows * d]);
                logvar[dst].copy_from_slice(&cl[m * rows * d..(m + 1) * rows * d]);
            }
        }
        Ok(())
    }

    /// Per-member mean and log-variance for raw inputs `x` (`[n][S + A]`, the same rows for every
    /// member) in *standardised target units*: `mean`, `logvar` are `[E][n][S + 1]`.
    pub fn predict_all_members_into(
        &self,
        x: &[f32],
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<(), DynamicsError> {
        self.predict_all_members_with_workspace(
            x,
            &mut AllMembersWorkspace::default(),
            mean,
            logvar,
        )
    }

    /// [`Self::predict_all_members_into`] in the caller's buffers `buffers` (kept for this
    /// model): allocation-free once they are sized, while the number of rows stays the same.
    pub fn predict_all_members_with_workspace(
        &self,
        x: &[f32],
        buffers: &mut AllMembersWorkspace,
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<(), DynamicsError> {
        self.standardize_replicated_into(x, &mut buffers.rep)?;
        let n = x.len() / self.inputs().max(1);
        if buffers.rows != n {
            buffers.ws = None;
            buffers.rows = n;
        }
        let ws = buffers
            .ws
            .get_or_insert_with(|| self.ensemble.predict_workspace(n));
        self.ensemble
            .predict_with_workspace(&buffers.rep, ws, mean, logvar)?;
        Ok(())
    }

    /// Raw inputs `x` (`[n][S + A]`) standardised with this model's input statistics and
    /// repeated for every member into `rep` (resized to `[E][n][S + A]`; no allocation once it
    /// has grown).
    pub fn standardize_replicated_into(
        &self,
        x: &[f32],
        rep: &mut Vec<f32>,
    ) -> Result<(), DynamicsError> {
        rep.resize(self.cfg.members * x.len(), 0.0);
        let (first, rest) = rep.split_at_mut(x.len());
        self.input_norm.apply_into(x, first)?;
        for block in rest.chunks_exact_mut(x.len().max(1)) {
            block.copy_from_slice(first);
        }
        Ok(())
    }

    /// Parameters, for snapshots (the stage-2 copy M1) and checkpoints.
    pub fn params(&self) -> &Params<f32> {
        self.ensemble.params()
    }
}

/// Buffers of [`DynamicsModel::predict_all_members_with_workspace`] for one model: the standardised
/// inputs replicated for every member, and an inference workspace sized for `rows` rows.
#[derive(Default)]
pub struct AllMembersWorkspace {
    rep: Vec<f32>,
    rows: usize,
    ws: Option<EnsemblePredictWorkspace<f32>>,
}

/// MBPO's per-layer decay for its 4 hidden layers + output; other depths keep the hidden-layer
/// values in order (repeating the last) and the output layer's 1e-4.
fn weight_decay_for(hidden_layers: usize) -> Vec<f64> {
    let mbpo = crate::nn::ensemble::MBPO_WEIGHT_DECAY;
    let mut decay: Vec<f64> = (0..hidden_layers).map(|l| mbpo[l.min(3)]).collect();
    decay.push(mbpo[4]);
    decay
}

/// Rows per inference pass in [`DynamicsModel::predict_standardized_into`] (bounds memory).
const CHUNK: usize = 8192;

fn standardize_in_place(norm: &Standardizer<f32>, rows: &mut [f32]) -> Result<(), NnError> {
    let src = rows.to_vec();
    norm.apply_into(&src, rows)
}

/// `x` (`[n][d]`) repeated for each of `members` members: `[E][n][d]`.
fn replicate(x: &[f32], members: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len() * members);
    for _ in 0..members {
        out.extend_from_slice(x);
    }
    out
}

/// Everything a round changes: weights and bounds, Adam, the standardisers, elites, the round
/// count, the generator of holdout splits and bootstrap orders, and the sane range.
impl crate::checkpoint::Persist for DynamicsModel {
    fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        self.ensemble.params().save_state(w);
        self.adam.save_state(w);
        w.scope("input_norm", |w| self.input_norm.save_state(w));
        w.scope("target_norm", |w| self.target_norm.save_state(w));
        let elites: Vec<u64> = self.elites.iter().map(|&e| e as u64).collect();
        w.u64s("elites", &elites);
        w.usize("rounds", self.rounds);
        w.rng("rng", &self.rng);
        w.f32s("pred_low", &self.pred_low);
        w.f32s("pred_high", &self.pred_high);
    }
    fn load_state(
        &mut self,
        r: &mut crate::checkpoint::StateReader<'_>,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        self.ensemble.params_mut().load_state(r)?;
        self.adam.load_state(r)?;
        r.scope("input_norm", |r| self.input_norm.load_state(r))?;
        r.scope("target_norm", |r| self.target_norm.load_state(r))?;
        let elites = r.u64s("elites")?;
        if elites.is_empty() || elites.iter().any(|&e| e as usize >= self.cfg.members) {
            return Err(crate::checkpoint::CheckpointError::Invalid {
                name: "elites".into(),
                reason: format!(
                    "{elites:?} are not members of a {}-member ensemble",
                    self.cfg.members
                ),
            });
        }
        self.elites = elites.into_iter().map(|e| e as usize).collect();
        self.rounds = r.usize("rounds")?;
        self.rng = r.rng("rng")?;
        r.f32s_into("pred_low", &mut self.pred_low)?;
        r.f32s_into("pred_high", &mut self.pred_high)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    /// s' = A s + B a + N(0, σ²) with A, B fixed, reward = s·c.
    fn linear_system(n: usize, noise: f64, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let gauss = Normal::new(0.0, 1.0).unwrap();
        let a = [[0.9, 0.1, 0.0], [-0.1, 0.95, 0.05], [0.0, 0.2, 0.8]];
        let b = [[0.5, 0.0], [0.0, 0.3], [0.2, -0.2]];
        let (mut obs, mut act, mut rew, mut next) = (vec![], vec![], vec![], vec![]);
        for _ in 0..n {
            let s: Vec<f64> = (0..3).map(|_| gauss.sample(&mut rng)).collect();
            let u: Vec<f64> = (0..2).map(|_| rng.random_range(-1.0..1.0)).collect();
            for i in 0..3 {
                let mean: f64 = (0..3).map(|j| a[i][j] * s[j]).sum::<f64>()
                    + (0..2).map(|j| b[i][j] * u[j]).sum::<f64>();
                next.push((mean + noise * gauss.sample(&mut rng)) as f32);
            }
            rew.push((s[0] - 0.5 * s[2]) as f32);
            obs.extend(s.iter().map(|&v| v as f32));
            act.extend(u.iter().map(|&v| v as f32));
        }
        (obs, act, rew, next)
    }

    fn small(direction: Direction) -> DynamicsConfig {
        DynamicsConfig {
            hidden: vec![64, 64],
            members: 4,
            elites: 3,
            ..DynamicsConfig::mbpo(direction)
        }
    }

    #[test]
    fn fits_a_linear_gaussian_system_and_learns_its_noise() {
        let noise = 0.1;
        let (obs, act, rew, next) = linear_system(3000, noise, 1);
        let data = Transitions {
            obs: &obs,
            actions: &act,
            rewards: &rew,
            next_obs: &next,
            obs_dim: 3,
            act_dim: 2,
        };
        let gemm: Arc<dyn Gemm<f32>> =
            crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap();
        let mut model = DynamicsModel::new(small(Direction::Forward), 3, 2, gemm, 7).unwrap();
        let report = model.train(&data).unwrap();
        assert_eq!(report.holdout_rows, 600);
        assert_eq!(report.elites.len(), 3);
        assert!(report.epochs > 5, "{report:?}");
        // In raw units the state-delta error of the mean should be close to the noise variance.
        let (test_obs, test_act, _, test_next) = linear_system(500, noise, 99);
        let mut x = Vec::new();
        for i in 0..500 {
            x.extend_from_slice(&test_obs[i * 3..i * 3 + 3]);
            x.extend_from_slice(&test_act[i * 2..i * 2 + 2]);
        }
        let e = model.config().members;
        let mut mean = vec![0.0; e * 500 * 4];
        let mut logvar = vec![0.0; e * 500 * 4];
        model
            .predict_all_members_into(&x, &mut mean, &mut logvar)
            .unwrap();
        let (mu, sd) = (
            model.target_norm().mean().to_vec(),
            model.target_norm().std().to_vec(),
        );
        for &m in model.elites() {
            let (mut se, mut pred_var) = (0.0f64, 0.0f64);
            for i in 0..500 {
                for k in 0..3 {
                    let j = (m * 500 + i) * 4 + k;
                    let delta = f64::from(mean[j]) * f64::from(sd[k]) + f64::from(mu[k]);
                    let truth = f64::from(test_next[i * 3 + k] - test_obs[i * 3 + k]);
                    se += (delta - truth).powi(2);
                    pred_var += f64::from(logvar[j]).exp() * f64::from(sd[k]).powi(2);
                }
            }
            let (mse, var) = (se / 1500.0, pred_var / 1500.0);
            // Observed error ≈ σ² (plus a little model error); predicted variance ≈ σ².
            eprintln!(
                "member {m}: mse {mse:.5} predicted sigma {:.4} epochs {}",
                var.sqrt(),
                report.epochs
            );
            assert!(mse < 1.3 * noise * noise, "member {m}: mse {mse}");
            assert!(
                (var.sqrt() - noise).abs() < 0.15 * noise,
                "member {m}: predicted σ {}",
                var.sqrt()
            );
        }
    }

    #[test]
    fn stops_early_on_a_holdout_plateau() {
        // Pure noise targets: nothing to learn, the holdout loss plateaus at once.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let n = 800;
        let obs: Vec<f32> = (0..n * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let act: Vec<f32> = (0..n * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
        let next: Vec<f32> = (0..n * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let rew: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let data = Transitions {
            obs: &obs,
            actions: &act,
            rewards: &rew,
            next_obs: &next,
            obs_dim: 3,
            act_dim: 2,
        };
        let gemm: Arc<dyn Gemm<f32>> =
            crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap();
        let cfg = DynamicsConfig {
            max_epochs: Some(500),
            ..small(Direction::Backward)
        };
        let mut model = DynamicsModel::new(cfg, 3, 2, gemm, 1).unwrap();
        let report = model.train(&data).unwrap();
        assert!(
            report.epochs < 60,
            "trained {} epochs on noise",
            report.epochs
        );
        // Restored snapshots are the best seen: no elite is worse than the unit variance of noise
        // by much (standardised targets have variance 1).
        assert!(report.elite_mse() < 1.3, "{report:?}");
        // A second round warm-starts: still trains and reports.
        let again = model.train(&data).unwrap();
        assert_eq!(model.rounds(), 2);
        assert!(again.epochs >= 5);
    }

    #[test]
    fn too_little_data_is_an_error() {
        let gemm: Arc<dyn Gemm<f32>> =
            crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap();
        let mut model = DynamicsModel::new(small(Direction::Forward), 1, 1, gemm, 1).unwrap();
        let data = Transitions {
            obs: &[0.0; 3],
            actions: &[0.0; 3],
            rewards: &[0.0; 3],
            next_obs: &[0.0; 3],
            obs_dim: 1,
            act_dim: 1,
        };
        assert_eq!(
            model.train(&data).unwrap_err().to_string(),
            "dynamics training needs at least 8 transitions, got 3"
        );
    }
}
