//! The interaction loop every algorithm shares: act in the environment, store the transition,
//! let the learner update, log episodes and evaluate the deterministic policy periodically.
//!
//! What differs between algorithms sits behind [`Learner`]: its action, what it does after each
//! stored transition (SAC: `updates_per_step` updates; the model-based loop: model training,
//! rollouts into `D_model`, then updates on mixed batches) and the metrics it reports.
//!
//! Per env step (the easy-to-miss details are marked "NOTE", CleanRL style):
//! 1. the first `init_steps` steps act uniformly at random in [−1, 1]ᴬ, then the learner acts;
//! 2. the normalised action is rescaled to the environment's box for stepping;
//! 3. the transition stores the *true* next observation, also when the episode ends, and
//!    `terminated` only (a time-limit truncation bootstraps);
//! 4. on `terminated || truncated` the episode is logged and the environment reset — the reset
//!    observation becomes the next step's `obs`, never a transition's `next_obs`;
//! 5. the learner's hook runs; every `eval_interval` steps (and at the last) an evaluation runs.
//!
//! Determinism: every random stream derives from the run seed ([`rng_stream`]), the GEMM's
//! threads split output blocks only (no reduction order depends on the schedule), and the
//! CSV files hold no wall-clock values. Same seed, configuration and machine ⇒ same bytes.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use dembpo_core::random::uniform01;
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use thiserror::Error;

use crate::checkpoint::{self, CheckpointError, Persist, StateReader, StateWriter};
use crate::env::{Env, EnvError, EnvSpec};
use crate::nn::{Gemm, NnError};

use super::config::{Algo, ConfigError, TrainConfig};
use super::replay::{Batch, Pool, ReplayBuffer, ReplayError, Transition, TransitionDims};
use super::run_dir::{Cell, CsvLengths, CsvLog, RunDir, RunDirError};
use super::sac::{ActMode, Sac};

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum TrainError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A dynamics model, stage 2 or a rollout failed (the message says which and why).
    #[error("{0}")]
    Model(String),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A loss, gradient, parameter, prediction or observation became NaN or infinite. The run
    /// stops before writing anything from that state; the last checkpoint stays good.
    #[error(
        "training stopped{}: {what} is NaN or infinite; {}",
        step.map_or(String::new(), |s| format!(" at step {s}")),
        last_checkpoint.as_ref().map_or("no checkpoint had been written yet".to_string(),
            |p| format!("the last good checkpoint is {}", p.display()))
    )]
    NonFinite {
        what: String,
        step: Option<u64>,
        last_checkpoint: Option<PathBuf>,
    },
    /// SIGINT, SIGTERM or SIGUSR1: a checkpoint was written and the run stopped.
    #[error(
        "interrupted by {} at step {step}; checkpoint {} written; continue with: dembpo train --resume {}",
        signal_name(*signal), checkpoint.display(), run.display()
    )]
    Interrupted {
        signal: i32,
        step: u64,
        checkpoint: PathBuf,
        run: PathBuf,
    },
}

impl TrainError {
    /// A [`TrainError::NonFinite`] for `what`; the loop adds the step and the last checkpoint.
    pub fn non_finite(what: impl Into<String>) -> Self {
        TrainError::NonFinite {
            what: what.into(),
            step: None,
            last_checkpoint: None,
        }
    }

    /// Adds the step and the last checkpoint to errors raised without them.
    fn at_step(self, at: u64, checkpoint: &Option<PathBuf>) -> Self {
        match self {
            TrainError::NonFinite { what, step, .. } => TrainError::NonFinite {
                what,
                step: step.or(Some(at)),
                last_checkpoint: checkpoint.clone(),
            },
            TrainError::Model(m) => TrainError::Model(format!("at step {at}: {m}")),
            e => e,
        }
    }
}

/// `SIGINT`, `SIGTERM`, `SIGUSR1` or the number.
pub fn signal_name(signal: i32) -> String {
    match signal {
        signal_hook::consts::SIGINT => "SIGINT".into(),
        signal_hook::consts::SIGTERM => "SIGTERM".into(),
        signal_hook::consts::SIGUSR1 => "SIGUSR1".into(),
        s => format!("signal {s}"),
    }
}

/// Episode seeds of evaluation: episode `i` of every evaluation resets the evaluation
/// environment with `seed + EVAL_SEED_OFFSET + i`, so all evaluations start from the same
/// states and never share the training environment's stream.
pub const EVAL_SEED_OFFSET: u64 = 1_000_000;

