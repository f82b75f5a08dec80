//! Raising a run's budget: a run trained to `S` steps goes on to `N > S` from its checkpoint at
//! `S` (`dembpo train --resume DIR --steps N`, and an experiment given a larger `--steps`).
//!
//! Nothing a run does before its last step depends on its budget: the schedules count model
//! rounds and env steps, and `D_env`, sized `min(train.buffer_size, steps)`, never wraps while
//! its size is the budget (a checkpoint of it loads into the larger ring, `Pool::load_state`).
//! So the raised run writes the bytes a run started with `N` writes, but for one thing: when `S`
//! was not on the evaluation interval, the evaluation a run makes at its last step stays in
//! `eval.csv` (and counts for `weights/best/`).
//!
//! A run that ended early because it reached `train.stop_at_return` cannot be raised: the longer
//! run would not have stopped there, and its state after `S` is not in any checkpoint.

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::config::TrainConfig;
use super::resume::CheckpointMeta;
use super::run_dir::COMPLETE;

#[derive(Debug, Error)]
pub enum BudgetError {
    #[error(
        "{dir} holds a run of {had} steps; a budget can be raised but not lowered (--steps {had} or more)"
    )]
    Lower { dir: PathBuf, had: u64 },
    #[error(
        "the run in {dir} stopped at step {step}, when its evaluation reached train.stop_at_return; a longer budget would not have stopped there, so it cannot be continued to one"
    )]
    StoppedAtTarget { dir: PathBuf, step: u64 },
    #[error(
        "the run in {dir} holds no checkpoint to train on from (its final one is needed to raise its budget); to run it again with the larger budget, remove the folder first"
    )]
    NoCheckpoint { dir: PathBuf },
    #[error("{path}: {reason}")]
    Config { path: PathBuf, reason: String },
    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
}

/// A budget that was raised, from `from` to `to` steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Raised {
    pub from: u64,
    pub to: u64,
}

