//! The local backend: the runs of an experiment as child processes on this machine, at most
//! `--jobs` at once, each resumed from its checkpoint when it was interrupted.

use std::collections::VecDeque;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use indicatif::ProgressBar;

use super::plan::{ExperimentArgs, Variant, is_done, log_path, train_args};
use crate::cli::errors::bad_input;

pub(super) struct Job {
    pub(super) label: &'static str,
    pub(super) seed: u64,
    pub(super) dir: PathBuf,
    pub(super) args: Vec<String>,
    /// Continues an interrupted run from its checkpoint.
    pub(super) resume: bool,
}

pub(super) struct Running {
    pub(super) job: Job,
    pub(super) child: Child,
    pub(super) started: Instant,
}

/// Every run of the plan still to do, and how many are done: finished ones are skipped,
/// interrupted ones resume from their newest checkpoint (or start afresh when they had written
/// none).
pub(super) fn plan_jobs(
    args: &ExperimentArgs,
    variants: &[Variant],
    out: &Path,
    threads: usize,
) -> anyhow::Result<(VecDeque<Job>, usize)> {
    let mut queue = VecDeque::new();
    let mut skipped = 0;
    for v in variants {
        for seed in 0..args.seeds {
            let dir = out.join(v.label).join(format!("seed{seed}"));
            if is_done(&dir, args.steps) {
                skipped += 1;
                continue;
            }
            let checkpoints =
                dembpo::checkpoint::list(&dir.join(dembpo::checkpoint::DIR)).unwrap_or_default();
            if let Some((step, _)) = checkpoints.last() {
                let what = if dembpo::rl::run_dir::is_complete(&dir) {
                    "training finished run"
                } else {
                    "resuming interrupted run"
                };
                eprintln!(
                    "{what} {} from its checkpoint at step {step}",
                    dir.display()
                );
                // --steps raises the run's budget when the experiment's was raised
                queue.push_back(Job {
                    label: v.label,
                    seed,
                    args: vec![
                        "train".into(),
                        "--resume".into(),
                        dir.display().to_string(),
                        "--steps".into(),
                        args.steps.to_string(),
                        "--quiet".into(),
                    ],
                    dir,
                    resume: true,
                });
                continue;
            }
            if dembpo::rl::run_dir::is_complete(&dir) {
                // finished below the raised budget, its checkpoints gone: never thrown away
                return Err(bad_input(format!(
                    "{} finished below the experiment's {} steps and holds no checkpoint to train on from; remove it to run it again with the larger budget",
                    dir.display(),
                    args.steps
                )));
            }
            if dir.exists() {
                // never clear a run another process is training (it holds the folder's lock)
                dembpo::rl::run_lock::RunLock::check_free(&dir)
                    .map_err(|e| bad_input(e.to_string()))?;
                std::fs::remove_dir_all(&dir)
                    .with_context(|| format!("cannot clear interrupted run {}", dir.display()))?;
                eprintln!("restarting interrupted run {}", dir.display());
            }
            let mut a: Vec<String> = vec!["train".into()];
            a.extend(train_args(v, args, seed, &dir, threads));
            queue.push_back(Job {
                label: v.label,
                seed,
                dir,
                args: a,
                resume: false,
            });
        }
    }
    Ok((queue, skipped))
}

/// How the runs of an invocation ended: the failed ones, the interrupted ones, and whether a
/// signal stopped the runner (with the runs it then did not start).
pub(super) struct Ended {
    pub(super) failures: Vec<String>,
    pub(super) interrupted: Vec<(String, Interruption)>,
    pub(super) stopped: bool,
    pub(super) not_started: usize,
}