/// Independent random streams of one run, by purpose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Stream {
    /// Network initialisation.
    Init = 0,
    /// Policy noise: exploration and the updates' reparameterised samples.
    Policy = 1,
    /// Replay sampling.
    Replay = 2,
    /// The uniform actions of the first `init_steps` steps.
    Explore = 3,
    /// Free for the model-based loop (model init, bootstrap orders, rollouts).
    Model = 4,
    Rollout = 5,
}

/// The generator of `stream` for run `seed`: xoshiro256++ seeded from the run seed, advanced by
/// `stream` jumps of 2¹²⁸ steps (Blackman & Vigna's `jump`), so streams never overlap.
pub fn rng_stream(seed: u64, stream: Stream) -> Xoshiro256PlusPlus {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    for _ in 0..stream as u32 {
        rng.jump();
    }
    rng
}

/// Running means of named metrics between two log rows.
#[derive(Clone, Debug)]
pub struct Metrics {
    names: Vec<&'static str>,
    sums: Vec<f64>,
    counts: Vec<u64>,
}

impl Metrics {
    pub fn new(names: &[&'static str]) -> Self {
        Self {
            names: names.to_vec(),
            sums: vec![0.0; names.len()],
            counts: vec![0; names.len()],
        }
    }
    pub fn names(&self) -> &[&'static str] {
        &self.names
    }
    /// Adds one value of `name` (a name not in the list is a programming error).
    pub fn add(&mut self, name: &str, value: f64) {
        match self.names.iter().position(|n| *n == name) {
            Some(i) => {
                self.sums[i] += value;
                self.counts[i] += 1;
            }
            None => debug_assert!(false, "metric {name} was not declared"),
        }
    }
    pub fn add_all(&mut self, pairs: &[(&'static str, f64)]) {
        for (n, v) in pairs {
            self.add(n, *v);
        }
    }
    /// Appends each metric's mean since the last call (empty if it had no value) and resets.
    pub fn drain_means_into(&mut self, cells: &mut Vec<Cell>) {
        for (s, c) in self.sums.iter_mut().zip(&mut self.counts) {
            cells.push(if *c == 0 {
                Cell::Empty
            } else {
                Cell::Float(*s / *c as f64)
            });
            *s = 0.0;
            *c = 0;
        }
    }
}

/// The algorithm-specific part of the loop. Its [`Persist`] state goes into checkpoints.
pub trait Learner: Persist {
    /// Columns this learner adds to `progress.csv` (each row holds their means since the
    /// previous row).
    fn metric_names(&self) -> Vec<&'static str>;
    /// Capacity of the imagined pool `D_model` (0 for model-free learners).
    fn model_pool_capacity(&self) -> usize {
        0
    }
    /// The training (exploration) action in [−1, 1]ᴬ, once the random steps are over.
    fn explore_into(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), TrainError>;
    /// The evaluation action in [−1, 1]ᴬ (deterministic).
    fn exploit_into(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), TrainError>;
    /// The trained networks, written into the run folder's `weights/` at the end (none by
    /// default).
    fn export(&self, spec: &EnvSpec) -> Result<Vec<crate::export::NetworkFile>, TrainError> {
        let _ = spec;
        Ok(Vec::new())
    }
    /// Test hook (`DEMBPO_TEST_FAULT=loss:STEP`): make the next update's loss NaN.
    fn inject_loss_fault(&mut self) {}
    /// The first parameter of any network that is NaN or infinite, named (checked before every
    /// checkpoint, so a checkpoint never holds a broken network).
    fn first_non_finite_parameter(&self) -> Option<String> {
        None
    }
    /// Runs after env step `step` (1-based) stored its transition in `replay`.
    fn after_step(
        &mut self,
        step: u64,
        replay: &mut ReplayBuffer,
        metrics: &mut Metrics,
    ) -> Result<(), TrainError>;
}

/// Uniform random actions all along.
#[derive(Debug)]
pub struct RandomLearner {
    rng: Xoshiro256PlusPlus,
}

impl RandomLearner {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: rng_stream(seed, Stream::Policy),
        }
    }
}

/// Fills `action` with uniform draws in [−1, 1].
pub fn uniform_action_into(rng: &mut Xoshiro256PlusPlus, action: &mut [f32]) {
    for a in action {
        *a = (2.0 * uniform01(rng) - 1.0) as f32;
    }
}

impl Persist for RandomLearner {
    fn save_state(&self, w: &mut StateWriter) {
        w.rng("rng", &self.rng);
    }
    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), CheckpointError> {
        self.rng = r.rng("rng")?;
        Ok(())
    }
}

