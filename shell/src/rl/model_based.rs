//! The model-based loop shared by MBPO, BMPO, the USB-PO-like variant and DEMBPO (docs/design.md §1.1,
//! §1.6): one [`Learner`] whose configuration picks the rollout mode, the λ schedule of stage 2
//! and the bias estimate.
//!
//! After each env step (on top of the shared loop in [`super::train`]):
//! 1. the reverse policy (when backward rollouts are on) takes one maximum-likelihood step on the
//!    recent real transitions;
//! 2. every `model_train_freq` steps from the end of the random steps on, a *model round*:
//!    keep M1 (copies of the ensembles) → stage 1 (maximum likelihood, early stopping, elites) →
//!    stage 2 when the λ schedule runs it (from the second round on) → ε for adaptive-error →
//!    `rollout_batch` rollouts through the core's selection rule into `D_model` → one row of
//!    `model.csv`;
//! 3. `G` SAC updates on batches of which a fraction `real_ratio` comes from `D_env`.
//!
//! Wall-clock timing per phase goes to `timing.csv`, never into the CSV files that a determinism
//! check compares.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use dembpo_core::rollout::{
    RolloutError, RolloutMode, RolloutStats, Transition as ModelTransition, calibrate_epsilon,
};
use dembpo_core::schedule::{BetaSchedule, HorizonSchedule, LambdaSchedule};
use rand::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::config::ConfigError;
use super::replay::{Batch, Pool, ReplayBuffer, Transition, TransitionDims};
use super::run_dir::{Cell, CsvLog, RunDir};
use super::sac::{ActMode, PolicyWorkspace, Sac, SacConfig, UpdateStats};
use super::train::{Learner, Metrics, Stream, TrainError, rng_stream};
use crate::checkpoint::{CheckpointError, Persist, StateReader, StateWriter};
use crate::env::{EnvSpec, Termination};
use crate::model::growth::{RealRows, measure_growth};
use crate::model::reverse_policy::{ReversePolicy, ReversePolicyConfig};
use crate::model::rollout::{
    BatchPolicy, GemmRolloutModel, RolloutModelError, RolloutScratch, RoundBuffers, rollout_round,
};
use crate::model::stage2::{BiasEstimate, Stage2Config, Stage2Report, stage2_update};
use crate::model::{Direction, DynamicsConfig, DynamicsModel, TrainReport, Transitions};
use crate::nn::Gemm;

/// Which rollout of docs/design.md §1.5.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RolloutKind {
    Forward,
    Bidirectional,
    /// The paper's literal rule: keep the shorter of k1 ~ U{1..H−1} and H − k1.
    AdaptiveLength,
    /// DEMBPO's budget split (docs/rollout.md), the default.
    AdaptiveSplit,
    AdaptiveError,
}

impl RolloutKind {
    pub const ALL: [RolloutKind; 5] = [
        Self::Forward,
        Self::Bidirectional,
        Self::AdaptiveLength,
        Self::AdaptiveSplit,
        Self::AdaptiveError,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Forward => "forward",
            Self::Bidirectional => "bidirectional",
            Self::AdaptiveLength => "adaptive-length",
            Self::AdaptiveSplit => "adaptive-split",
            Self::AdaptiveError => "adaptive-error",
        }
    }

    /// Whether each start state's kept length depends on the round (so `D_model`'s window is
    /// sized from what rounds actually keep, not from `H` per start).
    pub fn is_adaptive(self) -> bool {
        matches!(
            self,
            Self::AdaptiveLength | Self::AdaptiveSplit | Self::AdaptiveError
        )
    }

    pub fn uses_backward(self) -> bool {
        self != Self::Forward
    }

    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            ConfigError::Invalid(format!(
                "unknown rollout mode '{s}'; valid: forward, bidirectional, adaptive-length, adaptive-split, adaptive-error"
            ))
        })
    }
}

/// The λ schedule as written in configurations: `decay`, `constant:C`, `inverted` or `none`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Lambda(pub LambdaSchedule);

impl Lambda {
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        let bad = || {
            ConfigError::Invalid(format!(
                "unknown λ schedule '{s}'; valid: decay, constant:C (0 ≤ C ≤ 1), inverted, none"
            ))
        };
        let schedule = match s {
            "decay" => LambdaSchedule::DECAY,
            "inverted" => LambdaSchedule::INVERTED,
            "none" => LambdaSchedule::None,
            _ => match s.strip_prefix("constant:") {
                Some(c) => LambdaSchedule::Constant(c.parse().map_err(|_| bad())?),
                None => return Err(bad()),
            },
        };
        schedule.validate().map(Lambda).map_err(|_| bad())
    }
}

impl TryFrom<String> for Lambda {
    type Error = ConfigError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        Lambda::parse(&s)
    }
}

impl From<Lambda> for String {
    fn from(l: Lambda) -> String {
        match l.0 {
            LambdaSchedule::Constant(c) => format!("constant:{c}"),
            LambdaSchedule::Inverted { .. } => "inverted".into(),
            LambdaSchedule::None => "none".into(),
            LambdaSchedule::Decay { .. } => "decay".into(),
        }
    }
}

/// Settings of the model-based loop (`[model_based]` in TOML). Defaults: MBPO's configuration
/// for Hopper (Janner et al. 2019, `mbpo/examples/config/hopper.py`; docs/design.md §1.1–1.5); the
/// per-environment presets override what differs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelBasedConfig {
    /// Env steps between model rounds (250; Humanoid 1000).
    pub model_train_freq: u64,
    /// Start states per round (100 000).
    pub rollout_batch: usize,
    /// Rounds of rollouts `D_model` holds, counted in epochs (1).
    pub retain_epochs: u64,
    /// Env steps per epoch (1000; InvertedPendulum 250).
    pub epoch_length: u64,
    /// `[e0, e1, h0, h1]` (Hopper `[20, 150, 1, 15]`).
    pub horizon: [u32; 4],
    /// `bidirectional` (BMPO): the backward paths' schedule `[e0, e1, h0, h1]`
    /// (`backward_rollout_schedule`); `None`: the forward schedule.
    pub backward_horizon: Option<[u32; 4]>,
    /// Fraction of each SAC batch from `D_env` (0.05).
    pub real_ratio: f64,
    /// SAC updates per env step, `G` (Hopper 20).
    pub updates_per_step: usize,
    pub rollout: RolloutKind,
    pub lambda: Lambda,
    pub bias: BiasEstimate,
    /// Adaptive-error ε = `epsilon_multiplier` × the `epsilon_quantile` of the accumulated
    /// disagreement per direction along unbounded H-step paths (our choice; no published value
    /// exists).
    pub epsilon_quantile: f64,
    pub epsilon_multiplier: f64,
    /// BMPO's value weighting of the start states, `p ∝ exp(β_eff·V)` with
    /// `β_eff = min(β(epoch), 10/(max V − min V))`: the schedule `[e0, e1, β0, β1]`
    /// (`beta_schedule`; BMPO's Hopper config by default).
    pub beta_schedule: [f64; 4],
    /// Dynamics ensembles: members, elites, hidden widths (Humanoid 4 × 400).
    pub members: usize,
    pub elites: usize,
    pub model_hidden: Vec<usize>,
    /// Hard cap on stage-1 epochs per round (MBPO: none).
    pub max_model_epochs: Option<usize>,
    /// Stage-2 settings (docs/design.md §1.3).
    pub stage2_steps: usize,
    pub stage2_lr: f64,
    pub stage2_batch: usize,
    /// Reverse policy (docs/design.md §1.4).
    pub reverse_hidden: Vec<usize>,
    /// Refuse to start when `D_model` would need more than this many bytes.
    pub max_pool_bytes: u64,
}

