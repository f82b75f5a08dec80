//! The configuration of a training run, resolved in layers: built-in defaults, then a TOML file
//! (`--config FILE`), then `key=value` overrides (`--set train.init_steps=1000`; dotted keys
//! name tables). Every struct denies unknown fields, so a misspelt key is an error rather than a
//! silently ignored setting. The resolved configuration is what a run folder's `config.toml`
//! holds, and feeding that file back with `--config` reproduces the run.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::model_based::{Lambda, ModelBasedConfig, variant_defaults};
use super::sac::SacConfig;
use crate::env::EnvOptions;

/// The algorithm a run trains: the baselines and DEMBPO's variants (docs/design.md §1.6), all one code
/// path ([`super::model_based`]) apart from the model-free two.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Uniform random actions: the floor every learning curve starts from.
    Random,
    /// Soft Actor-Critic, model-free (Haarnoja et al. 2018).
    Sac,
    /// MBPO: forward rollouts, no stage 2 (Janner et al. 2019).
    Mbpo,
    /// BMPO: forward and backward rollouts, no stage 2 (Lai et al. 2020).
    Bmpo,
    /// USB-PO-like: forward rollouts, stage 2 with λ = 0.5 and the disagreement bias.
    Usbpo,
    /// DEMBPO: stage 2 with the decaying λ and adaptive bidirectional rollouts.
    Dembpo,
    /// Ablation: adaptive rollouts without stage 2.
    DembpoNoConstraint,
    /// Ablation: stage 2 with forward rollouts only.
    DembpoForwardOnly,
}

impl Algo {
    pub const ALL: [Algo; 8] = [
        Algo::Random,
        Algo::Sac,
        Algo::Mbpo,
        Algo::Bmpo,
        Algo::Usbpo,
        Algo::Dembpo,
        Algo::DembpoNoConstraint,
        Algo::DembpoForwardOnly,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Algo::Random => "random",
            Algo::Sac => "sac",
            Algo::Mbpo => "mbpo",
            Algo::Bmpo => "bmpo",
            Algo::Usbpo => "usbpo",
            Algo::Dembpo => "dembpo",
            Algo::DembpoNoConstraint => "dembpo-no-constraint",
            Algo::DembpoForwardOnly => "dembpo-forward-only",
        }
    }

    /// Whether the algorithm learns dynamics models (everything but random and SAC).
    pub fn is_model_based(self) -> bool {
        !matches!(self, Algo::Random | Algo::Sac)
    }

    /// Every name, comma-separated (for error messages).
    pub fn names() -> String {
        Self::ALL.map(Algo::name).join(", ")
    }
}

/// Which observation an environment gives (docs/design.md §1.1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Observation {
    /// Gymnasium's default v5 observation.
    #[default]
    Full,
    /// MBPO's truncated Ant (27) and Humanoid (45) observations; the default elsewhere.
    MbpoTruncated,
}

impl Observation {
    pub fn env_options(self, env: &str) -> EnvOptions {
        match self {
            Observation::Full => EnvOptions::default(),
            Observation::MbpoTruncated => EnvOptions::mbpo_truncated(env),
        }
    }
}

impl std::str::FromStr for Algo {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| ConfigError::UnknownAlgo(s.to_string()))
    }
}

