//! `dembpo experiment status DIR` and `dembpo experiment collect DIR`, for experiments of either
//! backend: what each run is doing (from Slurm's queue when the experiment was submitted there,
//! and from the run folders and their logs), and the plots and table once every run is done.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::Context;
use clap::{Args, Subcommand};
use dembpo::rl::{run_dir, run_lock};
use dembpo::slurm::queue::{self, Queued};

use super::plan::{
    ExperimentArgs, Plan, PlannedRun, is_done, log_path, planned_runs, report, study_name,
};
use super::slurm::{self as backend, Submission};
use super::time_left::time_left;
use crate::cli::errors::bad_input;

/// `dembpo experiment`: run a study (`<STUDY> --steps N …`), or look at one (`status DIR`,
/// `collect DIR`). Written out rather than derived because clap's derive cannot make an
/// optional flattened group of a struct that itself flattens one (the backend's flags).
#[derive(Debug)]
pub enum ExperimentCommand {
    Run(Box<ExperimentArgs>),
    Look(Action),
}

#[derive(Debug, Subcommand)]
pub enum Action {
    /// Each run's state (pending, running, done, failed, interrupted), its Slurm job, its newest
    /// step, the time it still needs at its recent pace, and its last evaluation.
    Status {
        /// The experiment folder (its --out).
        dir: PathBuf,
    },
    /// Write the learning curves (curves.png) and the results table (results.md) once every run
    /// is done.
    Collect {
        /// The experiment folder (its --out).
        dir: PathBuf,
    },
}

impl clap::FromArgMatches for ExperimentCommand {
    fn from_arg_matches(m: &clap::ArgMatches) -> Result<Self, clap::Error> {
        if m.subcommand_name().is_some() {
            Action::from_arg_matches(m).map(Self::Look)
        } else {
            ExperimentArgs::from_arg_matches(m).map(|a| Self::Run(Box::new(a)))
        }
    }
    fn update_from_arg_matches(&mut self, m: &clap::ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

impl Args for ExperimentCommand {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        let cmd = ExperimentArgs::augment_args(cmd);
        Action::augment_subcommands(cmd)
            .args_conflicts_with_subcommands(true)
            .subcommand_negates_reqs(true)
    }
    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

pub fn run_command(cmd: ExperimentCommand) -> anyhow::Result<()> {
    match cmd {
        ExperimentCommand::Look(Action::Status { dir }) => status(&dir),
        ExperimentCommand::Look(Action::Collect { dir }) => collect(&dir),
        ExperimentCommand::Run(args) => super::run::run(*args),
    }
}

fn read_plan(dir: &Path) -> anyhow::Result<Plan> {
    let path = dir.join("experiment.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        bad_input(format!(
            "{} is not an experiment folder (cannot read {}: {e})",
            dir.display(),
            path.display()
        ))
    })?;
    toml::from_str(&text)
        .map_err(|e| bad_input(format!("{} is not an experiment plan: {e}", path.display())))
}

#[derive(Debug, Clone, PartialEq)]
enum State {
    Pending(String),
    Running,
    Done,
    /// Stopped at a checkpoint by a signal; running the command again continues it.
    Interrupted,
    Failed(String),
    /// Slurm's queue could not be read.
    Unknown,
}

impl State {
    fn word(&self) -> &'static str {
        match self {
            State::Pending(_) => "pending",
            State::Running => "running",
            State::Done => "done",
            State::Interrupted => "interrupted",
            State::Failed(_) => "failed",
            State::Unknown => "unknown",
        }
    }
}

struct RunStatus {
    run: PlannedRun,
    state: State,
    /// `job_task` of the newest submission that holds it.
    job: Option<String>,
}

/// The last line of `path` that `keep` accepts.
fn last_line(path: &Path, keep: impl Fn(&str) -> bool) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines()
        .rev()
        .find(|l| keep(l.trim()))
        .map(|l| l.trim().to_string())
}

/// Whether `line` is dembpo's notice of a run stopped by a signal after writing its checkpoint
/// ([`dembpo::rl::TrainError::Interrupted`]), as the CLI prints it: after the context of the
/// command (`training mbpo on Hopper-v5: interrupted by SIGTERM at step 1500; …`).
fn is_interruption(line: &str) -> bool {
    line.starts_with("interrupted by ") || line.contains(": interrupted by ")
}

