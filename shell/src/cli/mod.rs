//! Subcommands and argument definitions.

mod env_cmd;
mod eval;
mod experiment;
mod export;
mod plot;
mod progress_line;
mod train;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "dembpo",
    version,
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
            let env = dembpo::rl::train::make_config_env(&config)?;
            config.resolve_for_env(env.spec().act_dim);
            print!("{}", toml::to_string(&config)?);
            Ok(())
        }
    }
}

/// An error that comes from what the user asked for (exit code 2), as opposed to a failure while
/// doing it (exit code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

pub fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

fn env_input_error(e: &dembpo::env::EnvError) -> bool {
    use dembpo::env::EnvError;
    matches!(
        e,
        EnvError::UnknownId { .. }
            | EnvError::ActionLength { .. }
            | EnvError::ActionNotFinite { .. }
            | EnvError::StateLength { .. }
            | EnvError::StateNotFinite { .. }
            | EnvError::UnsupportedOption { .. }
    )
}

/// Library errors that mean the input was wrong.
fn is_bad_input(err: &anyhow::Error) -> bool {
    use dembpo::env::replay::ReplayError;
    use dembpo::report::ReportError;
    err.chain().any(|e| {
        e.is::<BadInput>()
            || matches!(
                e.downcast_ref::<ReportError>(),
                Some(
                    ReportError::NoRuns(_)
                        | ReportError::Read { .. }
                        | ReportError::Format { .. }
                        | ReportError::NoFont(_)
                )
            )
            || e.downcast_ref().is_some_and(env_input_error)
            || matches!(
                e.downcast_ref::<dembpo::rl::TrainError>(),
                Some(dembpo::rl::TrainError::Config(_))
            )
            || match e.downcast_ref::<ReplayError>() {
                Some(ReplayError::Env(inner)) => env_input_error(inner),
                Some(_) => true, // unreadable, unparsable or misshapen CSV
                None => false,
            }
    })
}

/// The signal that stopped a run after its checkpoint was written, if that is what `err` is.
pub fn interruption(err: &anyhow::Error) -> Option<i32> {
    err.chain()
        .find_map(|e| match e.downcast_ref::<dembpo::rl::TrainError>() {
            Some(dembpo::rl::TrainError::Interrupted { signal, .. }) => Some(*signal),
            _ => None,
        })
}

/// 2 for bad input, 128 + the signal for an interrupted run (130 SIGINT, 143 SIGTERM, 138 SIGUSR1), else 1.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    if let Some(signal) = interruption(err) {
        return u8::try_from(128 + signal).unwrap_or(1);
    }
    if is_bad_input(err) { 2 } else { 1 }
}

/// The error and its causes on one line.
pub fn one_line(err: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in err.chain() {
        let s = cause.to_string();
        if !parts.iter().any(|p| p.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}
