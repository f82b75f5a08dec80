//! `dembpo train`: trains an agent on an environment and writes a run folder.
//!
//! The configuration is resolved in layers — built-in defaults, `--config FILE`, the explicit
//! flags (`--algo`, `--env`, `--steps`, `--seed`), then each `--set key=value` in order — and
//! written as `config.toml` into the run folder, beside `progress.csv` (one row per episode, with
//! the learner's metrics averaged over the updates since the previous row) and `eval.csv`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use dembpo::rl::config::{self, ConfigError};
use dembpo::rl::run_dir::{RunDir, RunDirError};
use dembpo::rl::train;
use indicatif::{ProgressBar, ProgressStyle};

use super::bad_input;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Algorithm: sac or random (default: sac).
    #[arg(long)]
    pub algo: Option<String>,
    /// Gymnasium id, e.g. Hopper-v5 (see `dembpo env list`; default InvertedPendulum-v5).
    #[arg(long)]
    pub env: Option<String>,
    /// Environment steps (default 100000).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed of every random stream of the run (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// λ schedule of stage 2 (model-based algorithms): decay, constant:C, inverted or none.
    #[arg(long)]
    pub lambda: Option<String>,
    /// Rollout mode (model-based algorithms): forward, bidirectional, adaptive-length or
    /// adaptive-error.
    #[arg(long)]
    pub rollout: Option<String>,
    /// A TOML configuration (e.g. a run folder's config.toml, or one of configs/).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one setting, e.g. --set train.init_steps=1000 --set sac.hidden=[64,64]
    /// (repeatable; applied after the file and the flags).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Run folder (default: runs/<algo>-<env>-s<seed>). Must not hold another run.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar and no start line (for logs and tests).
    #[arg(long)]
    pub quiet: bool,
}

fn config_error(e: ConfigError) -> anyhow::Error {
    bad_input(e.to_string())
}

/// The configuration `args` resolve to: defaults, the model-based preset of the environment,
/// `--config`, the flags, then each `--set`.
pub fn resolve_config(args: &TrainArgs) -> anyhow::Result<config::TrainConfig> {
    if args.steps == Some(0) {
        return Err(bad_input("--steps must be at least 1"));
    }
    // the flags are `--set`s that come before the user's own
    let mut sets = Vec::new();
    if let Some(algo) = &args.algo {
        let algo: config::Algo = algo.parse().map_err(config_error)?;
        sets.push(format!("algo=\"{}\"", algo.name()));
    }
    if let Some(env) = &args.env {
        sets.push(format!("env={}", toml::Value::String(env.clone())));
    }
    if let Some(steps) = args.steps {
        sets.push(format!("steps={steps}"));
    }
    if let Some(seed) = args.seed {
        sets.push(format!("seed={seed}"));
    }
    if let Some(lambda) = &args.lambda {
        dembpo::rl::model_based::Lambda::parse(lambda).map_err(config_error)?;
        sets.push(format!(
            "model_based.lambda={}",
            toml::Value::String(lambda.clone())
        ));
    }
    if let Some(rollout) = &args.rollout {
        dembpo::rl::model_based::RolloutKind::parse(rollout).map_err(config_error)?;
        sets.push(format!(
            "model_based.rollout={}",
            toml::Value::String(rollout.clone())
        ));
    }
    sets.extend(args.sets.iter().cloned());
    let config = match &args.config {
        Some(path) => config::resolve_file(path, &sets),
        None => config::resolve(None, &sets),
    }
    .map_err(config_error)?;
    Ok(config)
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let mut config = resolve_config(&args)?;
    let mut env = dembpo::rl::train::make_config_env(&config)?;
    let spec = env.spec().clone();
    config.resolve_for_env(spec.act_dim);
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "{}-{}-s{}",
            config.algo.name(),
            spec.id,
            config.seed
        ))
    });
    let run = RunDir::create(&out).map_err(|e| match e {
        RunDirError::NotEmpty(_) => bad_input(e.to_string()),
        e => anyhow::Error::new(e),
    })?;
    run.write_config(&config)?;

    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        println!(
            "{} on {}: {} steps, seed {}, GEMM threads {}; run folder {}",
            config.algo.name(),
            spec.id,
            config.steps,
            config.seed,
            config.threads,
            out.display()
        );
        ProgressBar::new(config.steps)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {rate}  eta {eta}  {msg}")
            .expect("static template")
            .with_key(
                "rate",
                |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.0} steps/s", state.per_sec());
                },
            ),
    );
    let summary = train::train(&config, &run, &bar, env.as_mut())
        .with_context(|| format!("training {} on {}", config.algo.name(), spec.id))?;
    let eval = |e: Option<(u64, f64)>| {
        e.map_or("none".to_string(), |(s, r)| format!("{r:.1} at step {s}"))
    };
    println!(
        "{} on {}: {} steps, {} episodes, last eval {}, best eval {}, {:.0} steps/s, replay {:.1} MB; run folder {}",
        config.algo.name(),
        spec.id,
        summary.steps,
        summary.episodes,
        eval(summary.last_eval()),
        eval(summary.best_eval()),
        summary.steps as f64 / summary.seconds.max(1e-9),
        summary.replay_bytes as f64 / 1e6,
        out.display()
    );
    Ok(())
}