impl Learner for RandomLearner {
    fn metric_names(&self) -> Vec<&'static str> {
        Vec::new()
    }
    fn explore_into(&mut self, _obs: &[f32], action: &mut [f32]) -> Result<(), TrainError> {
        uniform_action_into(&mut self.rng, action);
        Ok(())
    }
    fn exploit_into(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), TrainError> {
        self.explore_into(obs, action)
    }
    fn after_step(
        &mut self,
        _: u64,
        _: &mut ReplayBuffer,
        _: &mut Metrics,
    ) -> Result<(), TrainError> {
        Ok(())
    }
}

/// Model-free SAC: after the random steps, `updates_per_step` updates on batches from `D_env`.
#[derive(Debug)]
pub struct SacLearner {
    sac: Sac,
    policy_rng: Xoshiro256PlusPlus,
    replay_rng: Xoshiro256PlusPlus,
    batch: Batch,
    init_steps: u64,
    updates_per_step: usize,
}

impl SacLearner {
    pub fn new(
        config: &TrainConfig,
        spec: &EnvSpec,
        gemm: Arc<dyn Gemm<f32>>,
    ) -> Result<Self, TrainError> {
        let mut init_rng = rng_stream(config.seed, Stream::Init);
        let sac = Sac::new(
            spec.obs_dim,
            spec.act_dim,
            config.sac.clone(),
            gemm,
            &mut init_rng,
        )?;
        let dims = TransitionDims {
            obs: spec.obs_dim,
            act: spec.act_dim,
        };
        Ok(Self {
            sac,
            policy_rng: rng_stream(config.seed, Stream::Policy),
            replay_rng: rng_stream(config.seed, Stream::Replay),
            batch: Batch::new(dims, config.sac.batch_size),
            init_steps: config.train.init_steps,
            updates_per_step: config.train.updates_per_step,
        })
    }
    pub fn sac(&self) -> &Sac {
        &self.sac
    }
}

impl Persist for SacLearner {
    fn save_state(&self, w: &mut StateWriter) {
        w.scope("sac", |w| self.sac.save_state(w));
        w.rng("policy_rng", &self.policy_rng);
        w.rng("replay_rng", &self.replay_rng);
    }
    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), CheckpointError> {
        r.scope("sac", |r| self.sac.load_state(r))?;
        self.policy_rng = r.rng("policy_rng")?;
        self.replay_rng = r.rng("replay_rng")?;
        Ok(())
    }
}

impl Learner for SacLearner {
    fn inject_loss_fault(&mut self) {
        self.sac.inject_loss_fault();
    }
    fn first_non_finite_parameter(&self) -> Option<String> {
        self.sac.first_non_finite_parameter()
    }
    fn export(&self, spec: &EnvSpec) -> Result<Vec<crate::export::NetworkFile>, TrainError> {
        Ok(vec![crate::export::actor_file(&self.sac, spec)?])
    }
    fn metric_names(&self) -> Vec<&'static str> {
        super::sac::UpdateStats::METRIC_NAMES.to_vec()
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
        // NOTE: updates start once the random steps are in the buffer (SB3 trains when
        // `num_timesteps > learning_starts`).
        if step < self.init_steps.max(1) {
            return Ok(());
        }
        let rows = self.sac.config().batch_size;
        for _ in 0..self.updates_per_step {
            replay.sample_mixed_into(&mut self.replay_rng, rows, 1.0, &mut self.batch)?;
            let stats = self
                .sac
                .update_with_batch(&self.batch, &mut self.policy_rng)?;
            if let Some(what) = stats.first_non_finite() {
                return Err(TrainError::non_finite(what));
            }
            metrics.add_all(&stats.metrics());
        }
        Ok(())
    }
}

/// Builds the learner `config.algo` names.
pub fn make_learner(
    config: &TrainConfig,
    spec: &EnvSpec,
    termination: crate::env::Termination,
    gemm: Arc<dyn Gemm<f32>>,
    run: &RunDir,
) -> Result<Box<dyn Learner>, TrainError> {
    Ok(match config.algo {
        Algo::Random => Box::new(RandomLearner::new(config.seed)),
        Algo::Sac => Box::new(SacLearner::new(config, spec, gemm)?),
        _ => Box::new(super::model_based::ModelBasedLearner::new(
            config.model_based.clone(),
            config.sac.clone(),
            spec,
            termination,
            config.train.init_steps,
            config.seed,
            gemm,
            run,
        )?),
    })
}

/// The environment `config` names, with the observation it asks for.
pub fn make_config_env(config: &TrainConfig) -> Result<Box<dyn Env>, EnvError> {
    crate::env::make_env_with(&config.env, &config.observation.env_options(&config.env))
}

