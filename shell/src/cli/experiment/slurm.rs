//! `dembpo experiment … --backend slurm`: the experiment's runs as one Slurm job array.
//!
//! The batch script goes to `<out>/slurm/job.sh` (one array task per run, index
//! `seed × variants + variant`, so adding seeds keeps the indices of the runs there are), Slurm's
//! own output of each task to `<out>/slurm/<job>_<task>.out`, dembpo's to the same
//! `<out>/<variant>/seed<k>.log` the local backend writes, and every submission's job id and
//! array to `<out>/slurm/jobs`. Running the same command again submits only the runs that are
//! neither done nor still in the queue, and once all are done writes the plots and the table.

use std::path::{Path, PathBuf};

use anyhow::Context;
use dembpo::slurm::{self, Sbatch, queue, script};

use super::plan::{
    ExperimentArgs, Plan, PlannedRun, Variant, is_done, log_path, planned_runs, report, study_name,
    train_args,
};
use crate::cli::errors::bad_input;

/// `<out>/slurm/`: the script, the submissions, Slurm's output of each task.
pub fn slurm_dir(out: &Path) -> PathBuf {
    out.join("slurm")
}

fn jobs_file(out: &Path) -> PathBuf {
    slurm_dir(out).join("jobs")
}

/// One submission: the array's job id and its task indices.
#[derive(Debug, Clone)]
pub struct Submission {
    pub job: u64,
    pub tasks: Vec<usize>,
}

/// The submissions recorded in `<out>/slurm/jobs` (none for a local experiment).
pub fn submissions(out: &Path) -> anyhow::Result<Vec<Submission>> {
    let path = jobs_file(out);
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let mut f = l.split_whitespace();
            let job = f.next().and_then(|j| j.parse().ok());
            let tasks = f.next().and_then(slurm::parse_array_spec);
            match (job, tasks) {
                (Some(job), Some(tasks)) => Ok(Submission { job, tasks }),
                _ => Err(bad_input(format!(
                    "{}: {l:?} is not `<job id> <array>`",
                    path.display()
                ))),
            }
        })
        .collect()
}

/// Refuses to run the experiment in `out` locally while tasks of its Slurm arrays are queued or
/// running (two writers in one run folder).
pub fn refuse_if_queued(out: &Path) -> anyhow::Result<()> {
    let subs = submissions(out)?;
    if subs.is_empty() {
        return Ok(());
    }
    let jobs: Vec<u64> = subs.iter().map(|s| s.job).collect();
    let queued = match queue::queued(&jobs) {
        // a folder brought from the cluster to a machine without Slurm
        Err(e @ slurm::SlurmError::Spawn { .. }) => {
            eprintln!(
                "warning: {} was submitted to Slurm, whose queue cannot be read here ({e}); running it here",
                out.display()
            );
            Vec::new()
        }
        q => q?,
    };
    if !queued.is_empty() {
        return Err(bad_input(format!(
            "{} run(s) of the experiment in {} are queued or running on Slurm (job {}); wait for them or scancel them before running it here",
            queued.len(),
            out.display(),
            jobs.iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    Ok(())
}

/// Submits the runs of `plan` that are neither done nor in the queue; with none left to run,
/// writes the plots and the table.
pub fn submit(
    args: &ExperimentArgs,
    sbatch: &Sbatch,
    out: &Path,
    plan: &Plan,
    variants: &[Variant],
) -> anyhow::Result<()> {
    let out = out
        .canonicalize()
        .with_context(|| format!("cannot find {}", out.display()))?;
    let exe = std::env::current_exe()
        .and_then(|e| e.canonicalize())
        .context("cannot find the dembpo executable")?;
    let threads = (sbatch.cpus_per_task as usize).clamp(1, 4);
    let runs = planned_runs(&out, plan);
    let tasks: Vec<script::Task> = runs
        .iter()
        .map(|r: &PlannedRun| {
            let v = variants
                .iter()
                .find(|v| v.label == r.label)
                .expect("the plan's variants are the study's");
            script::Task {
                index: r.index,
                name: r.name(),
                dir: r.dir.clone(),
                log: log_path(&r.dir),
                args: train_args(v, args, r.seed, &r.dir, threads),
            }
        })
        .collect();

    let subs = submissions(&out)?;
    let jobs: Vec<u64> = subs.iter().map(|s| s.job).collect();
    let queued = queue::queued(&jobs)?;
    let done = runs.iter().filter(|r| is_done(&r.dir, plan.steps)).count();
    let waiting: Vec<usize> = runs
        .iter()
        .filter(|r| !is_done(&r.dir, plan.steps))
        .filter(|r| !queued.iter().any(|q| q.task == r.index))
        .map(|r| r.index)
        .collect();
    let study = format!("{} on {}", study_name(plan.study), plan.env);
    if waiting.is_empty() {
        if done == runs.len() {
            println!("{study}: all {done} runs are done; writing the plots and the table");
            return report(&out, plan);
        }
        println!(
            "{study}: nothing to submit; {} run(s) done, {} queued or running (dembpo experiment status {})",
            done,
            runs.len() - done,
            out.display()
        );
        return Ok(());
    }

    let dir = slurm_dir(&out);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let description = format!(
        "dembpo experiment {study}: {} variants × {} seeds × {} steps",
        plan.variants.len(),
        plan.seeds,
        plan.steps
    );
    let text = script::write(&script::JobArray {
        job_name: &format!("dembpo-{}", study_name(plan.study)),
        description: &description,
        exe: &exe,
        slurm_logs: &dir,
        sbatch,
        tasks: &tasks,
    });
    let path = dir.join("job.sh");
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
    let mut array = slurm::array_spec(&waiting);
    let spec = array.clone();
    if let Some(jobs) = args.jobs {
        if jobs == 0 {
            return Err(bad_input("--jobs must be at least 1"));
        }
        // Slurm's own throttle: at most this many tasks of the array at once
        array.push_str(&format!("%{jobs}"));
    }
    let job = queue::submit(&path, &array)?;
    let record = format!("{job} {spec}\n");
    use std::io::Write as _;
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(jobs_file(&out))
        .and_then(|mut f| f.write_all(record.as_bytes()))
        .with_context(|| format!("cannot record job {job} in {}", jobs_file(&out).display()))?;
    println!(
        "{study}: submitted job {job}, array tasks {spec} ({} run(s); {done} of {} already done), {} CPU(s) and {threads} GEMM thread(s) per task; script {}",
        waiting.len(),
        runs.len(),
        sbatch.cpus_per_task,
        path.display()
    );
    println!(
        "follow it with `dembpo experiment status {0}`; once every run is done, `dembpo experiment collect {0}` (or this command again) writes the plots and the table",
        out.display()
    );
    Ok(())
}
