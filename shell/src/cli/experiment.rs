//! `dembpo experiment compare|ablation|weighting`: the paper's three studies as many training
//! runs, each its own process and run folder `<out>/<variant>/seed<k>/`, at most `--jobs` at
//! once (or, with `--backend slurm`, one Slurm job array: see `slurm.rs`). A run that finished
//! has written `.complete`; running the same command again skips
//! those, resumes interrupted ones from their newest checkpoint (a run stopped by Ctrl-C writes
//! one) and starts missing ones, so an interrupted experiment picks up
//! where it stopped. At the end the learning curves and the results table are written into
//! `<out>/` (as `dembpo plot <out>` would).

use std::collections::VecDeque;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::bad_input;

mod slurm;
mod status;

pub use status::{ExperimentCommand, run_command};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Study {
    /// dembpo, mbpo, bmpo, usbpo and sac.
    Compare,
    /// none (mbpo), without the bias/shift constraint, without bidirectional rollouts, and all.
    Ablation,
    /// λ decay, constant 0.5 and inverted.
    Weighting,
}

/// One variant of a study: its label (folder name) and the `dembpo train` arguments that make it.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    pub label: &'static str,
    pub args: &'static [&'static str],
}

impl Study {
    pub fn variants(self) -> Vec<Variant> {
        let v = |label, args| Variant { label, args };
        match self {
            Study::Compare => vec![
                v("dembpo", &["--algo", "dembpo"]),
                v("mbpo", &["--algo", "mbpo"]),
                v("bmpo", &["--algo", "bmpo"]),
                v("usbpo", &["--algo", "usbpo"]),
                v("sac", &["--algo", "sac"]),
            ],
            Study::Ablation => vec![
                v("mbpo", &["--algo", "mbpo"]),
                v("dembpo-no-constraint", &["--algo", "dembpo-no-constraint"]),
                v("dembpo-forward-only", &["--algo", "dembpo-forward-only"]),
                v("dembpo", &["--algo", "dembpo"]),
            ],
            Study::Weighting => vec![
                v("decay", &["--algo", "dembpo", "--lambda", "decay"]),
                v(
                    "constant-0.5",
                    &["--algo", "dembpo", "--lambda", "constant:0.5"],
                ),
                v("inverted", &["--algo", "dembpo", "--lambda", "inverted"]),
            ],
        }
    }
}

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    pub study: Study,
    /// Gymnasium id.
    #[arg(long, default_value = "InvertedPendulum-v5")]
    pub env: String,
    /// Seeds per variant (seeds 0..N).
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Env steps per run.
    #[arg(long)]
    pub steps: u64,
    /// Runs at once (default: the number of cores). Each run gets cores/jobs GEMM threads.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Experiment folder (default: runs/<study>-<env>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only these variants (comma-separated labels).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Extra `--set key=value` for every run (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    #[command(flatten)]
    pub backend: slurm::BackendArgs,
}

/// What `<out>/experiment.toml` records, so a second invocation can tell it is the same
/// experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Plan {
    study: Study,
    env: String,
    seeds: u64,
    steps: u64,
    variants: Vec<String>,
    sets: Vec<String>,
}

struct Job {
    label: &'static str,
    seed: u64,
    dir: PathBuf,
    args: Vec<String>,
    /// Continues an interrupted run from its checkpoint.
    resume: bool,
}

struct Running {
    job: Job,
    child: Child,
    started: Instant,
}

fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get())
}

pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    if args.steps == 0 {
        return Err(bad_input("--steps must be at least 1"));
    }
    if args.seeds == 0 {
        return Err(bad_input("--seeds must be at least 1"));
    }
    dembpo::env::canonical_id(&args.env)?;
    let all = args.study.variants();
    for o in &args.only {
        if !all.iter().any(|v| v.label == o) {
            let labels: Vec<&str> = all.iter().map(|v| v.label).collect();
            return Err(bad_input(format!(
                "--only {o}: no such variant in {:?}; valid: {}",
                args.study,
                labels.join(", ")
            )));
        }
    }
    let variants: Vec<Variant> = all
        .into_iter()
        .filter(|v| args.only.is_empty() || args.only.iter().any(|o| o == v.label))
        .collect();
    let cores = available_cores();
    let jobs = args.jobs.unwrap_or(cores);
    if jobs == 0 {
        return Err(bad_input("--jobs must be at least 1"));
    }
    let threads = (cores / jobs).clamp(1, 4);
    let study_name = study_name(args.study);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{study_name}-{}", args.env)));
    let plan = Plan {
        study: args.study,
        env: args.env.clone(),
        seeds: args.seeds,
        steps: args.steps,
        variants: variants.iter().map(|v| v.label.to_string()).collect(),
        sets: args.sets.clone(),
    };
    check_or_write_plan(&out, &plan)?;
    if let Some(sbatch) = args.backend.slurm()? {
        return slurm::submit(&args, &sbatch, &out, &plan, &variants);
    }
    slurm::refuse_if_queued(&out)?;

    // Every run of the plan; finished ones are skipped, interrupted ones resume from their
    // newest checkpoint (or start afresh when they had written none).
    let mut queue = VecDeque::new();
    let mut skipped = 0;
    for v in &variants {
        for seed in 0..args.seeds {
            let dir = out.join(v.label).join(format!("seed{seed}"));
            if dembpo::rl::run_dir::is_complete(&dir) {
                skipped += 1;
                continue;
            }
            let checkpoints =
                dembpo::checkpoint::list(&dir.join(dembpo::checkpoint::DIR)).unwrap_or_default();
            if let Some((step, _)) = checkpoints.last() {
                eprintln!(
                    "resuming interrupted run {} from its checkpoint at step {step}",
                    dir.display()
                );
                queue.push_back(Job {
                    label: v.label,
                    seed,
                    args: vec![
                        "train".into(),
                        "--resume".into(),
                        dir.display().to_string(),
                        "--quiet".into(),
                    ],
                    dir,
                    resume: true,
                });
                continue;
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
            a.extend(train_args(v, &args, seed, &dir, threads));
            queue.push_back(Job {
                label: v.label,
                seed,
                dir,
                args: a,
                resume: false,
            });
        }
    }
    let total = queue.len() + skipped;
    println!(
        "{study_name} on {}: {} variants × {} seeds = {total} runs ({skipped} already done), {jobs} at once, {threads} GEMM thread(s) each; folder {}",
        args.env,
        variants.len(),
        args.seeds,
        out.display()
    );
    let exe = std::env::current_exe().context("cannot find the dembpo executable")?;
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} runs  {elapsed_precise}  {msg}")
            .expect("static template"),
    );
    bar.set_position(skipped as u64);
    let mut running: Vec<Running> = Vec::new();
    let mut failures = Vec::new();
    let mut interrupted = Vec::new();
    // Ctrl-C reaches the runs too (one process group): each writes its checkpoint and exits, while
    // the runner starts nothing new, waits for them, and says which ones to resume.
    let stop = Arc::new(AtomicBool::new(false));
    let mut announced = false;
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())
            .context("cannot install the signal handlers")?;
    }
    while (!queue.is_empty() && !stop.load(Ordering::Relaxed)) || !running.is_empty() {
        while running.len() < jobs && !stop.load(Ordering::Relaxed) {
            let Some(job) = queue.pop_front() else { break };
            std::fs::create_dir_all(job.dir.parent().expect("run dirs have a parent"))?;
            // a resumed run appends to its log
            let log = std::fs::OpenOptions::new()
                .create(true)
                .write(true)
                .append(job.resume)
                .truncate(!job.resume)
                .open(log_path(&job.dir))
                .context("cannot create the run's log")?;
            let child = Command::new(&exe)
                .args(&job.args)
                .stdout(Stdio::from(log.try_clone()?))
                .stderr(Stdio::from(log))
                .spawn()
                .with_context(|| format!("cannot start {}", exe.display()))?;
            running.push(Running {
                job,
                child,
                started: Instant::now(),
            });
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
            say(
                &bar,
                format!(
                    "stopping: no new run starts; waiting for {} running run(s) to write their checkpoints",
                    running.len()
                ),
            );
        }
        let mut i = 0;
        while i < running.len() {
            if let Some(status) = running[i].child.try_wait()? {
                let r = running.swap_remove(i);
                let secs = r.started.elapsed().as_secs();
                if status.success() {
                    // (the run has written its completion marker)
                    say(
                        &bar,
                        format!(
                            "done {}/seed{} in {}m{:02}s{}",
                            r.job.label,
                            r.job.seed,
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
                    say(
                        &bar,
                        format!("interrupted {}/seed{}; {whereto}", r.job.label, r.job.seed),
                    );
                    interrupted.push((format!("{}/seed{}", r.job.label, r.job.seed), how));
                } else {
                    say(
                        &bar,
                        format!(
                            "FAILED {}/seed{} ({status}); see {}",
                            r.job.label,
                            r.job.seed,
                            log_path(&r.job.dir).display()
                        ),
                    );
                    failures.push(format!("{}/seed{}", r.job.label, r.job.seed));
                }
                bar.inc(1);
            } else {
                i += 1;
            }
        }
    }
    bar.finish_and_clear();
    if !failures.is_empty() {
        anyhow::bail!(
            "{} run(s) failed: {}; run the same command again to retry them",
            failures.len(),
            failures.join(", ")
        );
    }
    if stop.load(Ordering::Relaxed) || !interrupted.is_empty() {
        let names = |kind: Interruption| {
            interrupted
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
        parts.push(format!("{} not started", queue.len()));
        anyhow::bail!(
            "interrupted: {}; run the same command again to resume",
            parts.join(", ")
        );
    }
    report(&out, &plan)
}

/// The `dembpo train` arguments (after `train`) of run `seed` of variant `v` in `dir`, the same
/// whichever backend runs it.
fn train_args(
    v: &Variant,
    args: &ExperimentArgs,
    seed: u64,
    dir: &Path,
    threads: usize,
) -> Vec<String> {
    let mut a: Vec<String> = v.args.iter().map(|s| s.to_string()).collect();
    a.extend([
        "--env".into(),
        args.env.clone(),
        "--steps".into(),
        args.steps.to_string(),
        "--seed".into(),
        seed.to_string(),
        "--quiet".into(),
        "--out".into(),
        dir.display().to_string(),
        "--set".into(),
        format!("threads={threads}"),
    ]);
    for s in &args.sets {
        a.extend(["--set".into(), s.clone()]);
    }
    a
}

/// The learning curves and the results table of the experiment in `out` (as `dembpo plot <out>`).
fn report(out: &Path, plan: &Plan) -> anyhow::Result<()> {
    super::plot::run(super::plot::PlotArgs {
        dirs: vec![out.to_path_buf()],
        out: Some(out.to_path_buf()),
        title: format!("{}: {}", study_name(plan.study), plan.env),
        reference: None,
        reference_label: "reference".into(),
        until: None,
    })
}

fn study_name(study: Study) -> String {
    format!("{study:?}").to_lowercase()
}

/// A line above the progress bar, or on stderr when there is no bar to draw (not a terminal), so
/// a log of the experiment still says which run finished, failed or was interrupted.
fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// How a run that Ctrl-C (or SIGTERM) stopped ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Interruption {
    /// Its handler ran: it wrote a checkpoint and exited with 130 or 143.
    Checkpointed,
    /// The signal came before its handlers were installed (a run that was just started), so the
    /// signal's default action ended it; it has no checkpoint and is started again.
    BeforeHandlers,
}

/// `Some` when `status` is a run stopped by SIGINT or SIGTERM rather than a failure.
fn interruption(status: std::process::ExitStatus) -> Option<Interruption> {
    match (status.code(), status.signal()) {
        (Some(130 | 143), _) => Some(Interruption::Checkpointed),
        (None, Some(signal_hook::consts::SIGINT | signal_hook::consts::SIGTERM)) => {
            Some(Interruption::BeforeHandlers)
        }
        _ => None,
    }
}

/// Logs sit beside the run folder (`seed0.log`), so the folder itself stays the run's own.
fn log_path(dir: &Path) -> PathBuf {
    dir.with_extension("log")
}

fn last_eval(dir: &Path) -> String {
    dembpo::report::runs::Run::load(dir)
        .ok()
        .and_then(|r| r.returns.last().copied().zip(r.steps.last().copied()))
        .map(|(ret, step)| format!(", last eval {ret:.1} at step {step}"))
        .unwrap_or_default()
}

fn check_or_write_plan(out: &Path, plan: &Plan) -> anyhow::Result<()> {
    let path = out.join("experiment.toml");
    if path.is_file() {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let old: Plan = toml::from_str(&text)
            .map_err(|e| bad_input(format!("{} is not an experiment plan: {e}", path.display())))?;
        let same_but_seeds = Plan {
            seeds: plan.seeds,
            ..old.clone()
        } == *plan;
        if same_but_seeds && plan.seeds > old.seeds {
            // More seeds of the same experiment: the runs it has are kept, the new seeds are added.
            std::fs::write(&path, toml::to_string(plan)?)
                .with_context(|| format!("cannot write {}", path.display()))?;
            eprintln!(
                "adding seeds {}..{} to the experiment in {}; its {} seed(s) are kept",
                old.seeds,
                plan.seeds - 1,
                out.display(),
                old.seeds
            );
            return Ok(());
        }
        if same_but_seeds && plan.seeds < old.seeds {
            return Err(bad_input(format!(
                "{} holds this experiment with {} seeds; seeds can be added (--seeds {} or more) but not taken away; choose another --out for fewer",
                out.display(),
                old.seeds,
                old.seeds
            )));
        }
        if &old != plan {
            return Err(bad_input(format!(
                "{} holds a different experiment ({:?} on {}, {} seeds × {} steps, variants {}); choose another --out",
                out.display(),
                old.study,
                old.env,
                old.seeds,
                old.steps,
                old.variants.join(",")
            )));
        }
        return Ok(());
    }
    if out.exists() && std::fs::read_dir(out)?.next().is_some() {
        return Err(bad_input(format!(
            "{} exists and is not an experiment folder; choose another --out",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(&path, toml::to_string(plan)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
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
