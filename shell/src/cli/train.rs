//! `dembpo train`: runs an agent on an environment and writes a run folder.
//!
//! For now the only agent is `random` (uniform actions), the baseline every learning curve starts
//! from; SAC and the model-based algorithms plug into the same loop and run folder.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use dembpo::env::make_env;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use super::bad_input;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Uniform random actions within the action bounds.
    Random,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    #[arg(long, value_enum, default_value = "random")]
    pub algo: Algo,
    /// Gymnasium id, e.g. Hopper-v5 (see `dembpo env list`).
    #[arg(long, default_value = "InvertedPendulum-v5")]
    pub env: String,
    /// Environment steps.
    #[arg(long, default_value_t = 5_000)]
    pub steps: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run folder (default: runs/<algo>-<env>-s<seed>). Must not hold another run.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar (for logs and tests).
    #[arg(long)]
    pub quiet: bool,
}

/// The resolved configuration written as `config.toml` into every run folder.
#[derive(Debug, Serialize)]
struct RunConfig<'a> {
    algo: Algo,
    env: &'a str,
    steps: u64,
    seed: u64,
    dembpo_version: &'static str,
}

fn prepare_run_dir(dir: &Path) -> anyhow::Result<()> {
    if dir.exists() {
        let non_empty = fs::read_dir(dir)
            .with_context(|| format!("cannot read {}", dir.display()))?
            .next()
            .is_some();
        if non_empty {
            return Err(bad_input(format!(
                "run folder {} already exists and is not empty; choose another --out or remove it",
                dir.display()
            )));
        }
    }
    fs::create_dir_all(dir).with_context(|| format!("cannot create run folder {}", dir.display()))
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    if args.steps == 0 {
        return Err(bad_input("--steps must be at least 1"));
    }
    let mut env = make_env(&args.env)?;
    let spec = env.spec().clone();
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("{}-{}-s{}", "random", spec.id, args.seed))
    });
    prepare_run_dir(&out)?;
    let config = RunConfig {
        algo: args.algo,
        env: spec.id,
        steps: args.steps,
        seed: args.seed,
        dembpo_version: env!("CARGO_PKG_VERSION"),
    };
    fs::write(out.join("config.toml"), toml::to_string(&config)?)
        .context("cannot write config.toml")?;
    let mut progress = std::io::BufWriter::new(
        fs::File::create(out.join("progress.csv")).context("cannot create progress.csv")?,
    );
    writeln!(
        progress,
        "step,episode,episode/return,episode/length,episode/terminated"
    )?;

    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(args.steps)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {per_sec}  eta {eta}  {msg}")
            .expect("static template"),
    );
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(args.seed);
    let mut obs = vec![0.0; spec.obs_dim];
    let mut action = vec![0.0; spec.act_dim];
    env.reset_into(Some(args.seed), &mut obs)?;
    let (mut episode, mut ep_return, mut ep_len) = (0u64, 0.0f64, 0u64);
    let mut returns = Vec::new();
    let start = Instant::now();
    for step in 1..=args.steps {
        for (a, (lo, hi)) in action
            .iter_mut()
            .zip(spec.action_low.iter().zip(&spec.action_high))
        {
            *a = rng.random_range(*lo..=*hi);
        }
        let info = env.step_into(&action, &mut obs)?;
        ep_return += info.reward;
        ep_len += 1;
        if info.terminated || info.truncated {
            writeln!(
                progress,
                "{step},{episode},{ep_return},{ep_len},{}",
                u8::from(info.terminated)
            )?;
            returns.push(ep_return);
            bar.set_message(format!("episode {episode} return {ep_return:.1}"));
            episode += 1;
            ep_return = 0.0;
            ep_len = 0;
            env.reset_into(None, &mut obs)?;
        }
        if step % 256 == 0 {
            bar.set_position(step);
        }
    }
    bar.finish_and_clear();
    progress.flush()?;
    let mean = if returns.is_empty() {
        f64::NAN
    } else {
        returns.iter().sum::<f64>() / returns.len() as f64
    };
    println!(
        "{} on {}: {} steps, {} episodes, mean episode return {:.2}, {:.0} steps/s; run folder {}",
        "random",
        spec.id,
        args.steps,
        returns.len(),
        mean,
        args.steps as f64 / start.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}