/// `low + (a + 1)/2 · (high − low)`: a normalised action in [−1, 1] to the environment's box.
pub fn rescale_action_into(spec: &EnvSpec, normalised: &[f32], env_action: &mut [f64]) {
    for (((e, &a), lo), hi) in env_action
        .iter_mut()
        .zip(normalised)
        .zip(&spec.action_low)
        .zip(&spec.action_high)
    {
        *e = lo + (f64::from(a) + 1.0) * 0.5 * (hi - lo);
    }
}

fn to_f32_into(src: &[f64], dst: &mut [f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s as f32;
    }
}

/// One evaluation: mean, spread and length of `episodes` deterministic episodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalStats {
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub mean_length: f64,
}

/// Runs `episodes` episodes of the learner's deterministic policy on `env` (its 1000-step time
/// limit caps them), episode `i` reset with `seed + EVAL_SEED_OFFSET + i`.
pub fn evaluate(
    env: &mut dyn Env,
    learner: &mut dyn Learner,
    episodes: usize,
    seed: u64,
) -> Result<EvalStats, TrainError> {
    let spec = env.spec().clone();
    let (mut obs, mut obs32) = (vec![0.0; spec.obs_dim], vec![0.0f32; spec.obs_dim]);
    let (mut action, mut env_action) = (vec![0.0f32; spec.act_dim], vec![0.0; spec.act_dim]);
    let mut returns = Vec::with_capacity(episodes);
    let mut total_len = 0u64;
    for i in 0..episodes {
        env.reset_into(
            Some(seed.wrapping_add(EVAL_SEED_OFFSET + i as u64)),
            &mut obs,
        )?;
        let mut ret = 0.0;
        loop {
            to_f32_into(&obs, &mut obs32);
            learner.exploit_into(&obs32, &mut action)?;
            rescale_action_into(&spec, &action, &mut env_action);
            let info = env.step_into(&env_action, &mut obs)?;
            ret += info.reward;
            total_len += 1;
            if info.terminated || info.truncated {
                break;
            }
        }
        returns.push(ret);
    }
    let n = episodes.max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok(EvalStats {
        mean,
        std: var.sqrt(),
        min: returns.iter().copied().fold(f64::INFINITY, f64::min),
        max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        mean_length: total_len as f64 / n,
    })
}

/// `eval.csv`'s columns.
pub const EVAL_COLUMNS: [&str; 6] = [
    "step",
    "eval/return",
    "eval/return_std",
    "eval/return_min",
    "eval/return_max",
    "eval/length",
];

/// `progress.csv`'s leading columns (one row per finished episode); the learner's metrics
/// follow.
pub const EPISODE_COLUMNS: [&str; 5] = [
    "step",
    "episode",
    "episode/return",
    "episode/length",
    "episode/terminated",
];

/// What a finished run reports.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Env steps taken (fewer than configured when `stop_at_return` ended the run).
    pub steps: u64,
    /// The first step this invocation took (1, or the resumed checkpoint's step + 1).
    pub first_step: u64,
    pub episodes: u64,
    /// `(step, mean return)` of every evaluation.
    pub evals: Vec<(u64, f64)>,
    pub seconds: f64,
    /// Bytes of the replay pools.
    pub replay_bytes: usize,
}

impl Summary {
    pub fn last_eval(&self) -> Option<(u64, f64)> {
        self.evals.last().copied()
    }
    pub fn best_eval(&self) -> Option<(u64, f64)> {
        self.evals
            .iter()
            .copied()
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// The GEMM backend of a run: the engine's default `f32` backend (the packed GEMM over the
/// fastest kernel this CPU runs) on `threads` threads.
pub fn make_gemm(threads: usize) -> Result<Arc<dyn Gemm<f32>>, TrainError> {
    Ok(crate::nn::backend::default_f32(threads)?)
}

/// What steers a run from outside the loop.
#[derive(Debug, Default)]
pub struct RunControl {
    /// Set to a signal number by the CLI's SIGINT/SIGTERM handler: the loop finishes the
    /// current step, writes a checkpoint and returns [`TrainError::Interrupted`].
    pub stop: Option<Arc<AtomicUsize>>,
    /// A verified checkpoint to continue from ([`ResumePoint::read`]).
    pub resume: Option<ResumePoint>,
    /// The test-only fault hook ([`Fault::from_env`]).
    pub fault: Option<Fault>,
}

/// A checkpoint read back for `--resume`: its file, payload and leading metadata.
#[derive(Debug)]
pub struct ResumePoint {
    pub path: PathBuf,
    pub payload: Vec<u8>,
    pub meta: CheckpointMeta,
}

impl ResumePoint {
    /// Reads and verifies `path` (magic, version, length, CRC) and its metadata.
    pub fn read(path: &Path) -> Result<Self, CheckpointError> {
        let payload = checkpoint::read(path)?;
        let meta = CheckpointMeta::load(&mut StateReader::new(&payload))?;
        Ok(Self {
            path: path.to_path_buf(),
            payload,
            meta,
        })
    }
}

/// The first records of a checkpoint: enough to rebuild the run before loading its state.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointMeta {
    /// The last env step the checkpoint includes.
    pub step: u64,
    /// Whether the run had ended (all steps, or `stop_at_return`).
    pub finished: bool,
    /// The resolved configuration as the run folder's `config.toml` holds it.
    pub config: String,
    /// Byte lengths of the run folder's CSV logs at `step`.
    pub csv: CsvLengths,
}

impl CheckpointMeta {
    fn save(&self, w: &mut StateWriter) {
        w.scope("meta", |w| {
            w.u64("step", self.step);
            w.bool("finished", self.finished);
            w.bytes("config", self.config.as_bytes());
            let names: Vec<&str> = self.csv.keys().map(String::as_str).collect();
            w.bytes("csv_names", names.join("\n").as_bytes());
            w.u64s(
                "csv_lengths",
                &self.csv.values().copied().collect::<Vec<_>>(),
            );
        });
    }