/// Settings of the interaction loop, shared by every algorithm (`[train]` in TOML).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// Env steps taken with uniform random actions before the policy acts and updates start.
    /// 100: stable-baselines3's SAC default (`learning_starts = 100`, docs/references.md §6);
    /// CleanRL uses 5 000, SB3's MuJoCo zoo presets 10 000, and every model-based preset sets
    /// MBPO's value (5 000; the pendulums 500).
    pub init_steps: u64,
    /// Gradient updates per env step (SAC paper, Table 1: 1; MBPO's `G` is 10–40).
    pub updates_per_step: usize,
    /// Env steps between evaluations of the deterministic policy (and one at the last step):
    /// 1 000, one per MBPO epoch on the locomotion tasks.
    pub eval_interval: u64,
    /// Episodes per evaluation (SB3 `evaluate_policy`'s default `n_eval_episodes = 10`).
    pub eval_episodes: usize,
    /// Capacity of the real replay pool `D_env` (SAC paper, Table 1: 10⁶; SB3 `buffer_size`).
    /// The pool is allocated at `min(buffer_size, steps)`: it never holds more than that.
    pub buffer_size: usize,
    /// Stop early once an evaluation's mean return reaches this (none by default): for tests
    /// and sweeps that only ask "how many steps to solve it".
    pub stop_at_return: Option<f64>,
    /// Env steps between checkpoints (`checkpoints/` in the run folder, the newest two kept;
    /// `dembpo train --resume DIR` continues from the newest). A checkpoint is also written at
    /// the end and on SIGINT/SIGTERM; 0 writes only those.
    pub checkpoint_interval: u64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            init_steps: 100,
            updates_per_step: 1,
            eval_interval: 1_000,
            eval_episodes: 10,
            buffer_size: 1_000_000,
            stop_at_return: None,
            checkpoint_interval: 10_000,
        }
    }
}

/// Default GEMM threads: the project's machine has 2 cores (docs/design.md §3).
pub const DEFAULT_THREADS: usize = crate::nn::backend::DEFAULT_THREADS;

fn default_threads() -> usize {
    DEFAULT_THREADS
}

/// Everything a run needs, as written into its folder's `config.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub algo: Algo,
    /// Gymnasium id, e.g. `Hopper-v5`.
    pub env: String,
    /// Env steps of training.
    pub steps: u64,
    /// Seeds every random stream of the run (environment resets, networks, noise, batches).
    pub seed: u64,
    /// GEMM threads (results are bit-identical whatever the count).
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// The dembpo version that wrote the file (informational; overwritten on resolution).
    #[serde(default)]
    pub dembpo_version: String,
    #[serde(default)]
    pub train: LoopConfig,
    #[serde(default)]
    pub sac: SacConfig,
    /// Which observation the environment gives.
    #[serde(default)]
    pub observation: Observation,
    /// The model-based loop (ignored by random and SAC).
    #[serde(default)]
    pub model_based: ModelBasedConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            algo: Algo::Sac,
            env: "InvertedPendulum-v5".to_string(),
            steps: 100_000,
            seed: 0,
            threads: DEFAULT_THREADS,
            dembpo_version: env!("CARGO_PKG_VERSION").to_string(),
            train: LoopConfig::default(),
            sac: SacConfig::default(),
            observation: Observation::Full,
            model_based: ModelBasedConfig::default(),
        }
    }
}

/// What can be wrong with a configuration.
#[derive(Debug, Error, PartialEq)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("cannot read config file {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("{0}")]
    Parse(String),
    #[error("--set {0}: expected key=value, e.g. train.init_steps=1000")]
    SetSyntax(String),
    #[error("--set {key}: '{part}' is a value, not a table")]
    SetPath { key: String, part: String },
    #[error("{}", unknown_algo_message(.0))]
    UnknownAlgo(String),
    #[error("{0}")]
    Invalid(String),
}

fn unknown_algo_message(name: &str) -> String {
    let suggestion = crate::util::suggest(name, &Algo::ALL.map(Algo::name))
        .map(|s| format!(" (did you mean '{s}'?)"))
        .unwrap_or_default();
    format!(
        "unknown algorithm '{name}'{suggestion}; valid: {}",
        Algo::names()
    )
}

