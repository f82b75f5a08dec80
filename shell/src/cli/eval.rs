//! `dembpo eval`: a trained policy's return, through the firmware's inference.
//!
//! Evaluation always goes through `dembpo-core`'s inference on the exported actor (`.dcw`), the
//! same code a controller runs — so `dembpo eval --policy FILE` proves the firmware path end to
//! end, and `dembpo eval --run DIR` is that path on the run's own export.

use std::path::{Path, PathBuf};

use std::io::Write as _;

use anyhow::Context;
use clap::Args;
use dembpo::env::{Env, EnvOptions, StepInfo, make_env_with};
use dembpo::rl::config::TrainConfig;
use dembpo::rl::run_weights::{self, Which};
use dembpo::rl::train::{Stream, rng_stream};
use dembpo_core::TanhGaussianActor;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::bad_input;

/// Capacities of the core actor used here: up to 8 layers of width ≤ 1024 (Humanoid's 348-dim
/// observation and SAC's 256-wide layers fit).
type Actor<'a> = TanhGaussianActor<'a, 8, 1024>;

/// Episode seeds of `dembpo eval`: the same offset the training loop's evaluations use, so the
/// numbers are comparable with `eval.csv`.
const EVAL_SEED_OFFSET: u64 = dembpo::rl::train::EVAL_SEED_OFFSET;

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A run folder: its configuration names the environment, `weights/actor.dcw` the policy
    /// (a run that has not finished: `weights/latest/actor.dcw`, its newest checkpoint's).
    #[arg(long, conflicts_with = "policy", required_unless_present = "policy")]
    pub run: Option<PathBuf>,
    /// With --run: the actor of the run's best evaluation so far (`weights/best/actor.dcw`).
    #[arg(long, conflicts_with = "policy")]
    pub best: bool,
    /// An exported policy in the core's weight format (needs --env).
    #[arg(long, requires = "env")]
    pub policy: Option<PathBuf>,
    /// Gymnasium id (with --policy).
    #[arg(long)]
    pub env: Option<String>,
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write every step of every episode to FILE (CSV: episode, step, the observation the policy
    /// read, the action it sent in environment units, reward, terminated, truncated).
    #[arg(long, value_name = "FILE")]
    pub trajectory: Option<PathBuf>,
    /// Write each episode's return to FILE (CSV: episode, seed, return, length).
    #[arg(long, value_name = "FILE")]
    pub returns: Option<PathBuf>,
    /// Sample each action from the policy (tanh of a Gaussian draw around the mean, seeded
    /// by --seed) instead of taking its mean.
    #[arg(long)]
    pub stochastic: bool,
}

/// One episode of `run_episodes`.
#[derive(Clone, Copy, Debug)]
struct Episode {
    seed: u64,
    ret: f64,
    length: u64,
}

/// `--returns`: one row per episode.
fn write_returns(path: &Path, episodes: &[Episode]) -> anyhow::Result<()> {
    let mut text = String::from("episode,seed,return,length\n");
    for (i, e) in episodes.iter().enumerate() {
        text.push_str(&format!("{i},{},{},{}\n", e.seed, e.ret, e.length));
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The per-step CSV of `--trajectory`. Observations are written as the f32 values the policy
/// read and actions as the f32 values it produced, each in the shortest form that reads back to
/// the same f32, so a replay (examples/firmware) feeds a controller exactly the same inputs.
struct Trajectory {
    out: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
}

impl Trajectory {
    fn create(path: &Path, obs_dim: usize, act_dim: usize) -> anyhow::Result<Self> {
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        let mut t = Self {
            out: std::io::BufWriter::new(file),
            path: path.to_path_buf(),
        };
        let mut header = String::from("episode,step");
        for i in 0..obs_dim {
            header.push_str(&format!(",obs_{i}"));
        }
        for i in 0..act_dim {
            header.push_str(&format!(",action_{i}"));
        }
        header.push_str(",reward,terminated,truncated");
        t.line(&header)?;
        Ok(t)
    }

    fn line(&mut self, text: &str) -> anyhow::Result<()> {
        writeln!(self.out, "{text}")
            .with_context(|| format!("cannot write {}", self.path.display()))
    }

    fn step(
        &mut self,
        episode: usize,
        step: u64,
        obs: &[f32],
        action: &[f32],
        info: &StepInfo,
    ) -> anyhow::Result<()> {
        // straight into the buffered file: no string per value or per step
        let write = |out: &mut std::io::BufWriter<std::fs::File>| -> std::io::Result<()> {
            write!(out, "{episode},{step}")?;
            for v in obs.iter().chain(action) {
                write!(out, ",{v}")?;
            }
            writeln!(
                out,
                ",{},{},{}",
                info.reward,
                u8::from(info.terminated),
                u8::from(info.truncated)
            )
        };
        write(&mut self.out).with_context(|| format!("cannot write {}", self.path.display()))
    }

    fn finish(mut self) -> anyhow::Result<()> {
        self.out
            .flush()
            .with_context(|| format!("cannot write {}", self.path.display()))
    }
}

pub(super) fn read_config(run: &Path) -> anyhow::Result<TrainConfig> {
    let path = run.join("config.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        bad_input(format!(
            "{} is not a run folder (cannot read {}: {e})",
            run.display(),
            path.display()
        ))
    })?;
    toml::from_str(&text).map_err(|e| bad_input(format!("{}: {}", path.display(), e.message())))
}