    pub(crate) fn load(r: &mut StateReader<'_>) -> Result<Self, CheckpointError> {
        r.scope("meta", |r| {
            let step = r.u64("step")?;
            let finished = r.bool("finished")?;
            let text = |name: &str, b: &[u8]| {
                String::from_utf8(b.to_vec()).map_err(|_| CheckpointError::Invalid {
                    name: name.into(),
                    reason: "not UTF-8".into(),
                })
            };
            let config = text("meta/config", r.bytes("config")?)?;
            let names = text("meta/csv_names", r.bytes("csv_names")?)?;
            let lengths = r.u64s("csv_lengths")?;
            let names: Vec<&str> = if names.is_empty() {
                Vec::new()
            } else {
                names.split('\n').collect()
            };
            if names.len() != lengths.len() {
                return Err(CheckpointError::Invalid {
                    name: "meta/csv_lengths".into(),
                    reason: format!("{} names, {} lengths", names.len(), lengths.len()),
                });
            }
            let csv = names.into_iter().map(String::from).zip(lengths).collect();
            Ok(Self {
                step,
                finished,
                config,
                csv,
            })
        })
    }
}

/// Test-only fault injection, from `DEMBPO_TEST_FAULT=loss:STEP` (the learner's next update
/// after env step STEP reports a NaN loss) or `obs:STEP` (the observation of env step STEP
/// becomes NaN). The tests of issue 9 use it to check the numerical-fault stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fault {
    pub kind: FaultKind,
    pub step: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    Loss,
    Observation,
}

impl Fault {
    /// The variable the hook reads.
    pub const VAR: &'static str = "DEMBPO_TEST_FAULT";

    /// Parses [`Self::VAR`]; `Ok(None)` when it is unset.
    pub fn from_env() -> Result<Option<Self>, ConfigError> {
        match std::env::var(Self::VAR) {
            Ok(v) => Self::parse(&v).map(Some),
            Err(_) => Ok(None),
        }
    }

    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        let bad = || {
            ConfigError::Invalid(format!(
                "{}='{s}': expected loss:STEP or obs:STEP",
                Self::VAR
            ))
        };
        let (kind, step) = s.split_once(':').ok_or_else(bad)?;
        let kind = match kind {
            "loss" => FaultKind::Loss,
            "obs" => FaultKind::Observation,
            _ => return Err(bad()),
        };
        let step = step.parse().map_err(|_| bad())?;
        Ok(Self { kind, step })
    }

    fn hits(this: Option<Self>, kind: FaultKind, step: u64) -> bool {
        this.is_some_and(|f| f.kind == kind && f.step == step)
    }
}

impl Persist for Metrics {
    fn save_state(&self, w: &mut StateWriter) {
        w.f64s("sums", &self.sums);
        w.u64s("counts", &self.counts);
    }
    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), CheckpointError> {
        r.f64s_into("sums", &mut self.sums)?;
        let counts = r.u64s("counts")?;
        if counts.len() != self.counts.len() {
            return Err(CheckpointError::Length {
                name: "loop/metrics/counts".into(),
                expected: self.counts.len(),
                got: counts.len(),
            });
        }
        self.counts = counts;
        Ok(())
    }
}

/// The loop's own state between two steps.
struct LoopState {
    /// Env steps done.
    step: u64,
    episode: u64,
    ep_return: f64,
    ep_len: u64,
    /// The observation the next step acts on.
    obs: Vec<f64>,
    explore_rng: Xoshiro256PlusPlus,
    evals: Vec<(u64, f64)>,
}

