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
    /// A curve with no folder behind it, for the report modules' tests.
    #[cfg(test)]
    pub(crate) fn from_curve(steps: &[f64], returns: &[f64]) -> Self {
        Self {
            dir: PathBuf::new(),
            steps: steps.to_vec(),
            returns: returns.to_vec(),
        }
    }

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

/// Where `dembpo plot --until` cuts every curve, so that variants are compared at equal steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Until {
    /// The last evaluation at or before this env step.
    Step(u64),
    /// The last step every run has reached (the smallest of the runs' last evaluations).
    Common,
}

impl std::str::FromStr for Until {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "common" => Ok(Until::Common),
            _ => s
                .parse()
                .map(Until::Step)
                .map_err(|_| format!("'{s}' is neither an env step (a whole number) nor 'common'")),
        }
    }
}

/// Drops every evaluation after `until` from every run. A run left with no evaluation is an
/// error naming it, since its curve would vanish from the figure without a word.
pub fn cut_at(groups: &mut BTreeMap<String, Vec<Run>>, until: Until) -> Result<f64, ReportError> {
    let last = match until {
        Until::Step(s) => s as f64,
        Until::Common => groups
            .values()
            .flatten()
            .filter_map(|r| r.steps.last().copied())
            .fold(f64::INFINITY, f64::min),
    };
    for run in groups.values_mut().flatten() {
        let keep = run.steps.iter().take_while(|&&s| s <= last).count();
        if keep == 0 {
            return Err(ReportError::Format {
                path: run.dir.join("eval.csv").display().to_string(),
                what: format!("no evaluation at or before step {last}"),
            });
        }
        run.steps.truncate(keep);
        run.returns.truncate(keep);
    }
    Ok(last)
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
            let reason = if dir.is_file() {
                "a file, not a folder: give the run folder that holds it"
            } else {
                "no such folder"
            };
            return Err(ReportError::Read {
                path: dir.display().to_string(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, reason),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn run(name: &str, steps: &[f64]) -> Run {
        Run {
            dir: PathBuf::from(name),
            steps: steps.to_vec(),
            returns: steps.iter().map(|s| s / 10.0).collect(),
        }
    }

    #[test]
    fn cut_at_common_and_at_a_step() {
        let mut g = BTreeMap::new();
        g.insert("a".to_string(), vec![run("a", &[1000.0, 2000.0, 3000.0])]);
        g.insert("b".to_string(), vec![run("b", &[1000.0, 2000.0])]);
        let mut common = g.clone();
        assert_eq!(cut_at(&mut common, Until::Common).unwrap(), 2000.0);
        assert_eq!(common["a"][0].steps, vec![1000.0, 2000.0]);
        assert_eq!(common["a"][0].returns, vec![100.0, 200.0]);
        assert_eq!(common["b"][0].steps, vec![1000.0, 2000.0]);
        let mut at = g.clone();
        cut_at(&mut at, Until::Step(1500)).unwrap();
        assert_eq!(at["a"][0].steps, vec![1000.0]);
        let err = cut_at(&mut g, Until::Step(500)).unwrap_err().to_string();
        assert!(
            err.ends_with("eval.csv: no evaluation at or before step 500"),
            "{err}"
        );
        assert_eq!("common".parse::<Until>(), Ok(Until::Common));
        assert_eq!("7000".parse::<Until>(), Ok(Until::Step(7000)));
        assert!(
            "-1".parse::<Until>()
                .unwrap_err()
                .contains("neither an env step")
        );
    }
}