/// Builds a configuration from the defaults, an optional TOML document and `key=value`
/// overrides, in that order, and checks it.
pub fn resolve(file: Option<&str>, sets: &[String]) -> Result<TrainConfig, ConfigError> {
    let mut table = toml::Table::try_from(TrainConfig::default())
        .map_err(|e| ConfigError::Parse(e.to_string()))?;
    let doc: Option<toml::Table> = match file {
        Some(text) => Some(
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Parse(e.message().to_string()))?,
        ),
        None => None,
    };
    // The model-based variants sit on top of their environment's preset and their variant's
    // rollout / λ / bias, both under the file and the overrides: find algo and env first.
    let mut probe = table.clone();
    if let Some(d) = &doc {
        merge(&mut probe, d.clone());
    }
    for set in sets {
        apply_set(&mut probe, set)?;
    }
    let algo = match probe.get("algo") {
        Some(toml::Value::String(a)) => Some(a.parse::<Algo>()?),
        _ => None,
    };
    let env = match probe.get("env") {
        Some(toml::Value::String(env)) => Some(env.clone()),
        _ => None,
    };
    // ⚠ SAC's own per-environment presets load the same way (`configs/sac/<env>.toml`).
    if algo == Some(Algo::Sac)
        && let Some(env) = &env
        && let Some(preset) = sac_preset(env)
    {
        merge(&mut table, parse_preset(env, preset)?);
    }
    if let Some(algo) = algo.filter(|a| a.is_model_based()) {
        if let Some(env) = &env
            && let Some(preset) = model_based_preset(env)
        {
            merge(&mut table, parse_preset(env, preset)?);
        }
        // ⚠ BMPO's own schedules (backward horizon, β) for the environments it publishes.
        if algo == Algo::Bmpo
            && let Some(env) = &env
            && let Some(preset) = bmpo_preset(env)
        {
            merge(&mut table, parse_preset(env, preset)?);
        }
        if let Some((rollout, lambda, bias)) = variant_defaults(algo.name()) {
            let variant = toml::Table::try_from(VariantTable {
                model_based: VariantSettings {
                    rollout,
                    lambda: Lambda(lambda),
                    bias,
                },
            })
            .map_err(|e| ConfigError::Parse(e.to_string()))?;
            merge(&mut table, variant);
        }
    }
    if let Some(d) = doc {
        merge(&mut table, d);
    }
    for set in sets {
        apply_set(&mut table, set)?;
    }
    let mut config: TrainConfig =
        toml::Value::Table(table.clone())
            .try_into()
            .map_err(|e: toml::de::Error| {
                ConfigError::Parse(
                    explain_unknown_field(e.message(), &table)
                        .unwrap_or_else(|| e.message().to_string()),
                )
            })?;
    config.dembpo_version = env!("CARGO_PKG_VERSION").to_string();
    config.validate()?;
    Ok(config)
}

/// serde's "unknown field `x`, expected one of `a`, `b`" as the dotted key the user wrote, the
/// nearest valid key and the valid keys of that table.
fn explain_unknown_field(message: &str, table: &toml::Table) -> Option<String> {
    let rest = message.strip_prefix("unknown field `")?;
    let (name, rest) = rest.split_once('`')?;
    let expected: Vec<&str> = rest.split('`').skip(1).step_by(2).collect();
    fn path_of(table: &toml::Table, name: &str, prefix: &mut Vec<String>) -> bool {
        if table.contains_key(name) {
            return true;
        }
        for (k, v) in table {
            if let toml::Value::Table(t) = v {
                prefix.push(k.clone());
                if path_of(t, name, prefix) {
                    return true;
                }
                prefix.pop();
            }
        }
        false
    }
    let mut parents = Vec::new();
    path_of(table, name, &mut parents);
    let dotted = |key: &str| {
        let mut p = parents.clone();
        p.push(key.to_string());
        p.join(".")
    };
    let suggestion = crate::util::suggest(name, &expected)
        .map(|s| format!(" (did you mean '{}'?)", dotted(s)))
        .unwrap_or_default();
    let scope = if parents.is_empty() {
        "at the top level".to_string()
    } else {
        format!("in [{}]", parents.join("."))
    };
    Some(format!(
        "unknown setting '{}'{suggestion}; valid {scope}: {}",
        dotted(name),
        expected.join(", ")
    ))
}

#[derive(Serialize)]
struct VariantTable {
    model_based: VariantSettings,
}

#[derive(Serialize)]
struct VariantSettings {
    rollout: super::model_based::RolloutKind,
    lambda: Lambda,
    bias: crate::model::stage2::BiasEstimate,
}

fn parse_preset(env: &str, preset: &str) -> Result<toml::Table, ConfigError> {
    preset.parse().map_err(|e: toml::de::Error| {
        ConfigError::Parse(format!("preset for {env}: {}", e.message()))
    })
}