impl Ended {
    /// An error naming the failed runs, or the interrupted ones; `Ok` when every run finished.
    pub(super) fn into_result(self) -> anyhow::Result<()> {
        if !self.failures.is_empty() {
            anyhow::bail!(
                "{} run(s) failed: {}; run the same command again to retry them",
                self.failures.len(),
                self.failures.join(", ")
            );
        }
        if !self.stopped && self.interrupted.is_empty() {
            return Ok(());
        }
        let names = |kind: Interruption| {
            self.interrupted
                .iter()
                .filter(|(_, how)| *how == kind)
                .map(|(name, _)| name.as_str())
                .collect::<Vec<_>>()
        };
        let (kept, fresh) = (
            names(Interruption::Checkpointed),
            names(Interruption::BeforeHandlers),
        );
        let mut parts = Vec::new();
        if !kept.is_empty() || fresh.is_empty() {
            parts.push(format!(
                "{} run(s) stopped at their checkpoints ({})",
                kept.len(),
                kept.join(", ")
            ));
        }
        if !fresh.is_empty() {
            parts.push(format!(
                "{} stopped while starting, to start afresh ({})",
                fresh.len(),
                fresh.join(", ")
            ));
        }
        parts.push(format!("{} not started", self.not_started));
        anyhow::bail!(
            "interrupted: {}; run the same command again to resume",
            parts.join(", ")
        )
    }
}

/// Runs the queue, `jobs` at once, each a child `dembpo train` writing its log beside its run.
/// Ctrl-C reaches the runs too (one process group): each writes its checkpoint and exits, while
/// the runner starts nothing new and waits for them.
pub(super) fn run_jobs(
    mut queue: VecDeque<Job>,
    jobs: usize,
    bar: &ProgressBar,
) -> anyhow::Result<Ended> {
    let exe = std::env::current_exe().context("cannot find the dembpo executable")?;
    let mut running: Vec<Running> = Vec::new();
    let mut ended = Ended {
        failures: Vec::new(),
        interrupted: Vec::new(),
        stopped: false,
        not_started: 0,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let mut announced = false;
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())
            .context("cannot install the signal handlers")?;
    }
    while (!queue.is_empty() && !stop.load(Ordering::Relaxed)) || !running.is_empty() {
        while running.len() < jobs && !stop.load(Ordering::Relaxed) {
            let Some(job) = queue.pop_front() else { break };
            running.push(start(&exe, job)?);
        }
        bar.set_message(
            running
                .iter()
                .map(|r| format!("{}/seed{}", r.job.label, r.job.seed))
                .collect::<Vec<_>>()
                .join(" "),
        );
        std::thread::sleep(Duration::from_millis(200));
        if stop.load(Ordering::Relaxed) && !announced {
            announced = true;
            // ⚠ The runs are in process groups of their own (`start`), so neither a Ctrl-C at
            // the terminal nor a `kill` of this process reaches them: each gets exactly one
            // SIGTERM from here, which makes it checkpoint and stop (a second would stop it at
            // once, without its checkpoint).
            for r in &running {
                if let Ok(pid) = i32::try_from(r.child.id()) {
                    // SAFETY: kill only sends a signal, to a child this runner started and has
                    // not reaped (so the pid cannot have been reused).
                    unsafe { libc::kill(pid, libc::SIGTERM) };
                }
            }
            say(
                bar,
                format!(
                    "stopping: no new run starts; waiting for {} running run(s) to write their checkpoints",
                    running.len()
                ),
            );
        }
        let mut i = 0;
        while i < running.len() {
            if let Some(status) = running[i].child.try_wait()? {
                finished(running.swap_remove(i), status, bar, &mut ended);
                bar.inc(1);
            } else {
                i += 1;
            }
        }
    }
    ended.stopped = stop.load(Ordering::Relaxed);
    ended.not_started = queue.len();
    Ok(ended)
}

/// Starts `job` as a child process; a resumed run appends to its log.
pub(super) fn start(exe: &Path, job: Job) -> anyhow::Result<Running> {
    std::fs::create_dir_all(job.dir.parent().expect("run dirs have a parent"))?;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(job.resume)
        .truncate(!job.resume)
        .open(log_path(&job.dir))
        .context("cannot create the run's log")?;
    let child = Command::new(exe)
        .args(&job.args)
        // its own process group: only the runner signals it (see `run_jobs`' stop)
        .process_group(0)
        .stdin(Stdio::null())
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log))
        .spawn()
        .with_context(|| format!("cannot start {}", exe.display()))?;
    Ok(Running {
        job,
        child,
        started: Instant::now(),
    })
}

