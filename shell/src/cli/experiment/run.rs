//! `dembpo experiment`: checks the arguments, records or checks the plan, and hands the runs to
//! the backend (here, or a Slurm job array); the plots and the table come last.

use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};

use super::local::{plan_jobs, run_jobs};
use super::plan::{
    ExperimentArgs, Plan, Variant, check_configurations, check_or_write_plan, report, study_name,
};
use super::slurm;
use crate::cli::errors::bad_input;

pub(super) fn available_cores() -> usize {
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
    // every run's `dembpo train` would refuse a bad DEMBPO_GEMM_KERNEL: say so once, first
    dembpo::nn::backend::KernelKind::chosen().map_err(|e| bad_input(e.to_string()))?;
    let variants = selected_variants(&args)?;
    check_configurations(&args, &variants)?;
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
    let (queue, skipped) = plan_jobs(&args, &variants, &out, threads)?;
    let total = queue.len() + skipped;
    println!(
        "{study_name} on {}: {} variants × {} seeds = {total} runs ({skipped} already done), {jobs} at once, {threads} GEMM thread(s) each; folder {}",
        args.env,
        variants.len(),
        args.seeds,
        out.display()
    );
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} runs  {elapsed_precise}  {msg}")
            .expect("static template"),
    );
    bar.set_position(skipped as u64);
    let ended = run_jobs(queue, jobs, &bar)?;
    bar.finish_and_clear();
    ended.into_result()?;
    report(&out, &plan)
}

/// The study's variants that `--only` keeps (all without it); an unknown label is bad input.
pub(super) fn selected_variants(args: &ExperimentArgs) -> anyhow::Result<Vec<Variant>> {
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
    Ok(all
        .into_iter()
        .filter(|v| args.only.is_empty() || args.only.iter().any(|o| o == v.label))
        .collect())
}