/// SAC's preset for `env` (`configs/sac/<env>.toml`, values and sources in its comments), loaded
/// for `algo = "sac"` under the file and the overrides; environments without one run SAC's
/// defaults.
pub fn sac_preset(env: &str) -> Option<&'static str> {
    Some(match env {
        "InvertedPendulum-v5" => include_str!("../../../configs/sac/InvertedPendulum-v5.toml"),
        _ => return None,
    })
}

/// BMPO's settings for `env` (`configs/bmpo/<env>.toml`, from BMPO's `config/*.py`), loaded for
/// `algo = "bmpo"` on top of the model-based preset.
pub fn bmpo_preset(env: &str) -> Option<&'static str> {
    Some(match env {
        "Hopper-v5" => include_str!("../../../configs/bmpo/Hopper-v5.toml"),
        "Walker2d-v5" => include_str!("../../../configs/bmpo/Walker2d-v5.toml"),
        "Ant-v5" => include_str!("../../../configs/bmpo/Ant-v5.toml"),
        _ => return None,
    })
}

/// The model-based preset of `env` (`configs/model_based/<env>.toml`, values and sources in its
/// comments).
pub fn model_based_preset(env: &str) -> Option<&'static str> {
    Some(match env {
        "Hopper-v5" => include_str!("../../../configs/model_based/Hopper-v5.toml"),
        "Walker2d-v5" => include_str!("../../../configs/model_based/Walker2d-v5.toml"),
        "HalfCheetah-v5" => include_str!("../../../configs/model_based/HalfCheetah-v5.toml"),
        "Ant-v5" => include_str!("../../../configs/model_based/Ant-v5.toml"),
        "Humanoid-v5" => include_str!("../../../configs/model_based/Humanoid-v5.toml"),
        "InvertedPendulum-v5" => {
            include_str!("../../../configs/model_based/InvertedPendulum-v5.toml")
        }
        "InvertedDoublePendulum-v5" => {
            include_str!("../../../configs/model_based/InvertedDoublePendulum-v5.toml")
        }
        _ => return None,
    })
}

/// Reads `path` and resolves it with `sets`.
pub fn resolve_file(path: &std::path::Path, sets: &[String]) -> Result<TrainConfig, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    resolve(Some(&text), sets)
}

/// Deep-merges `over` into `base` (tables merge, everything else replaces).
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// `a.b.c=value`: the value is read as TOML (`1e-3`, `true`, `[256, 256]`, `"x"`), or as a
/// bare string when it is not TOML (`env=Hopper-v5`).
fn apply_set(table: &mut toml::Table, set: &str) -> Result<(), ConfigError> {
    let (key, raw) = set
        .split_once('=')
        .ok_or_else(|| ConfigError::SetSyntax(set.to_string()))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(ConfigError::SetSyntax(set.to_string()));
    }
    let value = format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.trim().to_string()));
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().expect("non-empty key");
    let mut at = table;
    for part in parts {
        let entry = at
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(ConfigError::SetPath {
                    key: key.to_string(),
                    part: part.to_string(),
                });
            }
        };
    }
    at.insert(last.to_string(), value);
    Ok(())
}