impl Default for ModelBasedConfig {
    fn default() -> Self {
        Self {
            model_train_freq: 250,
            rollout_batch: 100_000,
            retain_epochs: 1,
            epoch_length: 1000,
            horizon: HorizonSchedule::HOPPER.as_array(),
            backward_horizon: None,
            real_ratio: 0.05,
            updates_per_step: 20,
            rollout: RolloutKind::AdaptiveSplit,
            lambda: Lambda(LambdaSchedule::DECAY),
            bias: BiasEstimate::Data,
            epsilon_quantile: 0.5,
            epsilon_multiplier: 1.0,
            beta_schedule: BetaSchedule::HOPPER.as_array(),
            members: 7,
            elites: 5,
            model_hidden: vec![200; 4],
            max_model_epochs: None,
            stage2_steps: 100,
            stage2_lr: 1e-4,
            stage2_batch: 1024,
            reverse_hidden: vec![256, 256],
            // 24 GiB machine: leave room for everything else (docs/design.md §1.1).
            max_pool_bytes: 16 << 30,
        }
    }
}

impl ModelBasedConfig {
    pub fn horizon_schedule(&self) -> Result<HorizonSchedule, ConfigError> {
        let [e0, e1, h0, h1] = self.horizon;
        HorizonSchedule::new(e0, e1, h0, h1).map_err(|e| {
            ConfigError::Invalid(format!("model_based.horizon = {:?}: {e}", self.horizon))
        })
    }

    /// `bidirectional`'s backward schedule (the forward one unless set).
    pub fn backward_schedule(&self) -> Result<HorizonSchedule, ConfigError> {
        match self.backward_horizon {
            None => self.horizon_schedule(),
            Some(b @ [e0, e1, h0, h1]) => HorizonSchedule::new(e0, e1, h0, h1).map_err(|e| {
                ConfigError::Invalid(format!("model_based.backward_horizon = {b:?}: {e}"))
            }),
        }
    }

    /// BMPO's β schedule.
    pub fn beta(&self) -> Result<BetaSchedule, ConfigError> {
        let [e0, e1, b0, b1] = self.beta_schedule;
        let epoch =
            |e: f64| (e >= 0.0 && e.fract() == 0.0 && e <= f64::from(u32::MAX)).then_some(e as u32);
        match (epoch(e0), epoch(e1)) {
            (Some(a), Some(b)) => BetaSchedule::new(a, b, b0, b1).map_err(|e| {
                ConfigError::Invalid(format!(
                    "model_based.beta_schedule = {:?}: {e}",
                    self.beta_schedule
                ))
            }),
            _ => Err(ConfigError::Invalid(format!(
                "model_based.beta_schedule = {:?}: the epochs must be whole numbers >= 0",
                self.beta_schedule
            ))),
        }
    }

    /// The rollout mode at horizon `h` (backward length `hb` for bidirectional, ε for
    /// adaptive-error and the models' error growth `[forward, backward]` for adaptive-split).
    pub fn mode(&self, h: u32, hb: u32, epsilon: f32, growth: [f32; 2]) -> RolloutMode {
        match self.rollout {
            RolloutKind::Forward => RolloutMode::Forward { horizon: h },
            RolloutKind::Bidirectional => RolloutMode::Bidirectional {
                forward: h,
                backward: hb,
            },
            RolloutKind::AdaptiveLength => RolloutMode::AdaptiveLength { horizon: h },
            RolloutKind::AdaptiveSplit => RolloutMode::AdaptiveSplit { horizon: h, growth },
            RolloutKind::AdaptiveError => RolloutMode::AdaptiveError {
                horizon: h,
                epsilon,
            },
        }
    }

    /// `D_model`'s capacity: `retain_epochs × epoch_length / model_train_freq × rollout_batch ×`
    /// the most transitions one start state can give at the largest horizon (docs/design.md §1.1).
    pub fn pool_capacity(&self) -> Result<usize, ConfigError> {
        let h = self.horizon_schedule()?.max_horizon();
        let hb = self.backward_schedule()?.max_horizon();
        self.pool_window(h, hb)
    }

    /// The model pool's size at horizon `h` (docs/design.md §1.1: `retain_epochs × epoch_length /
    /// model_train_freq × rollout_batch × h` transitions, per start state the most the rollout
    /// mode keeps): MBPO resizes its pool to this whenever the horizon changes, keeping the
    /// newest samples. The memory is allocated once at the longest horizon
    /// ([`Self::pool_capacity`]) and sampling is limited to this window ([`Pool::set_window`]).
    /// Rounds of rollouts `D_model` retains: `retain_epochs × epoch_length / model_train_freq`,
    /// rounded up.
    pub fn retained_rounds(&self) -> u64 {
        (self.retain_epochs * self.epoch_length).div_ceil(self.model_train_freq.max(1))
    }

    pub fn pool_window(&self, h: u32, hb: u32) -> Result<usize, ConfigError> {
        let per_start = u64::from(self.mode(h, hb, 0.0, [1.0; 2]).max_transitions());
        let cap = self
            .retained_rounds()
            .saturating_mul(self.rollout_batch as u64)
            .saturating_mul(per_start);
        usize::try_from(cap).map_err(|_| {
            ConfigError::Invalid(format!("model pool of {cap} transitions is too large"))
        })
    }