impl Persist for LoopState {
    fn save_state(&self, w: &mut StateWriter) {
        w.u64("step", self.step);
        w.u64("episode", self.episode);
        w.f64("episode_return", self.ep_return);
        w.u64("episode_length", self.ep_len);
        w.f64s("obs", &self.obs);
        w.rng("explore_rng", &self.explore_rng);
        let steps: Vec<u64> = self.evals.iter().map(|e| e.0).collect();
        let means: Vec<f64> = self.evals.iter().map(|e| e.1).collect();
        w.u64s("eval_steps", &steps);
        w.f64s("eval_means", &means);
    }
    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), CheckpointError> {
        self.step = r.u64("step")?;
        self.episode = r.u64("episode")?;
        self.ep_return = r.f64("episode_return")?;
        self.ep_len = r.u64("episode_length")?;
        r.f64s_into("obs", &mut self.obs)?;
        self.explore_rng = r.rng("explore_rng")?;
        let steps = r.u64s("eval_steps")?;
        let means = r.f64s("eval_means")?;
        if steps.len() != means.len() {
            return Err(CheckpointError::Invalid {
                name: "loop/eval_means".into(),
                reason: format!("{} steps, {} means", steps.len(), means.len()),
            });
        }
        self.evals = steps.into_iter().zip(means).collect();
        Ok(())
    }
}

/// Everything the loop owns, borrowed for one checkpoint.
struct Parts<'a> {
    state: &'a LoopState,
    metrics: &'a Metrics,
    env: &'a dyn Env,
    replay: &'a ReplayBuffer,
    learner: &'a dyn Learner,
}

/// Writes the checkpoint of `parts.state.step` into the run folder; refuses to when a parameter
/// is no longer finite (the previous checkpoint then stays the newest good one).
fn write_checkpoint(
    run: &RunDir,
    config: &TrainConfig,
    config_text: &str,
    parts: &Parts<'_>,
    finished: bool,
) -> Result<PathBuf, TrainError> {
    if let Some(what) = parts.learner.first_non_finite_parameter() {
        return Err(TrainError::non_finite(what));
    }
    let meta = CheckpointMeta {
        step: parts.state.step,
        finished,
        config: config_text.to_string(),
        csv: run.csv_lengths(),
    };
    let mut w = StateWriter::new();
    meta.save(&mut w);
    w.scope("loop", |w| {
        parts.state.save_state(w);
        w.scope("metrics", |w| parts.metrics.save_state(w));
        w.scope("env", |w| parts.env.save_state(w));
        w.scope("real", |w| parts.replay.real().save_state(w));
        w.scope("model", |w| parts.replay.model().save_state(w));
    });
    w.scope("learner", |w| parts.learner.save_state(w));
    let dir = run.path().join(checkpoint::DIR);
    let path = checkpoint::write(&dir, parts.state.step, &w.into_payload())?;
    // Beside each checkpoint, its networks as files (weights/latest/).
    let spec = parts.env.spec();
    super::run_weights::write_latest(run.path(), config, spec, parts.learner, parts.state.step)?;
    Ok(path)
}

/// Trains `config` on `env` (made from `config.env`) into `run` (which already holds
/// `config.toml`), with `bar` showing progress: builds the learner and runs the loop.
pub fn train(
    config: &TrainConfig,
    run: &RunDir,
    bar: &ProgressBar,
    env: &mut dyn Env,
    control: &RunControl,
) -> Result<Summary, TrainError> {
    let gemm = make_gemm(config.threads)?;
    let spec = env.spec().clone();
    let mut learner = make_learner(config, &spec, env.termination(), gemm, run)?;
    train_with_learner(config, run, bar, env, learner.as_mut(), control)
}

