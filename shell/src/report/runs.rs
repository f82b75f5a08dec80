//! Finding run folders and grouping them by variant.
//!
//! A run folder holds `eval.csv` (and `config.toml`). `dembpo plot` takes run folders or folders
//! of them: an experiment folder lays its runs out as `<experiment>/<variant>/<seed>/`, and the
//! variant's folder name is its label; a run given directly is labelled by its folder name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::ReportError;
use super::csv_table::Table;

/// One run's evaluation curve.
#[derive(Clone, Debug)]
pub struct Run {
    pub dir: PathBuf,
    pub steps: Vec<f64>,
    pub returns: Vec<f64>,
}

impl Run {
    pub fn load(dir: &Path) -> Result<Self, ReportError> {
        let path = dir.join("eval.csv");
        let t = Table::read(&path)?;
        let missing = |c: &str| ReportError::Format {
            path: path.display().to_string(),
            what: format!("no column {c}"),
        };
        let steps = t.column("step").ok_or_else(|| missing("step"))?;
        let returns = t
            .column("eval/return")
            .ok_or_else(|| missing("eval/return"))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            steps,
            returns,
        })
    }
}

fn is_run(dir: &Path) -> bool {
    dir.join("eval.csv").is_file()
}

fn subdirs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// Runs under `dirs`, grouped by label (sorted by label, runs sorted by path).
pub fn collect(dirs: &[PathBuf]) -> Result<BTreeMap<String, Vec<Run>>, ReportError> {
    let mut groups: BTreeMap<String, Vec<Run>> = BTreeMap::new();
    for dir in dirs {
        if !dir.is_dir() {
            return Err(ReportError::Read {
                path: dir.display().to_string(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such folder"),
            });
        }
        let before: usize = groups.values().map(Vec::len).sum();
        if is_run(dir) {
            groups.entry(name(dir)).or_default().push(Run::load(dir)?);
        } else {
            for sub in subdirs(dir) {
                if is_run(&sub) {
                    // <dir>/<run>: a folder of single runs, each its own label.
                    groups.entry(name(&sub)).or_default().push(Run::load(&sub)?);
                } else {
                    // <dir>/<variant>/<seed>: an experiment.
                    for run in subdirs(&sub).into_iter().filter(|p| is_run(p)) {
                        groups.entry(name(&sub)).or_default().push(Run::load(&run)?);
                    }
                }
            }
        }
        if groups.values().map(Vec::len).sum::<usize>() == before {
            return Err(ReportError::NoRuns(dir.display().to_string()));
        }
    }
    Ok(groups)
}