/// How a run that is no longer running and not done ended, from its log.
fn ended(dir: &Path) -> State {
    let log = log_path(dir);
    // dembpo's last word: an error, or the interruption notice
    match last_line(&log, |l| !l.is_empty() && !l.starts_with("== ")) {
        Some(l) if is_interruption(&l) => State::Interrupted,
        Some(l) if l.starts_with("error: ") => State::Failed(l),
        _ => State::Failed(format!("it ended without finishing; see {}", log.display())),
    }
}

/// A run of a local experiment, from its folder's lock: a `dembpo train` holds `run.lock` for as
/// long as it runs, and the kernel drops the lock however the process ends. The log alone cannot
/// tell: a run resumed from a checkpoint writes nothing to it until it ends, so the last line of
/// a running run can be the notice of its previous interruption.
fn local_state(dir: &Path) -> State {
    if !dir.exists() {
        return State::Pending("not started".into());
    }
    if !dir.join(run_lock::LOCK_FILE).exists() {
        // `dembpo train` creates the folder and then locks it: one is starting
        return State::Running;
    }
    match run_lock::RunLock::is_held(dir) {
        Ok(true) => State::Running,
        Ok(false) => ended(dir),
        Err(e) => State::Failed(format!("its lock cannot be read: {e}")),
    }
}

/// Why a run that finished is not done: the experiment's budget was raised past its end, and
/// the experiment's next start trains it on. `None` for a run that has not finished.
fn below_budget(dir: &Path, steps: u64) -> Option<String> {
    if !run_dir::is_complete(dir) || run_lock::RunLock::is_held(dir).unwrap_or(false) {
        return None;
    }
    let had = dembpo::rl::budget::read_config(dir).map_or(0, |c| c.steps);
    Some(format!(
        "finished at {had} steps, below the experiment's {steps}; running the experiment again trains it on"
    ))
}

fn statuses(
    runs: &[PlannedRun],
    steps: u64,
    subs: &[Submission],
    queued: Option<&[Queued]>,
) -> Vec<RunStatus> {
    runs.iter()
        .map(|r| {
            let sub = subs.iter().rev().find(|s| s.tasks.contains(&r.index));
            let in_queue = queued.and_then(|q| q.iter().find(|t| t.task == r.index));
            let job = in_queue
                .map(|q| q.id.clone())
                .or_else(|| sub.map(|s| format!("{}_{}", s.job, r.index)));
            // the queue was read first: a run that left it and is not done will not be done
            let below = below_budget(&r.dir, steps);
            let state = if is_done(&r.dir, steps) {
                State::Done
            } else if subs.is_empty() {
                // a local experiment
                below.map_or_else(|| local_state(&r.dir), State::Pending)
            } else if let Some(q) = in_queue {
                if q.is_running() {
                    State::Running
                } else {
                    State::Pending(q.reason.clone())
                }
            } else if let Some(why) = below {
                State::Pending(why)
            } else if queued.is_none() {
                State::Unknown
            } else if sub.is_none() {
                State::Pending("not submitted".into())
            } else if run_lock::RunLock::is_held(&r.dir).unwrap_or(false) {
                // out of the queue, but its process has not let go yet (it is writing its
                // checkpoint, or the queue is behind)
                State::Running
            } else {
                ended(&r.dir)
            };
            RunStatus {
                run: r.clone(),
                state,
                job,
            }
        })
        .collect()
}

/// The newest step a run has logged and its last evaluation. progress.csv has a row per
/// episode, eval.csv one per evaluation and model.csv one per model round, so the step is the
/// newest of their last rows (and of its newest checkpoint): any one alone can lag the others
/// by up to an episode.
fn progress(dir: &Path) -> (Option<u64>, String) {
    let last_step = |file: &str, column: usize| {
        last_line(&dir.join(file), |l| !l.is_empty())
            .and_then(|l| l.split(',').nth(column).and_then(|s| s.parse::<u64>().ok()))
    };
    let run = dembpo::report::runs::Run::load(dir).ok();
    let evaluated = run
        .as_ref()
        .and_then(|r| r.steps.last())
        .filter(|s| s.is_finite() && **s >= 0.0)
        .map(|s| *s as u64);
    let step = [
        last_step("progress.csv", 0),
        last_step("model.csv", 1),
        evaluated,
        newest_checkpoint(dir),
    ]
    .into_iter()
    .flatten()
    .max();
    let eval = run
        .and_then(|r| r.returns.last().copied().zip(r.steps.last().copied()))
        .map_or("-".to_string(), |(ret, s)| format!("{ret:.1} at step {s}"));
    (step, eval)
}

