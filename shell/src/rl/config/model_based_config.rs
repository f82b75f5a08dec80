//! Settings of the model-based loop (`[model_based]` in TOML): the rollout mode, the λ schedule
//! as written in configurations, and everything a model round needs.

use dembpo_core::rollout::RolloutMode;
use dembpo_core::schedule::{BetaSchedule, HorizonSchedule, LambdaSchedule};
use serde::{Deserialize, Serialize};

use super::error::{ConfigError, check_learning_rate, check_widths};
use crate::env::EnvSpec;
use crate::model::stage2::BiasEstimate;
use crate::rl::replay::{Pool, TransitionDims};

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
    /// BMPO's model predictive control of the real-environment actions (docs/rollout.md, "MPC"):
    /// the steps each candidate sequence runs through the forward model; 0 = off (the policy
    /// acts, every variant's default). BMPO's `planning_horizon` (TJU-DRL-LAB/AI-Optimizer
    /// `mbrl/BMPO/config/`): hopper.py 6, walker2d.py 1, ant.py 0 (configs/bmpo/).
    pub planning_horizon: u32,
    /// Candidate sequences per env step when MPC is on. Our choice: BMPO's released code never
    /// runs its MPC and the paper's count was not found (docs/references.md §3.2).
    pub mpc_candidates: usize,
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
            planning_horizon: 0,
            mpc_candidates: MpcConfig::DEFAULT_CANDIDATES,
        }
    }
}

/// MPC as the learner runs it (validated from [`ModelBasedConfig`]'s two fields).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MpcConfig {
    /// Model steps per candidate, ≥ 1.
    pub horizon: usize,
    /// Candidate sequences per env step, ≥ 1.
    pub candidates: usize,
}

impl MpcConfig {
    pub const DEFAULT_CANDIDATES: usize = 100;
    /// Bounds on the two settings: beyond them a step would cost seconds (docs/rollout.md).
    pub const MAX_HORIZON: u32 = 100;
    pub const MAX_CANDIDATES: usize = 100_000;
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

    /// Rounds of rollouts `D_model` retains: `retain_epochs × epoch_length / model_train_freq`,
    /// rounded up.
    pub fn retained_rounds(&self) -> u64 {
        (self.retain_epochs * self.epoch_length).div_ceil(self.model_train_freq.max(1))
    }

    /// The model pool's size at horizon `h` (docs/design.md §1.1: `retain_epochs × epoch_length /
    /// model_train_freq × rollout_batch × h` transitions, per start state the most the rollout
    /// mode keeps): MBPO resizes its pool to this whenever the horizon changes, keeping the
    /// newest samples. The memory is allocated once at the longest horizon
    /// ([`Self::pool_capacity`]) and sampling is limited to this window ([`Pool::set_window`]).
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

