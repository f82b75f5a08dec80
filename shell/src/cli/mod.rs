//! Subcommands and argument definitions.

mod bar;
mod env_cmd;
mod errors;
mod eval;
mod experiment;
mod export;
mod plot;
mod progress_line;
mod train;

use clap::{Parser, Subcommand};

pub use errors::{exit_code, interruption, one_line};

#[derive(Debug, Parser)]
#[command(
    name = "dembpo",
    version = concat!(env!("CARGO_PKG_VERSION"), " (commit ", env!("DEMBPO_GIT_COMMIT"), ")"),
    about = "DEMBPO model-based RL on MuJoCo: train, evaluate, export"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Inspect, replay and benchmark the MuJoCo environments.
    Env {
        #[command(subcommand)]
        command: env_cmd::EnvCommand,
    },
    /// Train an agent and write a run folder.
    Train(train::TrainArgs),
    /// Learning curves (PNG) and a results table (Markdown) from run or experiment folders.
    Plot(plot::PlotArgs),
    /// Run one of the paper's studies (many seeds and variants, resumable; here or on Slurm) and
    /// plot it; `experiment status DIR` and `experiment collect DIR` look at one.
    Experiment(experiment::ExperimentCommand),
    /// Evaluate a trained policy through dembpo-core's inference (deterministic, mean ± std).
    Eval(eval::EvalArgs),
    /// A run's networks out: core weight format (.dcw), safetensors, const C arrays for
    /// firmware, and their flash and RAM sizes.
    Export(export::ExportArgs),
    /// Inspect configurations.
    Config {
        #[command(subcommand)]
        command: ConfigCommand,
    },
}

#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Print the configuration `dembpo train` would run with these arguments (as TOML; feed it
    /// back with --config).
    Show(train::TrainArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Env { command } => env_cmd::run(command),
        Command::Train(args) => train::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Experiment(args) => experiment::run_command(args),
        Command::Eval(args) => eval::eval(args),
        Command::Export(args) => export::export(args),
        Command::Config {
            command: ConfigCommand::Show(args),
        } => {
            let mut config = train::resolve_config(&args)?;
            let env = config.make_env()?;
            config.resolve_for_env(env.spec().act_dim);
            print!("{}", toml::to_string(&config)?);
            Ok(())
        }
    }
}
