//! `dembpo plot DIR…`: learning curves (PNG) and the results table (Markdown) of runs or
//! experiments, every seed at the `--at` steps (PNG), plus each run's model diagnostics when it
//! has a `model.csv`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use dembpo::report::ReportError;
use dembpo::report::curves::{curves, markdown_table};
use dembpo::report::equal_steps::equal_steps;
use dembpo::report::model_figures::{run_figures, study_episode_ends};
use dembpo::report::plot::{Reference, learning_curves_png};
use dembpo::report::published::{PublishedCurve, published_table};
use dembpo::report::runs::{Until, collect, cut_at};
use dembpo::report::stats::{area_table, reaching_table, statistics_table};
use dembpo::report::strip_plot::equal_steps_png;

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run folders, or folders of runs (an experiment: <dir>/<variant>/<seed>/).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where to write the figures and the table (default: the first DIR).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Figure title.
    #[arg(long, default_value = "evaluation return")]
    pub title: String,
    /// A dashed horizontal reference line, e.g. SAC's asymptote.
    #[arg(long, value_parser = finite_return)]
    pub reference: Option<f64>,
    #[arg(long, default_value = "reference")]
    pub reference_label: String,
    /// A published learning curve to draw beside the runs (dashed, with its band) and quote in
    /// the table, as LABEL=FILE; FILE is a CSV with the columns step,mean,low,high (e.g.
    /// `--published "MBPO (Hopper-v2)=results/published/mbpo-hopper-v2.csv"`). Repeatable.
    #[arg(long, value_name = "LABEL=FILE", value_parser = labelled_file)]
    pub published: Vec<(String, PathBuf)>,
    /// Cut every curve after this env step, or at the last step all runs reached (`common`), so
    /// that the table compares the variants at equal steps.
    #[arg(long, value_name = "STEP|common")]
    pub until: Option<Until>,
    /// Env steps at which the statistics table gives each variant's return (mean and 95 %
    /// bootstrap interval over seeds), e.g. `--at 25000,50000,100000`.
    #[arg(long, value_delimiter = ',', value_name = "STEPS", value_parser = env_step)]
    pub at: Vec<f64>,
    /// Returns for which the statistics table gives the first step the mean curve reaches them
    /// (and how many seeds reach them alone), e.g. `--thresholds 1000,2000,3000`.
    #[arg(long, value_delimiter = ',', value_name = "RETURNS", value_parser = finite_return)]
    pub thresholds: Vec<f64>,
}

/// An env step for `--at`: a finite number ≥ 0.
fn env_step(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err("expected an env step, a number ≥ 0 (e.g. 25000)".into()),
    }
}

/// A `--published` value: a non-empty label, `=`, a file.
fn labelled_file(s: &str) -> Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((label, file)) if !label.trim().is_empty() && !file.is_empty() => {
            Ok((label.trim().to_string(), PathBuf::from(file)))
        }
        _ => Err(
            "expected LABEL=FILE, e.g. \"MBPO paper=results/published/mbpo-hopper-v2.csv\"".into(),
        ),
    }
}

/// A return for `--thresholds`: a finite number.
fn finite_return(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err("expected a return, a finite number (e.g. 1000)".into()),
    }
}

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    let mut groups = collect(&args.dirs)?;
    if let Some(until) = args.until {
        let last = cut_at(&mut groups, until)?;
        println!("curves cut at step {last}");
    }
    let out = args.out.clone().unwrap_or_else(|| args.dirs[0].clone());
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let curves = curves(&groups);
    let published = args
        .published
        .iter()
        .map(|(label, file)| PublishedCurve::read(file, label))
        .collect::<Result<Vec<_>, _>>()?;
    let reference = args.reference.map(|value| Reference {
        value,
        label: args.reference_label.clone(),
    });
    // The tables first: a picture that cannot be drawn never costs the numbers.
    let runs: Vec<&[_]> = groups.values().map(Vec::as_slice).collect();
    let mut table = format!(
        "{}\n{}",
        markdown_table(&curves),
        statistics_table(&curves, &runs, &args.at, &args.thresholds)
    );
    if !args.at.is_empty() {
        table = format!("{table}\n{}", area_table(&curves, &runs, &args.at));
    }
    if !args.thresholds.is_empty() {
        table = format!(
            "{table}\n{}",
            reaching_table(&curves, &runs, &args.thresholds)
        );
    }
    let labelled: Vec<(&str, &[_])> = groups
        .iter()
        .map(|(label, runs)| (label.as_str(), runs.as_slice()))
        .collect();
    if !published.is_empty() {
        table = format!(
            "{table}\n{}",
            published_table(&published, &args.at, &labelled)
        );
    }
    let md = out.join("results.md");
    std::fs::write(&md, &table).with_context(|| format!("cannot write {}", md.display()))?;
    print!("{table}");
    println!("wrote {}", md.display());
    let png = out.join("curves.png");
    drawn(
        &png,
        learning_curves_png(&png, &args.title, &curves, reference.as_ref(), &published),
    )?;
    // Every seed at the `--at` steps that at least one variant reached in full.
    let panels = equal_steps(&labelled, &args.at);
    if !panels.is_empty() {
        let png = out.join("equal-steps.png");
        drawn(
            &png,
            equal_steps_png(&png, &args.title, &panels, &published),
        )?;
    }

    for (label, runs) in &groups {
        for run in runs {
            for (path, picture) in run_figures(&run.dir, label)? {
                drawn(&path, picture)?;
            }
        }
    }
    if let Some((path, picture)) = study_episode_ends(&out, &groups)? {
        drawn(&path, picture)?;
    }
    Ok(())
}

/// Reports a picture: written, or a warning when plotting failed. A font the user named that
/// cannot be used (`DEMBPO_FONT`) is their input, so it stops the command (exit code 2).
fn drawn(path: &std::path::Path, picture: Result<(), ReportError>) -> anyhow::Result<()> {
    match picture {
        Ok(()) => println!("wrote {}", path.display()),
        Err(e @ ReportError::NoFont(_)) => return Err(e.into()),
        Err(e) => eprintln!("warning: {} not drawn: {e}", path.display()),
    }
    Ok(())
}