    /// Refuses a model pool larger than `max_pool_bytes` for `spec`'s dimensions (checked before
    /// a run folder is created, so a refused run leaves nothing behind).
    pub fn check_pool_fits(&self, spec: &EnvSpec) -> Result<(), ConfigError> {
        let capacity = self.pool_capacity()?;
        let dims = TransitionDims {
            obs: spec.obs_dim,
            act: spec.act_dim,
        };
        let bytes = Pool::bytes_for(dims, capacity) as u64;
        if bytes > self.max_pool_bytes {
            return Err(ConfigError::Invalid(format!(
                "the model pool would need {:.1} GiB ({capacity} transitions of {} floats), more than \
                 model_based.max_pool_bytes = {:.1} GiB; lower model_based.rollout_batch or the horizon, or use \
                 the truncated observations of the MBPO presets",
                bytes as f64 / (1u64 << 30) as f64,
                2 * spec.obs_dim + spec.act_dim + 2,
                self.max_pool_bytes as f64 / (1u64 << 30) as f64
            )));
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        self.horizon_schedule()?;
        if self.model_train_freq == 0 {
            return bad("model_based.model_train_freq must be at least 1".into());
        }
        if self.epoch_length == 0 {
            return bad("model_based.epoch_length must be at least 1".into());
        }
        if self.rollout_batch == 0 {
            return bad("model_based.rollout_batch must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.real_ratio) {
            return bad(format!(
                "model_based.real_ratio = {} must lie in [0, 1]",
                self.real_ratio
            ));
        }
        if self.elites == 0 || self.elites > self.members {
            return bad(format!(
                "model_based.elites = {} must lie in 1..={} (members)",
                self.elites, self.members
            ));
        }
        self.backward_schedule()?;
        self.beta()?;
        if !(0.0..=1.0).contains(&self.epsilon_quantile)
            || self.epsilon_multiplier.is_nan()
            || self.epsilon_multiplier < 0.0
        {
            return bad(
                "model_based.epsilon_quantile must lie in [0, 1] and epsilon_multiplier be ≥ 0"
                    .into(),
            );
        }
        Ok(())
    }
}

/// A variant of docs/design.md §1.6: what its rollout, λ schedule and bias are.
pub fn variant_defaults(algo: &str) -> Option<(RolloutKind, LambdaSchedule, BiasEstimate)> {
    Some(match algo {
        "mbpo" => (
            RolloutKind::Forward,
            LambdaSchedule::None,
            BiasEstimate::Data,
        ),
        "bmpo" => (
            RolloutKind::Bidirectional,
            LambdaSchedule::None,
            BiasEstimate::Data,
        ),
        "usbpo" => (
            RolloutKind::Forward,
            LambdaSchedule::EQUAL,
            BiasEstimate::Disagreement,
        ),
        "dembpo" => (
            RolloutKind::AdaptiveSplit,
            LambdaSchedule::DECAY,
            BiasEstimate::Data,
        ),
        "dembpo-no-constraint" => (
            RolloutKind::AdaptiveSplit,
            LambdaSchedule::None,
            BiasEstimate::Data,
        ),
        "dembpo-forward-only" => (
            RolloutKind::Forward,
            LambdaSchedule::DECAY,
            BiasEstimate::Data,
        ),
        _ => return None,
    })
}

/// The metric columns this learner adds to `progress.csv`.
const REVERSE_NLL: &str = "model/reverse_nll";

/// `model.csv`: one row per model round.
pub const MODEL_COLUMNS: [&str; 51] = [
    "round",
    "step",
    "epoch",
    "rollout/horizon",
    "model/lambda",
    "model/epochs",
    "model/holdout_mse",
    "model/holdout_nll",
    "model/bwd_epochs",
    "model/bwd_holdout_mse",
    "model/bwd_holdout_nll",
    "model/stage2_steps",
    "model/bias_w2_before",
    "model/bias_w2_after",
    "model/shift_w2_before",
    "model/shift_w2_after",
    "model/stage2_holdout_mse",
    "model/bwd_bias_w2_before",
    "model/bwd_bias_w2_after",
    "model/bwd_shift_w2_before",
    "model/bwd_shift_w2_after",
    "model/bwd_stage2_holdout_mse",
    "model/reverse_nll",
    "rollout/epsilon",
    "rollout/starts",
    "rollout/forward_count",
    "rollout/backward_count",
    "rollout/forward_mean_length",
    "rollout/backward_mean_length",
    "rollout/forward_error",
    "rollout/backward_error",
    "rollout/terminal",
    "rollout/backward_fraction",
    "rollout/pool_size",
    "rollout/pool_backward_fraction",
    "rollout/clipped",
    // Imagined transitions kept this round, both directions.
    "rollout/kept",
    // adaptive-split: mean k1, mean k2 over start states, and the fractions of start states whose
    // whole budget went forward (k2 = 0) or backward (k1 = 0).
    "rollout/split_forward_mean",
    "rollout/split_backward_mean",
    "rollout/split_forward_only",
    "rollout/split_backward_only",
    // Open-loop error on held-out real segments (docs/rollout.md): the fitted per-step growth,
    // the error after one step and after H steps, per model.
    "model/forward_growth",
    "model/forward_error_1",
    "model/forward_error_h",
    "model/backward_growth",
    "model/backward_error_1",
    "model/backward_error_h",
    // Stage 2 on stage 1's holdout rows: the stage-1 elites' MSE there before stage 2 (compare
    // with model/stage2_holdout_mse after it), and its guard (0 quiet, 1 shortened, 2 undone).
    "model/stage2_holdout_mse_before",
    "model/stage2_guard",
    "model/bwd_stage2_holdout_mse_before",
    "model/bwd_stage2_guard",
];

/// `timing.csv`: wall-clock seconds per phase since the previous round.
const TIMING_COLUMNS: [&str; 6] = [
    "round",
    "step",
    "time/model_s",
    "time/rollout_s",
    "time/policy_s",
    "time/other_s",
];

/// The forward policy for rollouts: the SAC actor, stochastic, in chunks of its workspace.
struct SacPolicy<'a> {
    sac: &'a Sac,
    ws: &'a mut PolicyWorkspace,
}

impl BatchPolicy for SacPolicy<'_> {
    fn sample_actions_into(
        &mut self,
        states: &[f32],
        rng: &mut dyn RngCore,
        actions: &mut [f32],
    ) -> Result<(), String> {
        let (o, a) = (self.sac.obs_dim(), self.sac.act_dim());
        let cap = self.ws.capacity();
        let n = states.len() / o;
        for start in (0..n).step_by(cap) {
            let rows = cap.min(n - start);
            self.sac
                .act_with_workspace(
                    &states[start * o..(start + rows) * o],
                    ActMode::Stochastic,
                    rng,
                    self.ws,
                    &mut actions[start * a..(start + rows) * a],
                )
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// FIFO bookkeeping of how many transitions in `D_model` came from backward steps.
#[derive(Default)]
struct PoolDirections {
    runs: VecDeque<(usize, bool)>,
    total: usize,
    backward: usize,
}

impl PoolDirections {
    fn push(&mut self, count: usize, backward: bool, capacity: usize) {
        if count == 0 {
            return;
        }
        self.runs.push_back((count, backward));
        self.total += count;
        if backward {
            self.backward += count;
        }
        while self.total > capacity {
            let excess = self.total - capacity;
            let front = self.runs.front_mut().expect("total > 0 means a run");
            let take = excess.min(front.0);
            front.0 -= take;
            self.total -= take;
            if front.1 {
                self.backward -= take;
            }
            if front.0 == 0 {
                self.runs.pop_front();
            }
        }
    }

    fn backward_fraction(&self) -> f64 {
        if self.total == 0 {
            0.0
        } else {
            self.backward as f64 / self.total as f64
        }
    }
}

/// BMPO's start weights `exp(β_eff·(V − max V))`, β_eff = min(β, 10 / (max V − min V)) (0 when
/// all values are equal): proportional to `exp(β_eff·V)`, shifted so the largest is 1.
pub fn start_weights(values: &[f64], beta: f64) -> Vec<f64> {
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let beta = if hi > lo {
        beta.min(10.0 / (hi - lo))
    } else {
        0.0
    };
    values.iter().map(|v| (beta * (v - hi)).exp()).collect()
}

/// adaptive-split's split over one round's start states.
#[derive(Clone, Copy)]
struct SplitSummary {
    /// Mean steps given to each direction.
    mean: [f64; 2],
    /// Fraction of start states whose whole budget went to one direction.
    only: [f64; 2],
}

impl SplitSummary {
    /// `None` when no path was split (the other modes).
    fn of(paths: &[dembpo_core::rollout::PathState]) -> Option<Self> {
        let k = |p: &dembpo_core::rollout::PathState| {
            [p.split(Direction::Forward), p.split(Direction::Backward)]
        };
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

/// The transitions kept by the last rounds that `D_model` retains: the adaptive modes' window.
#[derive(Default)]
struct KeptWindow {
    rounds: VecDeque<u64>,
}

impl KeptWindow {
    /// Records this round's kept transitions; returns the window: what the last
    /// [`ModelBasedConfig::retained_rounds`] rounds kept.
    fn push(&mut self, kept: u64, cfg: &ModelBasedConfig) -> usize {
        let keep = usize::try_from(cfg.retained_rounds().max(1)).unwrap_or(usize::MAX);
        self.rounds.push_back(kept);
        while self.rounds.len() > keep {
            self.rounds.pop_front();
        }
        usize::try_from(self.rounds.iter().sum::<u64>()).unwrap_or(usize::MAX)
    }
}

/// Wall-clock seconds per phase.
#[derive(Default)]
struct Timing {
    model: f64,
    rollout: f64,
    policy: f64,
    last_round: Option<Instant>,
}

/// The model-based learner.
pub struct ModelBasedLearner {
    cfg: ModelBasedConfig,
    spec: EnvSpec,
    termination: Termination,
    init_steps: u64,
    sac: Sac,
    forward: DynamicsModel,
    backward: Option<DynamicsModel>,
    reverse: Option<ReversePolicy>,
    horizon: HorizonSchedule,
    backward_horizon: HorizonSchedule,
    beta: BetaSchedule,
    pool_capacity: usize,
    policy_rng: Xoshiro256PlusPlus,
    replay_rng: Xoshiro256PlusPlus,
    model_rng: Xoshiro256PlusPlus,
    rollout_rng: Xoshiro256PlusPlus,
    batch: Batch,
    policy_ws: PolicyWorkspace,
    scratch: RolloutScratch,
    round_buffers: RoundBuffers,
    round: u32,
    model_log: CsvLog,
    timing_log: CsvLog,
    timing: Timing,
    pool_dirs: PoolDirections,
    kept_window: KeptWindow,
    reverse_nll: (f64, u64),
}

/// Rows of the policy workspace used for rollouts and value estimates.
const POLICY_CHUNK: usize = 8192;

impl ModelBasedLearner {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        cfg: ModelBasedConfig,
        sac_cfg: SacConfig,
        spec: &EnvSpec,
        termination: Termination,
        init_steps: u64,
        seed: u64,
        gemm: Arc<dyn Gemm<f32>>,
        run: &RunDir,
    ) -> Result<Self, TrainError> {
        cfg.validate()?;
        cfg.check_pool_fits(spec)?;
        let horizon = cfg.horizon_schedule()?;
        let backward_horizon = cfg.backward_schedule()?;
        let beta = cfg.beta()?;
        let pool_capacity = cfg.pool_capacity()?;
        let dims = TransitionDims {
            obs: spec.obs_dim,
            act: spec.act_dim,
        };
        let mut init_rng = rng_stream(seed, Stream::Init);
        let sac = Sac::new(
            spec.obs_dim,
            spec.act_dim,
            sac_cfg,
            gemm.clone(),
            &mut init_rng,
        )?;
        let dyn_cfg = |direction| DynamicsConfig {
            members: cfg.members,
            elites: cfg.elites,
            hidden: cfg.model_hidden.clone(),
            max_epochs: cfg.max_model_epochs,
            ..DynamicsConfig::mbpo(direction)
        };
        let mut model_rng = rng_stream(seed, Stream::Model);
        let forward = DynamicsModel::new(
            dyn_cfg(Direction::Forward),
            spec.obs_dim,
            spec.act_dim,
            gemm.clone(),
            model_rng.next_u64(),
        )
        .map_err(model_error)?;
        let (backward, reverse) = if cfg.rollout.uses_backward() {
            let b = DynamicsModel::new(
                dyn_cfg(Direction::Backward),
                spec.obs_dim,
                spec.act_dim,
                gemm.clone(),
                model_rng.next_u64(),
            )
            .map_err(model_error)?;
            let r_cfg = ReversePolicyConfig {
                hidden: cfg.reverse_hidden.clone(),
                skip: usize::try_from(init_steps).unwrap_or(usize::MAX),
                ..ReversePolicyConfig::default()
            };
            let r = ReversePolicy::new(r_cfg, spec.obs_dim, spec.act_dim, gemm, &mut init_rng)?;
            (Some(b), Some(r))
        } else {
            (None, None)
        };
        let batch = Batch::new(dims, sac.config().batch_size);
        let policy_ws = sac.policy_workspace(POLICY_CHUNK);
        Ok(Self {
            model_log: run.csv("model.csv", &MODEL_COLUMNS)?,
            timing_log: run.csv("timing.csv", &TIMING_COLUMNS)?,
            cfg,
            spec: spec.clone(),
            termination,
            init_steps,
            sac,
            forward,
            backward,
            reverse,
            horizon,
            backward_horizon,
            beta,
            pool_capacity,
            policy_rng: rng_stream(seed, Stream::Policy),
            replay_rng: rng_stream(seed, Stream::Replay),
            model_rng,
            rollout_rng: rng_stream(seed, Stream::Rollout),
            batch,
            policy_ws,
            scratch: RolloutScratch::default(),
            round_buffers: RoundBuffers::default(),
            round: 0,
            timing: Timing::default(),
            pool_dirs: PoolDirections::default(),
            kept_window: KeptWindow::default(),
            reverse_nll: (0.0, 0),
        })
    }

    pub fn sac(&self) -> &Sac {
        &self.sac
    }
    pub fn forward_model(&self) -> &DynamicsModel {
        &self.forward
    }
    pub fn backward_model(&self) -> Option<&DynamicsModel> {
        self.backward.as_ref()
    }
    pub fn reverse_policy(&self) -> Option<&ReversePolicy> {
        self.reverse.as_ref()
    }
    pub fn rounds(&self) -> u32 {
        self.round
    }

    /// `n` states drawn uniformly from `D_env`.
    fn uniform_starts(&mut self, real: &Pool, n: usize) -> Vec<f32> {
        let o = self.spec.obs_dim;
        let mut out = Vec::with_capacity(n * o);
        for _ in 0..n {
            let i = dembpo_core::random::uniform_index(&mut self.rollout_rng, real.len());
            out.extend_from_slice(real.get(i).obs);
        }
        out
    }

    /// BMPO's start states (`_get_start_obs`): candidates drawn uniformly from `D_env`, re-drawn
    /// with replacement with probability ∝ exp(β_eff·V(s)), β_eff = min(β, 10 / (max V − min V))
    /// (BMPO's "prevent NAN" cap); β = 0 keeps the candidates.
    fn value_weighted_starts(
        &mut self,
        candidates: &[f32],
        beta: f64,
    ) -> Result<Vec<f32>, TrainError> {
        if beta == 0.0 {
            return Ok(candidates.to_vec());
        }
        let o = self.spec.obs_dim;
        let n = candidates.len() / o;
        let values = self.state_values(candidates)?;
        let weights = start_weights(&values, beta);
        let mut cdf = Vec::with_capacity(n);
        let mut acc = 0.0;
        for w in &weights {
            acc += w;
            cdf.push(acc);
        }
        let mut out = Vec::with_capacity(n * o);
        for _ in 0..n {
            let u = dembpo_core::random::uniform01(&mut self.rollout_rng) * acc;
            let i = cdf.partition_point(|c| *c < u).min(n - 1);
            out.extend_from_slice(&candidates[i * o..(i + 1) * o]);
        }
        Ok(out)
    }

    /// BMPO's value estimate (`self._value + self._target_value`): the mean of the twin critics
    /// at (s, a₁) plus the mean of the twin target critics at (s, a₂), a₁ and a₂ two independent
    /// samples of π(s), for rows of `states`.
    fn state_values(&mut self, states: &[f32]) -> Result<Vec<f64>, TrainError> {
        let (o, a) = (self.spec.obs_dim, self.spec.act_dim);
        let n = states.len() / o;
        let mut values = vec![0.0f64; n];
        let mut act = vec![0.0f32; POLICY_CHUNK * a];
        let mut sa = vec![0.0f32; POLICY_CHUNK * (o + a)];
        let mut ws = self.sac.critic().predict_workspace(POLICY_CHUNK);
        let mut q = vec![0.0f32; 2 * POLICY_CHUNK];
        for target in [false, true] {
            for start in (0..n).step_by(POLICY_CHUNK) {
                let rows = POLICY_CHUNK.min(n - start);
                let s = &states[start * o..(start + rows) * o];
                self.sac.act_with_workspace(
                    s,
                    ActMode::Stochastic,
                    &mut self.model_rng,
                    &mut self.policy_ws,
                    &mut act[..rows * a],
                )?;
                for r in 0..rows {
                    sa[r * (o + a)..r * (o + a) + o].copy_from_slice(&s[r * o..(r + 1) * o]);
                    sa[r * (o + a) + o..(r + 1) * (o + a)]
                        .copy_from_slice(&act[r * a..(r + 1) * a]);
                }
                let critic = if target {
                    self.sac.critic_target()
                } else {
                    self.sac.critic()
                };
                critic.predict_with_workspace(
                    &sa[..rows * (o + a)],
                    &mut ws,
                    &mut q[..2 * rows],
                )?;
                for r in 0..rows {
                    values[start + r] += 0.5 * (f64::from(q[r]) + f64::from(q[rows + r]));
                }
            }
        }
        Ok(values)
    }

    /// Inputs (s, a) from `d^π_{M1}` for stage 2's shift term: half pairs from `D_model`, half
    /// real states with current-policy actions (for the backward model: s' with reverse-policy
    /// actions, and D_model's (s', a)).
    fn shift_inputs(
        &mut self,
        replay: &ReplayBuffer,
        dir: Direction,
        n: usize,
    ) -> Result<Vec<f32>, TrainError> {
        let (o, a) = (self.spec.obs_dim, self.spec.act_dim);
        let mut out = Vec::with_capacity(n * (o + a));
        let from_model = if replay.model().is_empty() { 0 } else { n / 2 };
        for _ in 0..from_model {
            let t = replay
                .model()
                .get(replay.model().sample_index(&mut self.model_rng));
            out.extend_from_slice(if dir == Direction::Forward {
                t.obs
            } else {
                t.next_obs
            });
            out.extend_from_slice(t.action);
        }
        let rest = n - from_model;
        let mut states = Vec::with_capacity(rest * o);
        for _ in 0..rest {
            let t = replay.real().get(dembpo_core::random::uniform_index(
                &mut self.model_rng,
                replay.real().len(),
            ));
            states.extend_from_slice(if dir == Direction::Forward {
                t.obs
            } else {
                t.next_obs
            });
        }
        let mut actions = vec![0.0f32; rest * a];
        match (dir, self.reverse.as_mut()) {
            (Direction::Backward, Some(reverse)) => {
                reverse
                    .sample_actions_into(&states, &mut self.model_rng, &mut actions)
                    .map_err(policy_error)?;
            }
            _ => {
                let mut p = SacPolicy {
                    sac: &self.sac,
                    ws: &mut self.policy_ws,
                };
                p.sample_actions_into(&states, &mut self.model_rng, &mut actions)
                    .map_err(policy_error)?;
            }
        }
        for r in 0..rest {
            out.extend_from_slice(&states[r * o..(r + 1) * o]);
            out.extend_from_slice(&actions[r * a..(r + 1) * a]);
        }
        Ok(out)
    }

    /// One rollout round through the core's rule with the SAC policy, the ensembles and the
    /// reverse policy. `own` gives the RNG and buffers to use; `None`: the rollout stream and the
    /// round buffers kept between rounds.
    fn run_rollouts(
        &mut self,
        mode: RolloutMode,
        start_forward: &[f32],
        start_backward: &[f32],
        own: Option<(&mut Xoshiro256PlusPlus, &mut RoundBuffers)>,
        sink: &mut dyn FnMut(&ModelTransition<'_>),
    ) -> Result<RolloutStats, RolloutError<RolloutModelError>> {
        let (rng, buffers) = match own {
            Some((rng, buffers)) => (rng, buffers),
            None => (&mut self.rollout_rng, &mut self.round_buffers),
        };
        let mut policy = SacPolicy {
            sac: &self.sac,
            ws: &mut self.policy_ws,
        };
        let mut model = GemmRolloutModel {
            forward: &self.forward,
            backward: self.backward.as_ref(),
            policy: &mut policy,
            reverse_policy: self.reverse.as_mut().map(|r| r as &mut dyn BatchPolicy),
            scratch: &mut self.scratch,
        };
        rollout_round(
            mode,
            &mut model,
            self.termination,
            start_forward,
            start_backward,
            rng,
            buffers,
            sink,
        )
    }

    /// ε for adaptive-error, calibrated on what ε bounds: the accumulated disagreement of each
    /// direction along whole H-step adaptive-error paths run without a bound (ε = ∞) from up to
    /// 2048 real start states; ε is its `epsilon_quantile` × `epsilon_multiplier` (defaults 0.5
    /// and 1: about half the directions would close before the budget runs out).
    fn calibrate_epsilon(&mut self, real: &Pool, h: u32) -> Result<f32, TrainError> {
        let n = real.len().min(2048);
        // A child stream, so the calibration's draws never shift the rollouts'.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(self.model_rng.next_u64());
        let mut starts = Vec::with_capacity(n * self.spec.obs_dim);
        for _ in 0..n {
            let i = dembpo_core::random::uniform_index(&mut rng, real.len());
            starts.extend_from_slice(real.get(i).obs);
        }
        let mut buffers = RoundBuffers::default();
        let unbounded = RolloutMode::AdaptiveError {
            horizon: h,
            epsilon: f32::INFINITY,
        };
        self.run_rollouts(
            unbounded,
            &starts,
            &starts,
            Some((&mut rng, &mut buffers)),
            &mut |_: &ModelTransition<'_>| {},
        )
        .map_err(|e| TrainError::Model(format!("ε calibration rollout: {e}")))?;
        // The calibration's clipped predictions are not the round's.
        self.scratch.take_clipped();
        let mut samples: Vec<f32> = buffers
            .paths()
            .iter()
            .flat_map(dembpo_core::rollout::PathState::kept_errors)
            .collect();
        calibrate_epsilon(
            &mut samples,
            self.cfg.epsilon_quantile as f32,
            self.cfg.epsilon_multiplier as f32,
        )
        .map_err(|e| TrainError::Model(format!("ε calibration: {e}")))
    }

    /// One model round at env step `step` (docs/design.md §1.1–1.5).
    fn model_round(&mut self, step: u64, replay: &mut ReplayBuffer) -> Result<(), TrainError> {
        let t0 = Instant::now();
        let real = replay.real();
        let data = Transitions {
            obs: real.observations(),
            actions: real.actions(),
            rewards: real.rewards(),
            next_obs: real.next_observations(),
            obs_dim: self.spec.obs_dim,
            act_dim: self.spec.act_dim,
        };
        let t = self.round;
        let schedule = self.cfg.lambda.0;
        let stage2 = schedule.runs_stage2(t);
        // 1. M1: the ensembles as they were before this round's stage 1.
        let m1_forward = stage2.then(|| self.forward.clone());
        let m1_backward = if stage2 { self.backward.clone() } else { None };
        // 2. Stage 1 (maximum likelihood) for both directions.
        let fwd_report = self.forward.train(&data).map_err(model_error)?;
        let bwd_report = match self.backward.as_mut() {
            Some(b) => Some(b.train(&data).map_err(model_error)?),
            None => None,
        };
        // 3. Stage 2 from the second round on.
        let lambda = schedule.lambda(t);
        let stage2_cfg = Stage2Config {
            max_steps: self.cfg.stage2_steps,
            lr: self.cfg.stage2_lr,
            batch: self.cfg.stage2_batch,
            bias: self.cfg.bias,
            ..Stage2Config::default()
        };
        let shift_rows = 2 * stage2_cfg.holdout_rows + 10 * stage2_cfg.batch;
        let mut fwd_stage2 = None;
        let mut bwd_stage2 = None;
        if let (true, Some(lambda), Some(m1)) = (stage2, lambda, m1_forward.as_ref()) {
            let shift = self.shift_inputs(replay, Direction::Forward, shift_rows)?;
            // A child stream, so stage 2's draws never shift the other phases'.
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(self.model_rng.next_u64());
            fwd_stage2 = Some(
                stage2_update(
                    &mut self.forward,
                    m1,
                    lambda,
                    &data,
                    &shift,
                    &stage2_cfg,
                    &mut rng,
                )
                .map_err(stage2_error)?,
            );
            if let Some(m1b) = m1_backward.as_ref() {
                let shift = self.shift_inputs(replay, Direction::Backward, shift_rows)?;
                let b = self
                    .backward
                    .as_mut()
                    .expect("backward M1 implies a backward model");
                bwd_stage2 = Some(
                    stage2_update(b, m1b, lambda, &data, &shift, &stage2_cfg, &mut rng)
                        .map_err(stage2_error)?,
                );
            }
        }
        let t1 = Instant::now();
        self.timing.model += (t1 - t0).as_secs_f64();

        // 4. Rollouts into D_model.
        // ⚠ MBPO's epoch index starts after the random warm-up (`n_initial_exploration_steps`
        // are collected before epoch 0 in mbpo/algorithms/mbpo.py), so the horizon schedule
        // counts epochs from the end of `init_steps`, not from step 0.
        let epoch = step.saturating_sub(self.init_steps) / self.cfg.epoch_length;
        let h = self
            .horizon
            .horizon(u32::try_from(epoch).unwrap_or(u32::MAX));
        let epsilon = if self.cfg.rollout == RolloutKind::AdaptiveError {
            self.calibrate_epsilon(replay.real(), h)?
        } else {
            0.0
        };
        // Each model's open-loop error growth over H steps on segments anchored at its stage-1
        // holdout rows (deterministic: no random draws), which adaptive-split splits by.
        let rows = RealRows {
            data,
            terminated: replay.real().terminated(),
        };
        let growth_of = |m: &DynamicsModel| measure_growth(m, &rows, m.holdout_rows(), h as usize);
        let fwd_growth = growth_of(&self.forward).map_err(model_error)?;
        let bwd_growth = match self.backward.as_ref() {
            Some(b) => Some(growth_of(b).map_err(model_error)?),
            None => None,
        };
        let growth = [fwd_growth.rate, bwd_growth.as_ref().map_or(1.0, |g| g.rate)];
        let epoch32 = u32::try_from(epoch).unwrap_or(u32::MAX);
        let hb = self.backward_horizon.horizon(epoch32);
        let mode = self.cfg.mode(h, hb, epsilon, growth);
        let n = self.cfg.rollout_batch;
        // NOTE: the pool is as large as this horizon needs (MBPO's reallocation): older
        // imagined transitions beyond it are no longer drawn. The adaptive modes keep a
        // varying number per start state, so their window is set after the rollouts from the
        // transitions the last rounds actually kept.
        let mut window = self.cfg.pool_window(h, hb)?;
        if !self.cfg.rollout.is_adaptive() {
            replay.model_mut().set_window(window);
        }
        // NOTE: BMPO draws one value-weighted start set and runs both directions from it.
        let mut starts = self.uniform_starts(replay.real(), n);
        if self.cfg.rollout == RolloutKind::Bidirectional {
            let beta = self.beta.beta(epoch32);
            starts = self.value_weighted_starts(&starts, beta)?;
        }
        let start_backward: &[f32] = match self.cfg.rollout {
            RolloutKind::Forward => &[],
            _ => &starts,
        };
        let mut counts = [0usize; 2];
        let model_pool = replay.model_mut();
        let mut push_error = None;
        let mut sink = |tr: &ModelTransition<'_>| {
            counts[tr.direction as usize] += 1;
            if let Err(e) = model_pool.push(Transition {
                obs: tr.state,
                action: tr.action,
                reward: tr.reward,
                next_obs: tr.next_state,
                terminated: tr.done,
            }) {
                push_error.get_or_insert(e);
            }
        };
        let stats = self
            .run_rollouts(mode, &starts, start_backward, None, &mut sink)
            .map_err(|e| match e {
                dembpo_core::rollout::RolloutError::Model(
                    crate::model::rollout::RolloutModelError::NonFinite {
                        direction,
                        what,
                        index,
                    },
                ) => TrainError::non_finite(format!(
                    "a rollout prediction of the {} dynamics model ({what} element {index})",
                    format!("{direction:?}").to_lowercase()
                )),
                e => TrainError::Model(format!("rollout: {e}")),
            })?;
        if let Some(e) = push_error {
            return Err(e.into());
        }
        if self.cfg.rollout.is_adaptive() {
            window = self
                .kept_window
                .push((counts[0] + counts[1]) as u64, &self.cfg);
            replay.model_mut().set_window(window);
        }
        // Interleaved per round in the pool; the FIFO bookkeeping only needs the counts.
        self.pool_dirs.push(counts[0], false, window);
        self.pool_dirs.push(counts[1], true, window);
        let paths = self.round_buffers.paths();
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
        let split = SplitSummary::of(paths);
        let clipped = self.scratch.take_clipped();
        let t2 = Instant::now();
        self.timing.rollout += (t2 - t1).as_secs_f64();

        // 5. model.csv
        let total = (counts[0] + counts[1]).max(1) as f64;
        let s2 = |r: &Option<Stage2Report>, f: fn(&Stage2Report) -> f64| r.as_ref().map(f);
        let rev_nll = if self.reverse_nll.1 > 0 {
            Some(self.reverse_nll.0 / self.reverse_nll.1 as f64)
        } else {
            None
        };
        self.reverse_nll = (0.0, 0);
        let bwd = |f: fn(&TrainReport) -> f64| bwd_report.as_ref().map(f);
        let row = [
            Cell::Int(u64::from(t)),
            Cell::Int(step),
            Cell::Int(epoch),
            Cell::Int(u64::from(h)),
            Cell::from(lambda.filter(|_| stage2)),
            Cell::Int(fwd_report.epochs as u64),
            Cell::Float(fwd_report.elite_mse()),
            Cell::Float(fwd_report.elite_nll()),
            Cell::from(bwd(|r| r.epochs as f64)),
            Cell::from(bwd(TrainReport::elite_mse)),
            Cell::from(bwd(TrainReport::elite_nll)),
            Cell::from(s2(&fwd_stage2, |r| r.steps as f64)),
            Cell::from(s2(&fwd_stage2, |r| r.bias_before)),
            Cell::from(s2(&fwd_stage2, |r| r.bias_after)),
            Cell::from(s2(&fwd_stage2, |r| r.shift_before)),
            Cell::from(s2(&fwd_stage2, |r| r.shift_after)),
            Cell::from(s2(&fwd_stage2, Stage2Report::elite_mse)),
            Cell::from(s2(&bwd_stage2, |r| r.bias_before)),
            Cell::from(s2(&bwd_stage2, |r| r.bias_after)),
            Cell::from(s2(&bwd_stage2, |r| r.shift_before)),
            Cell::from(s2(&bwd_stage2, |r| r.shift_after)),
            Cell::from(s2(&bwd_stage2, Stage2Report::elite_mse)),
            Cell::from(rev_nll),
            Cell::from(
                (self.cfg.rollout == RolloutKind::AdaptiveError).then_some(f64::from(epsilon)),
            ),
            Cell::Int(n as u64),
            Cell::Int(counts[0] as u64),
            Cell::Int(counts[1] as u64),
            Cell::Float(fwd_len),
            Cell::Float(bwd_len),
            // Accumulated error is measured only by the mode that needs it (adaptive-error);
            // the other modes leave it empty rather than write a zero they did not measure.
            Cell::from(mode.needs_error().then_some(fwd_err)),
            Cell::from(mode.needs_error().then_some(bwd_err)),
            Cell::Int(stats.terminal),
            Cell::Float(counts[1] as f64 / total),
            Cell::Int(replay.model().window_len() as u64),
            Cell::Float(self.pool_dirs.backward_fraction()),
            Cell::Int(clipped),
            Cell::Int((counts[0] + counts[1]) as u64),
            Cell::from(split.map(|s| s.mean[0])),
            Cell::from(split.map(|s| s.mean[1])),
            Cell::from(split.map(|s| s.only[0])),
            Cell::from(split.map(|s| s.only[1])),
            Cell::Float(f64::from(fwd_growth.rate)),
            Cell::Float(fwd_growth.per_step.first().copied().unwrap_or(f64::NAN)),
            Cell::Float(fwd_growth.per_step.last().copied().unwrap_or(f64::NAN)),
            Cell::from(bwd_growth.as_ref().map(|g| f64::from(g.rate))),
            Cell::from(
                bwd_growth
                    .as_ref()
                    .and_then(|g| g.per_step.first().copied()),
            ),
            Cell::from(bwd_growth.as_ref().and_then(|g| g.per_step.last().copied())),
            Cell::from(s2(&fwd_stage2, |r| r.holdout_mse_before)),
            fwd_stage2
                .as_ref()
                .map_or(Cell::Empty, |r| Cell::Int(r.guard.code())),
            Cell::from(s2(&bwd_stage2, |r| r.holdout_mse_before)),
            bwd_stage2
                .as_ref()
                .map_or(Cell::Empty, |r| Cell::Int(r.guard.code())),
        ];
        self.model_log.write_row(&row)?;
        let since = self
            .timing
            .last_round
            .map_or(0.0, |l| l.elapsed().as_secs_f64());
        let other = (since - self.timing.model - self.timing.rollout - self.timing.policy).max(0.0);
        self.timing_log.write_row(&[
            Cell::Int(u64::from(t)),
            Cell::Int(step),
            Cell::Float(self.timing.model),
            Cell::Float(self.timing.rollout),
            Cell::Float(self.timing.policy),
            Cell::Float(other),
        ])?;
        self.timing = Timing {
            last_round: Some(Instant::now()),
            ..Timing::default()
        };
        self.round += 1;
        Ok(())
    }
}

fn model_error(e: crate::model::dynamics::DynamicsError) -> TrainError {
    use crate::model::dynamics::DynamicsError;
    match e {
        DynamicsError::NotFinite { what, epoch } => TrainError::NonFinite {
            what: format!("{what} of the dynamics model (epoch {epoch})"),
            step: None,
            last_checkpoint: None,
        },
        e => TrainError::Model(format!("dynamics model: {e}")),
    }
}

fn stage2_error(e: crate::model::stage2::Stage2Error) -> TrainError {
    TrainError::Model(format!("stage 2: {e}"))
}

fn policy_error(e: String) -> TrainError {
    TrainError::Model(format!("rollout policy: {e}"))
}

/// SAC, both ensembles and the reverse policy, every generator, the round count and the pool's
/// direction bookkeeping (the pools themselves are the loop's; the logs' lengths the run
/// folder's). Wall-clock timing is not state.
impl Persist for ModelBasedLearner {
    fn save_state(&self, w: &mut StateWriter) {
        w.scope("sac", |w| self.sac.save_state(w));
        w.scope("forward", |w| self.forward.save_state(w));
        if let Some(b) = &self.backward {
            w.scope("backward", |w| b.save_state(w));
        }
        if let Some(r) = &self.reverse {
            w.scope("reverse_policy", |w| r.save_state(w));
        }
        w.rng("policy_rng", &self.policy_rng);
        w.rng("replay_rng", &self.replay_rng);
        w.rng("model_rng", &self.model_rng);
        w.rng("rollout_rng", &self.rollout_rng);
        w.u64("round", u64::from(self.round));
        let runs: Vec<u64> = self
            .pool_dirs
            .runs
            .iter()
            .flat_map(|&(n, b)| [n as u64, u64::from(b)])
            .collect();
        w.u64s("pool_runs", &runs);
        w.u64s(
            "kept_per_round",
            &self.kept_window.rounds.iter().copied().collect::<Vec<_>>(),
        );
        w.f64("reverse_nll_sum", self.reverse_nll.0);
        w.u64("reverse_nll_count", self.reverse_nll.1);
    }

    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), CheckpointError> {
        r.scope("sac", |r| self.sac.load_state(r))?;
        r.scope("forward", |r| self.forward.load_state(r))?;
        if let Some(b) = self.backward.as_mut() {
            r.scope("backward", |r| b.load_state(r))?;
        }
        if let Some(p) = self.reverse.as_mut() {
            r.scope("reverse_policy", |r| p.load_state(r))?;
        }
        self.policy_rng = r.rng("policy_rng")?;
        self.replay_rng = r.rng("replay_rng")?;
        self.model_rng = r.rng("model_rng")?;
        self.rollout_rng = r.rng("rollout_rng")?;
        self.round = u32::try_from(r.u64("round")?).map_err(|_| CheckpointError::Invalid {
            name: "round".into(),
            reason: "out of range".into(),
        })?;
        let runs = r.u64s("pool_runs")?;
        let mut dirs = PoolDirections::default();
        for pair in runs.chunks_exact(2) {
            let n = pair[0] as usize;
            dirs.runs.push_back((n, pair[1] != 0));
            dirs.total += n;
            if pair[1] != 0 {
                dirs.backward += n;
            }
        }
        self.pool_dirs = dirs;
        self.kept_window.rounds = r.u64s("kept_per_round")?.into_iter().collect();
        self.reverse_nll = (r.f64("reverse_nll_sum")?, r.u64("reverse_nll_count")?);
        Ok(())
    }
}

impl Learner for ModelBasedLearner {
    fn inject_loss_fault(&mut self) {
        self.sac.inject_loss_fault();
    }

    fn first_non_finite_parameter(&self) -> Option<String> {
        self.sac.first_non_finite_parameter().or_else(|| {
            [Some(&self.forward), self.backward.as_ref()]
                .into_iter()
                .flatten()
                .find_map(|m| {
                    m.ensemble().params().first_non_finite().map(|(t, i)| {
                        format!(
                            "{:?} dynamics model parameter {t}[{i}]",
                            m.config().direction
                        )
                    })
                })
        })
    }

    fn export(&self, spec: &EnvSpec) -> Result<Vec<crate::export::NetworkFile>, TrainError> {
        use crate::export::{actor_file, ensemble_file, reverse_file};
        let mut nets = vec![
            actor_file(&self.sac, spec)?,
            ensemble_file("forward_model", &self.forward)?,
        ];
        if let Some(b) = &self.backward {
            nets.push(ensemble_file("backward_model", b)?);
        }
        if let Some(r) = &self.reverse {
            nets.push(reverse_file(r, spec.obs_dim)?);
        }
        Ok(nets)
    }

    fn metric_names(&self) -> Vec<&'static str> {
        let mut names = UpdateStats::METRIC_NAMES.to_vec();
        if self.reverse.is_some() {
            names.push(REVERSE_NLL);
        }
        names
    }

    fn model_pool_capacity(&self) -> usize {
        self.pool_capacity
    }

    fn explore_into(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), TrainError> {
        Ok(self
            .sac
            .act_into(obs, ActMode::Stochastic, &mut self.policy_rng, action)?)
    }

    fn exploit_into(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), TrainError> {
        Ok(self
            .sac
            .act_into(obs, ActMode::Deterministic, &mut self.policy_rng, action)?)
    }

    fn after_step(
        &mut self,
        step: u64,
        replay: &mut ReplayBuffer,
        metrics: &mut Metrics,
    ) -> Result<(), TrainError> {
        if self.timing.last_round.is_none() {
            self.timing.last_round = Some(Instant::now());
        }
        // 1. The reverse policy learns which action led into each recent real state.
        if let Some(reverse) = self.reverse.as_mut() {
            let real = replay.real();
            let nll = reverse.train_step(real.len(), &mut self.model_rng, |i, s_next, a| {
                let t = real.get(i);
                s_next.copy_from_slice(t.next_obs);
                a.copy_from_slice(t.action);
            })?;
            if !nll.is_finite() {
                return Err(TrainError::non_finite("the reverse-policy loss"));
            }
            metrics.add(REVERSE_NLL, nll);
            self.reverse_nll.0 += nll;
            self.reverse_nll.1 += 1;
        }
        // NOTE: nothing is learned before the random steps are in the buffer (as SAC).
        let init = self.init_steps.max(1);
        if step < init {
            return Ok(());
        }
        // 2. A model round every model_train_freq steps, the first right after the random steps.
        if (step - init).is_multiple_of(self.cfg.model_train_freq) {
            self.model_round(step, replay)?;
        }
        // 3. G policy updates on mixed batches.
        let t0 = Instant::now();
        let rows = self.sac.config().batch_size;
        for _ in 0..self.cfg.updates_per_step {
            replay.sample_mixed_into(
                &mut self.replay_rng,
                rows,
                self.cfg.real_ratio,
                &mut self.batch,
            )?;
            let stats = self
                .sac
                .update_with_batch(&self.batch, &mut self.policy_rng)?;
            if let Some(what) = stats.first_non_finite() {
                return Err(TrainError::non_finite(what));
            }
            metrics.add_all(&stats.metrics());
        }
        self.timing.policy += t0.elapsed().as_secs_f64();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda_strings() {
        for s in ["decay", "inverted", "none", "constant:0.5", "constant:1"] {
            assert_eq!(String::from(Lambda::parse(s).unwrap()), s);
        }
        assert_eq!(
            Lambda::parse("constant:0.5").unwrap().0,
            LambdaSchedule::EQUAL
        );
        let e = Lambda::parse("constant:2").unwrap_err().to_string();
        assert_eq!(
            e,
            "unknown λ schedule 'constant:2'; valid: decay, constant:C (0 ≤ C ≤ 1), inverted, none"
        );
        assert!(Lambda::parse("linear").is_err());
    }

    #[test]
    fn pool_capacity_follows_design() {
        // Hopper: 1 × 1000/250 × 100 000 × 15 = 6 M transitions.
        let cfg = ModelBasedConfig {
            rollout: RolloutKind::Forward,
            ..ModelBasedConfig::default()
        };
        assert_eq!(cfg.pool_capacity().unwrap(), 6_000_000);
        // at horizon 1 (Hopper's first 20 epochs) MBPO's pool holds 4 rounds of 100 000
        assert_eq!(cfg.pool_window(1, 1).unwrap(), 400_000);
        assert_eq!(cfg.pool_window(15, 15).unwrap(), 6_000_000);
        let bi = ModelBasedConfig {
            rollout: RolloutKind::Bidirectional,
            backward_horizon: Some([0, 1, 5, 5]),
            ..cfg.clone()
        };
        assert_eq!(bi.pool_capacity().unwrap(), 4 * 100_000 * 20);
    }

    #[test]
    fn bmpo_start_weights_follow_its_capped_beta() {
        // V = [0, 1, 3]: β = 0.5 is under the cap 10 / 3 → weights e^{0.5·(V − 3)}.
        let w = start_weights(&[0.0, 1.0, 3.0], 0.5);
        let want = [(-1.5f64).exp(), (-1.0f64).exp(), 1.0];
        for (a, b) in w.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{w:?}");
        }
        // V spanning 1000: the cap 10 / 1000 binds → the best state weighs e^{10} the worst.
        let w = start_weights(&[0.0, 500.0, 1000.0], 1.0);
        assert!((w[0] - (-10.0f64).exp()).abs() < 1e-15 && (w[1] - (-5.0f64).exp()).abs() < 1e-12);
        // BMPO's Hopper β (0.004) on the same values spans e^{4}: the cap does not bind.
        let w = start_weights(&[0.0, 500.0, 1000.0], 0.004);
        assert!((w[0] - (-4.0f64).exp()).abs() < 1e-12, "{w:?}");
        assert_eq!(start_weights(&[2.0, 2.0], 0.004), vec![1.0, 1.0]);
    }

    #[test]
    fn the_adaptive_window_is_what_the_retained_rounds_kept() {
        // Hopper: 1 retained epoch of 1000 steps, a round every 250 steps → 4 rounds.
        let cfg = ModelBasedConfig::default();
        let mut w = KeptWindow::default();
        assert_eq!(w.push(490_000, &cfg), 490_000);
        assert_eq!(w.push(500_000, &cfg), 990_000);
        assert_eq!(w.push(480_000, &cfg), 1_470_000);
        assert_eq!(w.push(495_000, &cfg), 1_965_000);
        // The fifth round pushes the first out.
        assert_eq!(w.push(100_000, &cfg), 1_575_000);
        // MBPO's fixed window at H = 5 would hold 4 × 100 000 × 5 = 2 000 000 whatever was kept.
        assert_eq!(cfg.pool_window(5, 5).unwrap(), 2_000_000);
        let longer = ModelBasedConfig {
            retain_epochs: 2,
            ..cfg
        };
        let mut w = KeptWindow::default();
        for _ in 0..8 {
            w.push(10, &longer);
        }
        assert_eq!(w.push(10, &longer), 80);
    }

    #[test]
    fn pool_directions_evict_oldest_first() {
        let mut p = PoolDirections::default();
        p.push(6, false, 10);
        p.push(4, true, 10);
        assert_eq!(p.backward_fraction(), 0.4);
        p.push(5, true, 10); // evicts 5 forward
        assert_eq!((p.total, p.backward), (10, 9));
        p.push(10, false, 10);
        assert_eq!(p.backward_fraction(), 0.0);
    }

    #[test]
    fn variants_follow_design() {
        assert_eq!(variant_defaults("mbpo").unwrap().0, RolloutKind::Forward);
        assert_eq!(variant_defaults("bmpo").unwrap().1, LambdaSchedule::None);
        assert_eq!(
            variant_defaults("usbpo").unwrap(),
            (
                RolloutKind::Forward,
                LambdaSchedule::EQUAL,
                BiasEstimate::Disagreement
            )
        );
        assert_eq!(
            variant_defaults("dembpo-forward-only").unwrap().1,
            LambdaSchedule::DECAY
        );
        assert!(variant_defaults("sac").is_none());
    }

    #[test]
    fn bad_settings_are_errors() {
        let bad = |c: ModelBasedConfig| c.validate().unwrap_err().to_string();
        assert_eq!(
            bad(ModelBasedConfig {
                real_ratio: 1.5,
                ..Default::default()
            }),
            "model_based.real_ratio = 1.5 must lie in [0, 1]"
        );
        assert_eq!(
            bad(ModelBasedConfig {
                elites: 8,
                ..Default::default()
            }),
            "model_based.elites = 8 must lie in 1..=7 (members)"
        );
        assert!(
            bad(ModelBasedConfig {
                horizon: [20, 150, 0, 15],
                ..Default::default()
            })
            .contains("horizon")
        );
        assert!(
            bad(ModelBasedConfig {
                horizon: [150, 20, 1, 15],
                ..Default::default()
            })
            .contains("horizon")
        );
        assert_eq!(
            bad(ModelBasedConfig {
                model_train_freq: 0,
                ..Default::default()
            }),
            "model_based.model_train_freq must be at least 1"
        );
    }
}