/// The step of a run's newest checkpoint, the one it resumes from.
fn newest_checkpoint(dir: &Path) -> Option<u64> {
    let list = dembpo::checkpoint::list(&dir.join(dembpo::checkpoint::DIR)).ok()?;
    list.last().map(|(step, _)| *step)
}

/// What `status` and `collect` look at.
struct Overview {
    plan: Plan,
    subs: Vec<Submission>,
    runs: Vec<RunStatus>,
    /// Set when Slurm's queue could not be read.
    note: Option<String>,
}

/// The states of every run of the experiment in `dir`.
fn experiment_status(dir: &Path) -> anyhow::Result<Overview> {
    let plan = read_plan(dir)?;
    let subs = backend::submissions(dir)?;
    let jobs: Vec<u64> = subs.iter().map(|s| s.job).collect();
    let (queued, note) = match queue::queued(&jobs) {
        Ok(q) => (Some(q), None),
        Err(e) => (None, Some(format!("Slurm's queue is unavailable: {e}"))),
    };
    let runs = statuses(
        &planned_runs(dir, &plan),
        plan.steps,
        &subs,
        queued.as_deref(),
    );
    Ok(Overview {
        plan,
        subs,
        runs,
        note,
    })
}

fn summary(all: &[RunStatus]) -> String {
    let mut parts = Vec::new();
    for word in [
        "done",
        "running",
        "pending",
        "interrupted",
        "failed",
        "unknown",
    ] {
        let n = all.iter().filter(|s| s.state.word() == word).count();
        if n > 0 || word == "done" {
            parts.push(format!("{n} {word}"));
        }
    }
    parts.join(", ")
}