fn load_blob(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path)
        .map_err(|e| bad_input(format!("cannot read policy {}: {e}", path.display())))
}

/// Episodes of the core actor in `env`: its mean action, or with `sample` a draw from the
/// policy on that generator.
fn run_episodes(
    actor: &mut Actor<'_>,
    env: &mut dyn Env,
    episodes: usize,
    seed: u64,
    mut sample: Option<&mut Xoshiro256PlusPlus>,
    mut trajectory: Option<&mut Trajectory>,
) -> anyhow::Result<Vec<Episode>> {
    let spec = env.spec().clone();
    let mut obs = vec![0.0f64; spec.obs_dim];
    let mut obs32 = vec![0.0f32; spec.obs_dim];
    let (mut a, mut a_env) = (vec![0.0f32; spec.act_dim], vec![0.0f32; spec.act_dim]);
    let mut a64 = vec![0.0f64; spec.act_dim];
    let mut out = Vec::with_capacity(episodes);
    let core = |e: dembpo_core::InferenceError| anyhow::anyhow!("core inference: {e}");
    for i in 0..episodes {
        let episode_seed = seed + EVAL_SEED_OFFSET + i as u64;
        env.reset_into(Some(episode_seed), &mut obs)?;
        let mut ret = 0.0;
        let mut length = 0;
        for step in 0u64.. {
            for (o, v) in obs32.iter_mut().zip(&obs) {
                *o = *v as f32;
            }
            match sample.as_deref_mut() {
                Some(rng) => actor.act_sample_into(&obs32, rng, &mut a).map(|_| ()),
                None => actor.act_deterministic_into(&obs32, &mut a),
            }
            .map_err(core)?;
            actor.to_env_units_into(&a, &mut a_env).map_err(core)?;
            for (d, s) in a64.iter_mut().zip(&a_env) {
                *d = f64::from(*s);
            }
            let info = env.step_into(&a64, &mut obs)?;
            if let Some(t) = trajectory.as_deref_mut() {
                t.step(i, step, &obs32, &a_env, &info)?;
            }
            ret += info.reward;
            length = step + 1;
            if info.terminated || info.truncated {
                break;
            }
        }
        out.push(Episode {
            seed: episode_seed,
            ret,
            length,
        });
    }
    Ok(out)
}

/// The environment an actor fits: Gymnasium's default observation, or MBPO's truncated one
/// (Ant, Humanoid) when the actor's input size says so.
fn env_for(id: &str, state_dim: usize, preferred: EnvOptions) -> anyhow::Result<Box<dyn Env>> {
    for opts in [
        preferred,
        EnvOptions::default(),
        EnvOptions::mbpo_truncated(id),
    ] {
        let env = make_env_with(id, &opts)?;
        if env.spec().obs_dim == state_dim {
            return Ok(env);
        }
    }
    let full = make_env_with(id, &EnvOptions::default())?.spec().obs_dim;
    Err(bad_input(format!(
        "the policy reads {state_dim} observation values, {id} gives {full}"
    )))
}

pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    if args.episodes == 0 {
        return Err(bad_input("--episodes must be at least 1"));
    }
    let (blob_path, env_id, opts) = match (&args.run, &args.policy) {
        (Some(run), _) => {
            let cfg = read_config(run)?;
            let opts = cfg.observation.env_options(&cfg.env);
            let which = if args.best { Which::Best } else { Which::Final };
            let dir = run_weights::folder(run, which).map_err(|e| bad_input(e.to_string()))?;
            (dir.join("actor.dcw"), cfg.env, opts)
        }
        (None, Some(policy)) => (
            policy.clone(),
            args.env.clone().expect("clap requires --env"),
            EnvOptions::default(),
        ),
        (None, None) => unreachable!("clap requires --run or --policy"),
    };
    let blob = load_blob(&blob_path)?;
    let mut actor = Actor::from_blob(&blob).map_err(|e| {
        bad_input(format!(
            "{} is not a valid dembpo policy: {e}",
            blob_path.display()
        ))
    })?;
    let mut env = env_for(&env_id, actor.state_dim(), opts)?;
    if env.spec().act_dim != actor.action_dim() {
        return Err(bad_input(format!(
            "the policy outputs {} action values, {env_id} takes {}",
            actor.action_dim(),
            env.spec().act_dim
        )));
    }
    let mut trajectory = match &args.trajectory {
        Some(path) => Some(Trajectory::create(
            path,
            actor.state_dim(),
            actor.action_dim(),
        )?),
        None => None,
    };
    // The draws of --stochastic: their own stream of the evaluation seed.
    let mut rng = args
        .stochastic
        .then(|| rng_stream(args.seed.wrapping_add(EVAL_SEED_OFFSET), Stream::Policy));
    let episodes = run_episodes(
        &mut actor,
        env.as_mut(),
        args.episodes,
        args.seed,
        rng.as_mut(),
        trajectory.as_mut(),
    )?;
    if let Some(t) = trajectory {
        t.finish()?;
    }
    if let Some(path) = &args.returns {
        write_returns(path, &episodes)?;
    }
    let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    println!(
        "{env_id}: return {mean:.1} ± {std:.1} over {} {} episodes (policy {} through dembpo-core, {} bytes)",
        returns.len(),
        if args.stochastic {
            "stochastic"
        } else {
            "deterministic"
        },
        blob_path.display(),
        blob.len()
    );
    Ok(())
}