impl TrainConfig {
    /// Checks what serde cannot: ranges and consistency.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: &str| Err(ConfigError::Invalid(m.to_string()));
        if self.steps == 0 {
            return bad("steps must be at least 1");
        }
        if !(1..=crate::nn::backend::MAX_THREADS).contains(&self.threads) {
            return bad("threads must be 1 to 64");
        }
        let t = &self.train;
        if t.eval_interval == 0 {
            return bad("train.eval_interval must be at least 1");
        }
        if t.buffer_size == 0 {
            return bad("train.buffer_size must be at least 1");
        }
        let s = &self.sac;
        if s.batch_size == 0 || s.target_update_interval == 0 {
            return bad("sac.batch_size and sac.target_update_interval must be at least 1");
        }
        if s.hidden.is_empty() || s.hidden.contains(&0) {
            return bad("sac.hidden must list positive widths, e.g. [256, 256]");
        }
        if !(0.0..=1.0).contains(&s.gamma) || !(0.0..=1.0).contains(&s.tau) {
            return bad("sac.gamma and sac.tau must lie in [0, 1]");
        }
        if !(s.init_alpha > 0.0 && s.init_alpha.is_finite()) {
            return bad("sac.init_alpha must be positive");
        }
        if self.algo.is_model_based() {
            self.model_based.validate()?;
        }
        Ok(())
    }

    /// Fills in what depends on the environment (target entropy `−dim(A)` when unset), so the
    /// written configuration is explicit.
    pub fn resolve_for_env(&mut self, act_dim: usize) {
        if self.sac.target_entropy.is_none() {
            self.sac.target_entropy = Some(self.sac.resolved_target_entropy(act_dim));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_toml() {
        // (the default environment, InvertedPendulum-v5, has a SAC preset; Hopper-v5 has none)
        let c = resolve(None, &["env=Hopper-v5".into()]).unwrap();
        assert_eq!(
            c,
            TrainConfig {
                env: "Hopper-v5".into(),
                ..TrainConfig::default()
            }
        );
        let text = toml::to_string(&c).unwrap();
        assert_eq!(resolve(Some(&text), &[]).unwrap(), c);
    }

    #[test]
    fn layers_apply_in_order() {
        let file = "env = \"Hopper-v5\"\nsteps = 2000\n[train]\ninit_steps = 100\n";
        let c = resolve(
            Some(file),
            &[
                "train.init_steps=300".into(),
                "sac.hidden=[64, 64]".into(),
                "sac.actor_lr=1e-3".into(),
                "sac.gamma=1".into(),
                "algo=random".into(),
            ],
        )
        .unwrap();
        assert_eq!(
            (c.env.as_str(), c.steps, c.train.init_steps),
            ("Hopper-v5", 2000, 300)
        );
        assert_eq!((c.sac.hidden.clone(), c.sac.actor_lr), (vec![64, 64], 1e-3));
        assert_eq!((c.sac.gamma, c.algo), (1.0, Algo::Random));
        // untouched settings keep their defaults
        assert_eq!(c.train.eval_episodes, 10);
    }

    #[test]
    fn mistakes_are_reported() {
        let err = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            resolve(None, &sets).unwrap_err()
        };
        assert_eq!(
            err(&["train.init_step=3"]).to_string(),
            "unknown setting 'train.init_step' (did you mean 'train.init_steps'?); valid in \
             [train]: init_steps, updates_per_step, eval_interval, eval_episodes, buffer_size, \
             stop_at_return, checkpoint_interval"
        );
        let top = err(&["sed=3"]).to_string();
        assert!(
            top.starts_with(
                "unknown setting 'sed' (did you mean 'seed'?); valid at the top level: algo, env,"
            ),
            "{top}"
        );
        assert!(matches!(err(&["nokey"]), ConfigError::SetSyntax(_)));
        assert!(matches!(err(&["steps.x=1"]), ConfigError::SetPath { .. }));
        assert!(matches!(err(&["algo=ppo"]), ConfigError::UnknownAlgo(a) if a == "ppo"));
        assert!(matches!(err(&["steps=0"]), ConfigError::Invalid(_)));
        assert!(matches!(
            err(&["train.init_steps=-1"]),
            ConfigError::Parse(_)
        ));
        assert_eq!("sac".parse::<Algo>(), Ok(Algo::Sac));
    }

    #[test]
    fn bmpo_loads_its_own_schedules_where_bmpo_publishes_them() {
        let c = resolve(None, &["algo=bmpo".into(), "env=Walker2d-v5".into()]).unwrap();
        assert_eq!(c.model_based.backward_horizon, Some([20, 150, 1, 1]));
        assert_eq!(c.model_based.beta_schedule, [0.0, 100.0, 0.01, 0.0]);
        // Not for the other variants, nor where BMPO has no config.
        let c = resolve(None, &["algo=dembpo".into(), "env=Walker2d-v5".into()]).unwrap();
        assert_eq!(c.model_based.backward_horizon, None);
        let c = resolve(
            None,
            &["algo=bmpo".into(), "env=InvertedPendulum-v5".into()],
        )
        .unwrap();
        assert_eq!(c.model_based.beta_schedule, [20.0, 30.0, 0.004, 0.003]);
        let e = resolve(
            None,
            &[
                "algo=bmpo".into(),
                "model_based.beta_schedule=[0, 1.5, 0.1, 0.1]".into(),
            ],
        )
        .unwrap_err();
        assert!(e.to_string().contains("whole numbers"), "{e}");
    }

    #[test]
    fn model_based_presets_and_variants_layer_under_the_user() {
        let c = resolve(None, &["algo=dembpo".into(), "env=Hopper-v5".into()]).unwrap();
        assert_eq!(c.model_based.horizon, [20, 150, 1, 15]);
        assert_eq!(c.model_based.updates_per_step, 20);
        assert_eq!(c.sac.target_entropy, Some(-1.0));
        assert_eq!(
            c.model_based.rollout,
            super::super::model_based::RolloutKind::AdaptiveSplit
        );
        let c = resolve(
            None,
            &[
                "algo=usbpo".into(),
                "env=InvertedPendulum-v5".into(),
                "model_based.updates_per_step=3".into(),
            ],
        )
        .unwrap();
        assert_eq!(
            (
                c.model_based.updates_per_step,
                c.model_based.epoch_length,
                c.train.init_steps
            ),
            (3, 250, 500)
        );
        assert_eq!(String::from(c.model_based.lambda), "constant:0.5");
        assert_eq!(
            c.model_based.bias,
            crate::model::stage2::BiasEstimate::Disagreement
        );
        let c = resolve(None, &["algo=mbpo".into(), "env=Humanoid-v5".into()]).unwrap();
        assert_eq!(
            (c.observation, c.model_based.model_hidden[0]),
            (Observation::MbpoTruncated, 400)
        );
        // MBPO's humanoid.py since 2020-04: final horizon 25, 5 epochs of rollouts retained
        assert_eq!(
            (c.model_based.horizon[3], c.model_based.retain_epochs),
            (25, 5)
        );
        // MBPO's inverted_double_pendulum config: G = 20, target entropy −0.5
        let c = resolve(
            None,
            &["algo=mbpo".into(), "env=InvertedDoublePendulum-v5".into()],
        )
        .unwrap();
        assert_eq!(
            (c.model_based.updates_per_step, c.sac.target_entropy),
            (20, Some(-0.5))
        );
        // SAC keeps its own defaults (stable-baselines3's), and its preset where it has one.
        let c = resolve(None, &["algo=sac".into(), "env=Hopper-v5".into()]).unwrap();
        assert_eq!(
            (
                c.train.init_steps,
                c.train.eval_interval,
                c.sac.target_entropy
            ),
            (100, 1000, None)
        );
        let c = resolve(None, &["algo=sac".into(), "env=InvertedPendulum-v5".into()]).unwrap();
        assert_eq!((c.sac.critic_lr, c.sac.alpha_lr), (1e-3, 1e-3));
        let c = resolve(
            None,
            &[
                "algo=sac".into(),
                "env=InvertedPendulum-v5".into(),
                "sac.critic_lr=3e-4".into(),
            ],
        )
        .unwrap();
        assert_eq!(c.sac.critic_lr, 3e-4, "an override wins over the preset");
        let e = resolve(
            None,
            &["algo=dembpo".into(), "model_based.real_ratio=2".into()],
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "model_based.real_ratio = 2 must lie in [0, 1]"
        );
        let e = "dembpo-no-constrain"
            .parse::<Algo>()
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("unknown algorithm 'dembpo-no-constrain' (did you mean 'dembpo-no-constraint'?); valid: random, sac, mbpo"), "{e}");
    }

    #[test]
    fn target_entropy_is_written_explicitly() {
        let mut c = resolve(None, &[]).unwrap();
        c.resolve_for_env(3);
        assert!(
            toml::to_string(&c)
                .unwrap()
                .contains("target_entropy = -3.0")
        );
    }
}