fn status(dir: &Path) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    let Overview {
        plan,
        subs,
        runs: all,
        note,
    } = experiment_status(dir)?;
    let backend = if subs.is_empty() {
        "local".to_string()
    } else {
        let jobs: Vec<String> = subs.iter().map(|s| s.job.to_string()).collect();
        format!("Slurm job(s) {}", jobs.join(", "))
    };
    // `write!` into a String cannot fail
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{} on {}, {} runs ({backend}): {}",
        study_name(plan.study),
        plan.env,
        all.len(),
        summary(&all)
    );
    if let Some(note) = note {
        let _ = writeln!(o, "note: {note}");
    }
    let width = all
        .iter()
        .map(|s| s.run.name().len())
        .max()
        .unwrap_or(3)
        .max(3);
    let _ = writeln!(
        o,
        "{:width$}  {:11}  {:10}  {:>7}  {:>5}  last evaluation",
        "run", "state", "job", "step", "left"
    );
    let now = SystemTime::now();
    for s in &all {
        let (step, eval) = progress(&s.run.dir);
        let left = match (&s.state, step) {
            (State::Running | State::Interrupted, Some(step)) => {
                time_left(&s.run.dir, step, plan.steps, s.state == State::Running, now)
            }
            _ => "-".to_string(),
        };
        let step = step.map_or("-".to_string(), |s| s.to_string());
        let detail = match &s.state {
            State::Pending(why) if why != "None" => format!("  ({why})"),
            State::Failed(why) => format!("  ({why})"),
            State::Interrupted => newest_checkpoint(&s.run.dir)
                .map(|step| format!("  (resumes from its checkpoint at step {step})"))
                .unwrap_or_default(),
            _ => String::new(),
        };
        let _ = writeln!(
            o,
            "{:width$}  {:11}  {:10}  {:>7}  {left:>5}  {eval}{detail}",
            s.run.name(),
            s.state.word(),
            s.job.as_deref().unwrap_or("-"),
            step
        );
    }
    // a reader that stops early (`| head`) is not an error
    match std::io::Write::write_all(&mut std::io::stdout().lock(), o.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

fn collect(dir: &Path) -> anyhow::Result<()> {
    let Overview {
        plan,
        runs: all,
        note,
        ..
    } = experiment_status(dir)?;
    let not_done: Vec<String> = all
        .iter()
        .filter(|s| s.state != State::Done)
        .map(|s| format!("{} {}", s.run.name(), s.state.word()))
        .collect();
    if !not_done.is_empty() {
        anyhow::bail!(
            "{} of {} runs are not done ({}){}; `dembpo experiment status {}` shows them",
            not_done.len(),
            all.len(),
            not_done.join(", "),
            note.map(|n| format!("; {n}")).unwrap_or_default(),
            dir.display()
        );
    }
    report(dir, &plan).with_context(|| format!("writing the plots of {}", dir.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The notice as `dembpo train` prints it (`main.rs`: the error chain on one line, no
    /// `error:` prefix), so that a requeued or stopped run reads as interrupted, not failed.
    #[test]
    fn the_cli_s_interruption_notice_reads_as_interrupted() {
        let err = anyhow::Error::new(dembpo::rl::TrainError::Interrupted {
            signal: 15,
            step: 1500,
            checkpoint: PathBuf::from("run/checkpoints/step-000000001500.ckpt"),
            run: PathBuf::from("run"),
        })
        .context("training mbpo on InvertedPendulum-v5");
        let line = crate::cli::one_line(&err);
        assert!(is_interruption(&line), "{line}");
        let dir = std::env::temp_dir().join(format!("dembpo-status-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let run = dir.join("seed0");
        std::fs::write(
            log_path(&run),
            format!(
                "== 2026-12-22T03:03:47Z mbpo/seed0: start 1\n{line}\n== dembpo exited with 143\n"
            ),
        )
        .unwrap();
        assert_eq!(ended(&run), State::Interrupted);
        std::fs::write(log_path(&run), "error: training mbpo: the model diverged\n").unwrap();
        assert!(matches!(ended(&run), State::Failed(_)));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A local run reads as running while a process holds its lock, whatever its log's last line
    /// (a resumed run writes nothing until it ends), and by its log once the lock is free.
    #[test]
    fn a_local_run_s_state_follows_its_lock() {
        let dir = std::env::temp_dir().join(format!("dembpo-local-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let run = dir.join("seed0");
        assert_eq!(local_state(&run), State::Pending("not started".into()));
        std::fs::create_dir_all(&run).unwrap();
        // created, not yet locked
        assert_eq!(local_state(&run), State::Running);
        let notice = "training mbpo on Hopper-v5: interrupted by SIGTERM at step 1500; checkpoint run/checkpoints/step-000000001500.ckpt written; continue with: dembpo train --resume run";
        std::fs::write(log_path(&run), format!("{notice}\n")).unwrap();
        let lock = run_lock::RunLock::acquire(&run).unwrap();
        assert_eq!(local_state(&run), State::Running, "a resumed run");
        drop(lock);
        assert_eq!(local_state(&run), State::Interrupted);
        std::fs::write(log_path(&run), "error: training mbpo: the model diverged\n").unwrap();
        assert_eq!(
            local_state(&run),
            State::Failed("error: training mbpo: the model diverged".into())
        );
        std::fs::write(log_path(&run), "").unwrap();
        assert!(
            matches!(local_state(&run), State::Failed(why) if why.starts_with("it ended without finishing")),
            "a run killed without a word"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The step column is the newest of the logs' last rows: an evaluation or a model round
    /// logged after the last episode's row moves it on.
    #[test]
    fn the_step_is_the_newest_logged() {
        let dir = std::env::temp_dir().join(format!("dembpo-step-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(progress(&dir), (None, "-".to_string()));
        std::fs::write(
            dir.join("progress.csv"),
            "step,episode,episode/return\n30,0,18.9\n36775,812,3301.2\n",
        )
        .unwrap();
        assert_eq!(progress(&dir).0, Some(36_775));
        std::fs::write(
            dir.join("eval.csv"),
            "step,eval/return\n36000,1145.0\n37000,3247.2\n",
        )
        .unwrap();
        assert_eq!(
            progress(&dir),
            (Some(37_000), "3247.2 at step 37000".to_string())
        );
        std::fs::write(
            dir.join("model.csv"),
            "round,step,epoch\n128,37000,32\n129,37250,32\n",
        )
        .unwrap();
        assert_eq!(progress(&dir).0, Some(37_250));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A run finished below a raised budget reads as pending, with why; one that has not
    /// finished is left to the other states.
    #[test]
    fn a_run_below_a_raised_budget_is_pending() {
        let dir = std::env::temp_dir().join(format!("dembpo-below-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let config = dembpo::rl::TrainConfig {
            steps: 300,
            ..Default::default()
        };
        std::fs::write(dir.join("config.toml"), toml::to_string(&config).unwrap()).unwrap();
        assert_eq!(below_budget(&dir, 500), None, "not finished");
        std::fs::write(dir.join(run_dir::COMPLETE), "finished at step 300\n").unwrap();
        let why = below_budget(&dir, 500).unwrap();
        assert!(
            why.contains("finished at 300 steps, below the experiment's 500"),
            "{why}"
        );
        assert!(!is_done(&dir, 500) && is_done(&dir, 300));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