/// The loop itself, over a given environment and learner (the model-based loop calls this with
/// its own learner).
pub fn train_with_learner(
    config: &TrainConfig,
    run: &RunDir,
    bar: &ProgressBar,
    env: &mut dyn Env,
    learner: &mut dyn Learner,
    control: &RunControl,
) -> Result<Summary, TrainError> {
    let spec = env.spec().clone();
    let config_text = toml::to_string(config).map_err(|e| RunDirError::Config(e.to_string()))?;
    let mut eval_env = make_config_env(config)?;
    let dims = TransitionDims {
        obs: spec.obs_dim,
        act: spec.act_dim,
    };
    let real_capacity = config
        .train
        .buffer_size
        .min(usize::try_from(config.steps).unwrap_or(usize::MAX));
    let model_capacity = learner.model_pool_capacity();
    let mut replay = ReplayBuffer::new(dims, real_capacity, model_capacity);
    let replay_bytes = Pool::bytes_for(dims, real_capacity) + Pool::bytes_for(dims, model_capacity);

    let metric_names = learner.metric_names();
    let mut metrics = Metrics::new(&metric_names);
    let mut columns: Vec<&str> = EPISODE_COLUMNS.to_vec();
    columns.extend(&metric_names);
    let mut progress = run.csv("progress.csv", &columns)?;
    let mut eval_log: CsvLog = run.csv("eval.csv", &EVAL_COLUMNS)?;
    let mut cells: Vec<Cell> = Vec::with_capacity(columns.len());

    let mut st = LoopState {
        step: 0,
        episode: 0,
        ep_return: 0.0,
        ep_len: 0,
        obs: vec![0.0; spec.obs_dim],
        explore_rng: rng_stream(config.seed, Stream::Explore),
        evals: Vec::new(),
    };
    let mut next_obs = vec![0.0; spec.obs_dim];
    let (mut obs32, mut next_obs32) = (vec![0.0f32; spec.obs_dim], vec![0.0f32; spec.obs_dim]);
    let (mut action, mut env_action) = (vec![0.0f32; spec.act_dim], vec![0.0; spec.act_dim]);
    env.reset_into(Some(config.seed), &mut st.obs)?;
    let mut last_checkpoint = None;
    if let Some(resume) = &control.resume {
        // Everything as it was after step `meta.step`, in the order it was written.
        let mut r = StateReader::new(&resume.payload);
        CheckpointMeta::load(&mut r)?;
        r.scope("loop", |r| {
            st.load_state(r)?;
            r.scope("metrics", |r| metrics.load_state(r))?;
            r.scope("env", |r| env.load_state(r))?;
            r.scope("real", |r| replay.real_mut().load_state(r))?;
            r.scope("model", |r| replay.model_mut().load_state(r))
        })?;
        r.scope("learner", |r| learner.load_state(r))?;
        r.finish()?;
        last_checkpoint = Some(resume.path.clone());
    }
    to_f32_into(&st.obs, &mut obs32);
    let first_step = st.step + 1;

    let start = Instant::now();
    bar.set_length(config.steps);
    bar.set_position(st.step);
    let stop_signal = || {
        control
            .stop
            .as_ref()
            .map_or(0, |s| s.load(Ordering::SeqCst))
    };
    for step in first_step..=config.steps {
        // 1. random actions first, then the learner's (both normalised to [−1, 1])
        if step <= config.train.init_steps {
            uniform_action_into(&mut st.explore_rng, &mut action);
        } else {
            learner.explore_into(&obs32, &mut action)?;
        }
        // 2. NOTE: the learning stack acts in [−1, 1]; the environment wants its own bounds
        rescale_action_into(&spec, &action, &mut env_action);
        let info = env.step_into(&env_action, &mut next_obs)?;
        if Fault::hits(control.fault, FaultKind::Observation, step) {
            next_obs[0] = f64::NAN;
        }
        // NOTE: a NaN from the simulator must stop the run before it reaches the buffer.
        if let Some(i) = next_obs.iter().position(|v| !v.is_finite()) {
            return Err(TrainError::non_finite(format!(
                "observation element {i} from {}",
                spec.id
            ))
            .at_step(step, &last_checkpoint));
        }
        if !info.reward.is_finite() {
            return Err(
                TrainError::non_finite(format!("the reward from {}", spec.id))
                    .at_step(step, &last_checkpoint),
            );
        }
        to_f32_into(&next_obs, &mut next_obs32);
        // 3. NOTE: store the true final next_obs, and `terminated` only: a time-limit
        // truncation is not a terminal state, so its target still bootstraps from s'.
        replay.real_mut().push(Transition {
            obs: &obs32,
            action: &action,
            reward: info.reward as f32,
            next_obs: &next_obs32,
            terminated: info.terminated,
        })?;
        st.ep_return += info.reward;
        st.ep_len += 1;
        // 4. NOTE: on episode end reset; the reset observation is the next step's obs.
        if info.terminated || info.truncated {
            cells.clear();
            cells.extend([
                Cell::Int(step),
                Cell::Int(st.episode),
                Cell::Float(st.ep_return),
                Cell::Int(st.ep_len),
                Cell::from(info.terminated),
            ]);
            metrics.drain_means_into(&mut cells);
            progress.write_row(&cells)?;
            st.episode += 1;
            st.ep_return = 0.0;
            st.ep_len = 0;
            env.reset_into(None, &mut st.obs)?;
            to_f32_into(&st.obs, &mut obs32);
        } else {
            std::mem::swap(&mut st.obs, &mut next_obs);
            std::mem::swap(&mut obs32, &mut next_obs32);
        }
        // 5. the learner's updates, then evaluation
        if Fault::hits(control.fault, FaultKind::Loss, step) {
            learner.inject_loss_fault();
        }
        learner
            .after_step(step, &mut replay, &mut metrics)
            .map_err(|e| e.at_step(step, &last_checkpoint))?;
        st.step = step;
        if step.is_multiple_of(config.train.eval_interval) || step == config.steps {
            let e = evaluate(
                eval_env.as_mut(),
                learner,
                config.train.eval_episodes,
                config.seed,
            )?;
            eval_log.write_row(&[
                Cell::Int(step),
                Cell::Float(e.mean),
                Cell::Float(e.std),
                Cell::Float(e.min),
                Cell::Float(e.max),
                Cell::Float(e.mean_length),
            ])?;
            if super::run_weights::is_new_best(&st.evals, e.mean) {
                super::run_weights::write_best(run.path(), config, &spec, &*learner, step, e.mean)?;
            }
            st.evals.push((step, e.mean));
            bar.set_message(format!("eval {:.1} @ {step}", e.mean));
            if config
                .train
                .stop_at_return
                .is_some_and(|target| e.mean >= target)
            {
                break;
            }
        }
        // 6. Checkpoints: every checkpoint_interval steps, and when a signal asks to stop.
        let signal = stop_signal();
        let interval = config.train.checkpoint_interval;
        if step < config.steps && (signal != 0 || (interval > 0 && step.is_multiple_of(interval))) {
            let parts = Parts {
                state: &st,
                metrics: &metrics,
                env: &*env,
                replay: &replay,
                learner: &*learner,
            };
            let path = write_checkpoint(run, config, &config_text, &parts, false)
                .map_err(|e| e.at_step(step, &last_checkpoint))?;
            last_checkpoint = Some(path.clone());
            if signal != 0 {
                bar.abandon();
                return Err(TrainError::Interrupted {
                    signal: i32::try_from(signal).unwrap_or(0),
                    step,
                    checkpoint: path,
                    run: run.path().to_path_buf(),
                });
            }
        }
        if step.is_multiple_of(64) || step == config.steps {
            bar.set_position(step);
        }
    }
    bar.finish_and_clear();
    // The final checkpoint: a finished run can be inspected, and `--resume` says it is done.
    if st.step >= first_step {
        let parts = Parts {
            state: &st,
            metrics: &metrics,
            env: &*env,
            replay: &replay,
            learner: &*learner,
        };
        write_checkpoint(run, config, &config_text, &parts, true)
            .map_err(|e| e.at_step(st.step, &last_checkpoint))?;
    }
    // The trained networks, in the core's format and as safetensors.
    let nets = learner.export(&spec)?;
    if !nets.is_empty() {
        let dir = run.path().join("weights");
        let meta = super::run_weights::run_metadata(config, st.step);
        crate::export::write_network_files(&dir, &nets, &super::run_weights::borrowed(&meta))
            .map_err(|source| RunDirError::Io {
                what: "cannot write weights into",
                path: dir.clone(),
                source,
            })?;
    }
    // last, so that the marker means everything above is on disk
    run.mark_complete(st.step)?;
    Ok(Summary {
        steps: st.step,
        first_step,
        episodes: st.episode,
        evals: st.evals,
        seconds: start.elapsed().as_secs_f64(),
        replay_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_and_repeat() {
        use rand::RngCore;
        let a = rng_stream(3, Stream::Policy).next_u64();
        assert_eq!(a, rng_stream(3, Stream::Policy).next_u64());
        assert_ne!(a, rng_stream(3, Stream::Replay).next_u64());
        assert_ne!(a, rng_stream(4, Stream::Policy).next_u64());
    }

    #[test]
    fn actions_rescale_to_the_box() {
        let spec = crate::env::make_env("InvertedPendulum-v5")
            .unwrap()
            .spec()
            .clone();
        let mut out = [0.0];
        rescale_action_into(&spec, &[-1.0], &mut out);
        assert_eq!(out, [-3.0]);
        rescale_action_into(&spec, &[0.5], &mut out);
        assert_eq!(out, [1.5]);
    }

    #[test]
    fn metrics_average_between_rows() {
        let mut m = Metrics::new(&["a", "b"]);
        m.add("a", 1.0);
        m.add("a", 3.0);
        let mut cells = Vec::new();
        m.drain_means_into(&mut cells);
        assert_eq!(cells, vec![Cell::Float(2.0), Cell::Empty]);
        cells.clear();
        m.drain_means_into(&mut cells);
        assert_eq!(cells, vec![Cell::Empty, Cell::Empty]);
    }
}