    /// The MPC settings, `None` when `planning_horizon` is 0 (off).
    pub fn mpc(&self) -> Result<Option<MpcConfig>, ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        if self.planning_horizon > MpcConfig::MAX_HORIZON {
            return bad(format!(
                "model_based.planning_horizon = {} must lie in 0..={} (0 turns MPC off)",
                self.planning_horizon,
                MpcConfig::MAX_HORIZON
            ));
        }
        if self.planning_horizon == 0 {
            return Ok(None);
        }
        if !(1..=MpcConfig::MAX_CANDIDATES).contains(&self.mpc_candidates) {
            return bad(format!(
                "model_based.mpc_candidates = {} must lie in 1..={} when model_based.planning_horizon > 0",
                self.mpc_candidates,
                MpcConfig::MAX_CANDIDATES
            ));
        }
        Ok(Some(MpcConfig {
            horizon: self.planning_horizon as usize,
            candidates: self.mpc_candidates,
        }))
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        self.mpc()?;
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
        if self.updates_per_step == 0 {
            return bad("model_based.updates_per_step must be at least 1".into());
        }
        if self.retain_epochs == 0 {
            return bad("model_based.retain_epochs must be at least 1".into());
        }
        if self.max_model_epochs == Some(0) {
            return bad(
                "model_based.max_model_epochs must be at least 1 (or unset: no cap)".into(),
            );
        }
        check_widths("model_based.model_hidden", &self.model_hidden, "[200, 200]")?;
        check_widths(
            "model_based.reverse_hidden",
            &self.reverse_hidden,
            "[200, 200]",
        )?;
        if self.stage2_batch == 0 {
            return bad("model_based.stage2_batch must be at least 1".into());
        }
        check_learning_rate("model_based.stage2_lr", self.stage2_lr)?;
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
    fn bad_settings_are_errors() {
        let d = ModelBasedConfig::default;
        // (configuration, the whole message, or `None`: it names "horizon").
        let cases: [(ModelBasedConfig, Option<&str>); 15] = [
            (
                ModelBasedConfig {
                    real_ratio: 1.5,
                    ..d()
                },
                Some("model_based.real_ratio = 1.5 must lie in [0, 1]"),
            ),
            (
                ModelBasedConfig { elites: 8, ..d() },
                Some("model_based.elites = 8 must lie in 1..=7 (members)"),
            ),
            (
                ModelBasedConfig {
                    horizon: [20, 150, 0, 15],
                    ..d()
                },
                None,
            ),
            (
                ModelBasedConfig {
                    horizon: [150, 20, 1, 15],
                    ..d()
                },
                None,
            ),
            (
                ModelBasedConfig {
                    model_train_freq: 0,
                    ..d()
                },
                Some("model_based.model_train_freq must be at least 1"),
            ),
            (
                ModelBasedConfig {
                    planning_horizon: 101,
                    ..d()
                },
                Some("model_based.planning_horizon = 101 must lie in 0..=100 (0 turns MPC off)"),
            ),
            (
                ModelBasedConfig {
                    planning_horizon: 1,
                    mpc_candidates: 100_001,
                    ..d()
                },
                Some(
                    "model_based.mpc_candidates = 100001 must lie in 1..=100000 when \
                     model_based.planning_horizon > 0",
                ),
            ),
            (
                ModelBasedConfig {
                    updates_per_step: 0,
                    ..d()
                },
                Some("model_based.updates_per_step must be at least 1"),
            ),
            (
                ModelBasedConfig {
                    retain_epochs: 0,
                    ..d()
                },
                Some("model_based.retain_epochs must be at least 1"),
            ),
            (
                ModelBasedConfig {
                    max_model_epochs: Some(0),
                    ..d()
                },
                Some("model_based.max_model_epochs must be at least 1 (or unset: no cap)"),
            ),
            (
                ModelBasedConfig {
                    model_hidden: vec![200, 0],
                    ..d()
                },
                Some("model_based.model_hidden must list positive widths, e.g. [200, 200]"),
            ),
            (
                ModelBasedConfig {
                    reverse_hidden: vec![],
                    ..d()
                },
                Some("model_based.reverse_hidden must list positive widths, e.g. [200, 200]"),
            ),
            // stage 2 with no rows per step never ends (it hung before this check)
            (
                ModelBasedConfig {
                    stage2_batch: 0,
                    ..d()
                },
                Some("model_based.stage2_batch must be at least 1"),
            ),
            (
                ModelBasedConfig {
                    stage2_lr: -1e-4,
                    ..d()
                },
                Some("model_based.stage2_lr = -0.0001 must be a positive learning rate"),
            ),
            (
                ModelBasedConfig {
                    stage2_lr: f64::NAN,
                    ..d()
                },
                Some("model_based.stage2_lr = NaN must be a positive learning rate"),
            ),
        ];
        for (config, want) in cases {
            let got = config.validate().unwrap_err().to_string();
            match want {
                Some(want) => assert_eq!(got, want),
                None => assert!(got.contains("horizon"), "{got}"),
            }
        }
    }

    #[test]
    fn mpc_is_off_at_horizon_0_and_typed_otherwise() {
        let off = ModelBasedConfig {
            mpc_candidates: 0,
            ..Default::default()
        };
        assert_eq!(off.mpc().unwrap(), None);
        let on = ModelBasedConfig {
            planning_horizon: 1,
            ..Default::default()
        };
        assert_eq!(
            on.mpc().unwrap(),
            Some(MpcConfig {
                horizon: 1,
                candidates: 100
            })
        );
    }
}
