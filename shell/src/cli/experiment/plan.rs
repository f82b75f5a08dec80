//! What an experiment is: its study and variants, its arguments, the plan `<out>/experiment.toml`
//! records, the runs of the plan and the `dembpo train` arguments of each, shared by both
//! backends.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, ValueEnum};
use serde::{Deserialize, Serialize};

use super::backend::BackendArgs;
use crate::cli::errors::bad_input;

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
    /// Seeds per variant (seeds 0..N; more seeds on an experiment already in --out are added).
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Env steps per run. Given a larger budget, an experiment already in --out trains each of
    /// its runs on from where it is.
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
    pub backend: BackendArgs,
}

/// What `<out>/experiment.toml` records, so a second invocation can tell it is the same
/// experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Plan {
    pub(super) study: Study,
    pub(super) env: String,
    pub(super) seeds: u64,
    pub(super) steps: u64,
    pub(super) variants: Vec<String>,
    pub(super) sets: Vec<String>,
}

/// The `dembpo train` arguments (after `train`) of run `seed` of variant `v` in `dir`, the same
/// whichever backend runs it.
pub(super) fn train_args(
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

/// Every variant's configuration resolved as its runs' `dembpo train` will resolve it, so that a
/// bad `--set` is said once, before the plan is written or any run starts.
pub(super) fn check_configurations(
    args: &ExperimentArgs,
    variants: &[Variant],
) -> anyhow::Result<()> {
    #[derive(clap::Parser)]
    struct Train {
        #[command(flatten)]
        args: crate::cli::train::TrainArgs,
    }
    for v in variants {
        let argv = std::iter::once("train".to_string()).chain(train_args(
            v,
            args,
            0,
            Path::new("unused"),
            1,
        ));
        let train = <Train as clap::Parser>::try_parse_from(argv)
            .map_err(|e| bad_input(format!("variant {}: {}", v.label, e.kind())))?;
        crate::cli::train::resolve_config(&train.args)
            .map_err(|e| bad_input(format!("variant {}: {e}", v.label)))?;
    }
    Ok(())
}

/// The learning curves and the results table of the experiment in `out` (as `dembpo plot <out>`).
pub(super) fn report(out: &Path, plan: &Plan) -> anyhow::Result<()> {
    crate::cli::plot::run(crate::cli::plot::PlotArgs {
        dirs: vec![out.to_path_buf()],
        out: Some(out.to_path_buf()),
        title: format!("{}: {}", study_name(plan.study), plan.env),
        reference: None,
        published: Vec::new(),
        reference_label: "reference".into(),
        until: None,
        at: Vec::new(),
        thresholds: Vec::new(),
    })
}

pub(super) fn study_name(study: Study) -> String {
    format!("{study:?}").to_lowercase()
}

/// Logs sit beside the run folder (`seed0.log`), so the folder itself stays the run's own.
pub(super) fn log_path(dir: &Path) -> PathBuf {
    dir.with_extension("log")
}

pub(super) fn check_or_write_plan(out: &Path, plan: &Plan) -> anyhow::Result<()> {
    let path = out.join("experiment.toml");
    if path.is_file() {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let old: Plan = toml::from_str(&text)
            .map_err(|e| bad_input(format!("{} is not an experiment plan: {e}", path.display())))?;
        let same_but_size = Plan {
            seeds: plan.seeds,
            steps: plan.steps,
            ..old.clone()
        } == *plan;
        if same_but_size && plan.seeds < old.seeds {
            return Err(bad_input(format!(
                "{} holds this experiment with {} seeds; seeds can be added (--seeds {} or more) but not taken away; choose another --out for fewer",
                out.display(),
                old.seeds,
                old.seeds
            )));
        }
        if same_but_size && plan.steps < old.steps {
            return Err(bad_input(format!(
                "{} holds this experiment with {} steps per run; the budget can be raised (--steps {} or more) but not lowered; choose another --out for fewer",
                out.display(),
                old.steps,
                old.steps
            )));
        }
        if same_but_size && &old != plan {
            // More seeds or more steps of the same experiment: the runs it has are kept, new
            // seeds are added, and every run trains on to the new budget from where it is.
            std::fs::write(&path, toml::to_string(plan)?)
                .with_context(|| format!("cannot write {}", path.display()))?;
            if plan.seeds > old.seeds {
                eprintln!(
                    "adding seeds {}..{} to the experiment in {}; its {} seed(s) are kept",
                    old.seeds,
                    plan.seeds - 1,
                    out.display(),
                    old.seeds
                );
            }
            if plan.steps > old.steps {
                eprintln!(
                    "raising the experiment in {} from {} to {} steps per run; its runs train on from where they are",
                    out.display(),
                    old.steps,
                    plan.steps
                );
            }
            return Ok(());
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

/// Whether the run in `dir` has finished with a budget of at least `steps` (a run finished at a
/// smaller budget trains on when the experiment's is raised).
pub(super) fn is_done(dir: &Path, steps: u64) -> bool {
    dembpo::rl::run_dir::is_complete(dir)
        && dembpo::rl::budget::read_config(dir).is_ok_and(|c| c.steps >= steps)
}

/// A run of the plan: its array index, variant, seed and folder.
#[derive(Debug, Clone)]
pub struct PlannedRun {
    pub index: usize,
    pub label: String,
    pub seed: u64,
    pub dir: PathBuf,
}

impl PlannedRun {
    pub fn name(&self) -> String {
        format!("{}/seed{}", self.label, self.seed)
    }
}

/// Every run of `plan`, in array order: index `seed × variants + variant`, so that seeds added
/// later get new indices and the runs already there keep theirs.
pub fn planned_runs(out: &Path, plan: &Plan) -> Vec<PlannedRun> {
    let n = plan.variants.len();
    (0..plan.seeds)
        .flat_map(|seed| {
            plan.variants.iter().enumerate().map(move |(i, label)| {
                let dir = out.join(label).join(format!("seed{seed}"));
                PlannedRun {
                    index: usize::try_from(seed).unwrap_or(usize::MAX) * n + i,
                    label: label.clone(),
                    seed,
                    dir,
                }
            })
        })
        .collect()
}