/// Records how run `r` ended with `status`: done (the run has written its completion marker),
/// interrupted (not a failure) or failed.
pub(super) fn finished(
    r: Running,
    status: std::process::ExitStatus,
    bar: &ProgressBar,
    ended: &mut Ended,
) {
    let name = format!("{}/seed{}", r.job.label, r.job.seed);
    let secs = r.started.elapsed().as_secs();
    if status.success() {
        say(
            bar,
            format!(
                "done {name} in {}m{:02}s{}",
                secs / 60,
                secs % 60,
                last_eval(&r.job.dir)
            ),
        );
    } else if let Some(how) = interruption(status) {
        // Stopped by SIGINT or SIGTERM: not a failure.
        let whereto = match how {
            Interruption::Checkpointed => format!(
                "its checkpoint is in {}",
                r.job.dir.join(dembpo::checkpoint::DIR).display()
            ),
            Interruption::BeforeHandlers => {
                "it was still starting, so it will start afresh".to_string()
            }
        };
        say(bar, format!("interrupted {name}; {whereto}"));
        ended.interrupted.push((name, how));
    } else {
        say(
            bar,
            format!(
                "FAILED {name} ({status}); see {}",
                log_path(&r.job.dir).display()
            ),
        );
        ended.failures.push(name);
    }
}

/// A line above the progress bar, or on stderr when there is no bar to draw (not a terminal), so
/// a log of the experiment still says which run finished, failed or was interrupted.
pub(super) fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// How a run that Ctrl-C (or SIGTERM) stopped ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Interruption {
    /// Its handler ran: it wrote a checkpoint and exited with 130 or 143.
    Checkpointed,
    /// The signal came before its handlers were installed (a run that was just started), so the
    /// signal's default action ended it; it has no checkpoint and is started again.
    BeforeHandlers,
}

/// `Some` when `status` is a run stopped by SIGINT or SIGTERM rather than a failure.
pub(super) fn interruption(status: std::process::ExitStatus) -> Option<Interruption> {
    match (status.code(), status.signal()) {
        (Some(130 | 143), _) => Some(Interruption::Checkpointed),
        (None, Some(signal_hook::consts::SIGINT | signal_hook::consts::SIGTERM)) => {
            Some(Interruption::BeforeHandlers)
        }
        _ => None,
    }
}

pub(super) fn last_eval(dir: &Path) -> String {
    dembpo::report::runs::Run::load(dir)
        .ok()
        .and_then(|r| r.returns.last().copied().zip(r.steps.last().copied()))
        .map(|(ret, step)| format!(", last eval {ret:.1} at step {step}"))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::ExitStatus;

    #[test]
    fn a_run_stopped_by_a_signal_is_an_interruption_not_a_failure() {
        // wait(2) statuses: exit code in bits 8..16, terminating signal in bits 0..7
        let exited = |code: i32| ExitStatus::from_raw(code << 8);
        let killed = ExitStatus::from_raw;
        assert_eq!(interruption(exited(130)), Some(Interruption::Checkpointed));
        assert_eq!(interruption(exited(143)), Some(Interruption::Checkpointed));
        assert_eq!(
            interruption(killed(signal_hook::consts::SIGINT)),
            Some(Interruption::BeforeHandlers)
        );
        assert_eq!(
            interruption(killed(signal_hook::consts::SIGTERM)),
            Some(Interruption::BeforeHandlers)
        );
        assert_eq!(interruption(exited(0)), None);
        assert_eq!(interruption(exited(1)), None);
        assert_eq!(interruption(exited(101)), None);
        assert_eq!(interruption(killed(signal_hook::consts::SIGKILL)), None);
        assert_eq!(interruption(killed(signal_hook::consts::SIGSEGV)), None);
    }
}