/// The configuration in `dir`'s `config.toml`.
pub fn read_config(dir: &Path) -> Result<TrainConfig, BudgetError> {
    let path = dir.join("config.toml");
    let text = std::fs::read_to_string(&path).map_err(|source| BudgetError::Io {
        what: "cannot read",
        path: path.clone(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| BudgetError::Config {
        path,
        reason: e.to_string(),
    })
}

/// Whether `folder` (the run folder's configuration) is `checkpoint`'s configuration with its
/// budget raised past it, everything else equal (the GEMM thread count included: it changes no
/// result, but a checkpoint records the count it ran with).
pub fn is_raised(folder: &TrainConfig, checkpoint: &TrainConfig) -> bool {
    folder.steps > checkpoint.steps
        && TrainConfig {
            steps: checkpoint.steps,
            ..folder.clone()
        } == *checkpoint
}

/// Whether a run can go on from the checkpoint `meta` with the folder's budget `steps`: it had
/// not finished, or it finished by reaching its own budget and `steps` is larger.
pub fn can_continue(meta: &CheckpointMeta, steps: u64) -> bool {
    if !meta.finished {
        return true;
    }
    let ended_at_budget =
        toml::from_str::<TrainConfig>(&meta.config).is_ok_and(|c| c.steps == meta.step);
    ended_at_budget && steps > meta.step
}

/// Raises the budget of the run in `dir` to `steps`: `config.toml` says `steps`, and the
/// completion marker goes (first, so that a stop in between leaves a run that repeats its last
/// stretch to the same end rather than a finished one with a budget it never reached). `None`
/// when the run already has that budget.
pub fn raise(dir: &Path, steps: u64) -> Result<Option<Raised>, BudgetError> {
    let mut config = read_config(dir)?;
    let had = config.steps;
    if steps < had {
        return Err(BudgetError::Lower {
            dir: dir.to_path_buf(),
            had,
        });
    }
    if steps == had {
        return Ok(None);
    }
    // the newest readable checkpoint is where the run goes on from (a damaged one is passed
    // over, as resuming does); without one there is nothing to raise, and the folder is left as
    // it is
    let ckpt_dir = dir.join(crate::checkpoint::DIR);
    let all = crate::checkpoint::list(&ckpt_dir).unwrap_or_default();
    let Some(point) = all
        .iter()
        .rev()
        .find_map(|(_, path)| super::resume::ResumePoint::read(path).ok())
    else {
        return Err(BudgetError::NoCheckpoint {
            dir: dir.to_path_buf(),
        });
    };
    if point.meta.finished && point.meta.step < had {
        return Err(BudgetError::StoppedAtTarget {
            dir: dir.to_path_buf(),
            step: point.meta.step,
        });
    }
    let marker = dir.join(COMPLETE);
    if marker.exists() {
        std::fs::remove_file(&marker).map_err(|source| BudgetError::Io {
            what: "cannot remove",
            path: marker,
            source,
        })?;
    }
    config.steps = steps;
    let text = toml::to_string(&config).map_err(|e| BudgetError::Config {
        path: dir.join("config.toml"),
        reason: e.to_string(),
    })?;
    // written whole or not at all: a half-written config.toml would lose the run
    let path = dir.join("config.toml");
    crate::files::write_atomic(&path, text.as_bytes()).map_err(|source| BudgetError::Io {
        what: "cannot write",
        path,
        source,
    })?;
    Ok(Some(Raised {
        from: had,
        to: steps,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(step: u64, finished: bool, budget: u64) -> CheckpointMeta {
        let config = TrainConfig {
            steps: budget,
            ..TrainConfig::default()
        };
        CheckpointMeta {
            step,
            finished,
            config: toml::to_string(&config).unwrap(),
            csv: Default::default(),
        }
    }

    #[test]
    fn a_run_continues_past_its_budget_only_when_it_ended_at_it() {
        assert!(can_continue(&meta(500, false, 1000), 1000));
        assert!(can_continue(&meta(1000, true, 1000), 2000));
        assert!(!can_continue(&meta(1000, true, 1000), 1000));
        // stopped at its target return before its budget
        assert!(!can_continue(&meta(700, true, 1000), 2000));
    }

    #[test]
    fn only_the_budget_may_differ_and_only_upwards() {
        let a = TrainConfig::default();
        let more = TrainConfig {
            steps: a.steps * 2,
            ..a.clone()
        };
        assert!(is_raised(&more, &a));
        assert!(!is_raised(&a, &more));
        assert!(!is_raised(&a, &a));
        let other = TrainConfig {
            seed: 9,
            ..more.clone()
        };
        assert!(!is_raised(&other, &a));
    }

    #[test]
    fn raising_rewrites_the_budget_and_clears_the_marker() {
        let dir = std::env::temp_dir().join(format!("dembpo-budget-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let config = TrainConfig {
            steps: 1000,
            ..TrainConfig::default()
        };
        std::fs::write(dir.join("config.toml"), toml::to_string(&config).unwrap()).unwrap();
        std::fs::write(dir.join(COMPLETE), "finished at step 1000\n").unwrap();
        assert!(matches!(
            raise(&dir, 500),
            Err(BudgetError::Lower { had: 1000, .. })
        ));
        assert!(
            dir.join(COMPLETE).exists(),
            "a refused raise changes nothing"
        );
        assert_eq!(raise(&dir, 1000).unwrap(), None);
        assert!(matches!(
            raise(&dir, 3000),
            Err(BudgetError::NoCheckpoint { .. })
        ));
        assert!(
            dir.join(COMPLETE).exists(),
            "nothing to go on from: nothing changes"
        );
        // the run's final checkpoint (its metadata is what raising reads)
        let mut w = crate::checkpoint::StateWriter::new();
        meta(1000, true, 1000).save(&mut w);
        let ckpt = dir.join(crate::checkpoint::DIR);
        crate::checkpoint::write(&ckpt, 1000, &w.into_payload()).unwrap();
        assert_eq!(
            raise(&dir, 3000).unwrap(),
            Some(Raised {
                from: 1000,
                to: 3000
            })
        );
        assert!(!dir.join(COMPLETE).exists());
        let back = read_config(&dir).unwrap();
        assert_eq!(
            back,
            TrainConfig {
                steps: 3000,
                ..config
            }
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
