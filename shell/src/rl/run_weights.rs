//! The policy files a run leaves while it trains, so that a run stopped at any point (Ctrl-C,
//! SIGTERM, a cluster's time limit) has a usable policy:
//!
//! * `weights/latest/` — every network of the newest checkpoint, written with each checkpoint;
//! * `weights/best/` — the actor of the best evaluation so far, written when an evaluation beats
//!   every earlier one of the run;
//! * `weights/*.dcw`, `*.safetensors` — the networks at the end of a finished run (as before).
//!
//! Each of `latest` and `best` is published atomically as a whole: its files are written into a
//! hidden folder (`.latest.a` or `.latest.b`, whichever the link does not point at), synced,
//! and then the relative symlink `latest` is replaced by a rename. A reader sees the old set or
//! the new one, never a mix of two steps, and a crash leaves the previous set in place. Each
//! holds `snapshot.toml` (`step`, and for `best` the evaluation's `eval_return`).
//!
//! The best return so far needs no state of its own: it is the maximum over the run's
//! evaluations, which checkpoints keep, so a resumed run compares against the same history. A
//! resumed run rewrites these folders exactly as the uninterrupted one would have.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::env::EnvSpec;
use crate::files::write_atomic;

use super::network_files::NetworkFile;

use super::config::TrainConfig;
use super::error::TrainError;
use super::learner::Learner;
use super::run_dir::RunDirError;

/// The run folder's weights folder.
pub const WEIGHTS: &str = "weights";
/// The newest checkpoint's networks, inside [`WEIGHTS`].
pub const LATEST: &str = "latest";
/// The best evaluation's actor, inside [`WEIGHTS`].
pub const BEST: &str = "best";
/// The file naming a snapshot's step (and return).
pub const SNAPSHOT: &str = "snapshot.toml";

/// The safetensors metadata every network of a run carries before its own: environment,
/// algorithm and the env step the weights are from.
pub fn run_metadata(config: &TrainConfig, step: u64) -> Vec<(&'static str, String)> {
    vec![
        ("env", config.env.clone()),
        ("algo", config.algo.name().to_string()),
        ("step", step.to_string()),
    ]
}

/// Borrowed form of [`run_metadata`] for [`NetworkFile::files`].
pub fn borrowed<'a>(meta: &'a [(&'static str, String)]) -> Vec<(&'static str, &'a str)> {
    meta.iter().map(|(k, v)| (*k, v.as_str())).collect()
}

/// Whether an evaluation returning `mean` beats every evaluation in `earlier`.
pub fn is_new_best(earlier: &[(u64, f64)], mean: f64) -> bool {
    mean.is_finite() && earlier.iter().all(|&(_, m)| mean > m)
}

/// Writes `files` as `<weights>/<slot>/` atomically (module docs) and returns that path.
pub fn publish(
    weights: &Path,
    slot: &str,
    files: &[(String, Vec<u8>)],
) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(weights)?;
    let link = weights.join(slot);
    let (a, b) = (format!(".{slot}.a"), format!(".{slot}.b"));
    let current = std::fs::read_link(&link).ok();
    let next = if current.as_deref() == Some(Path::new(&a)) {
        b
    } else {
        a
    };
    let dir = weights.join(&next);
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::create_dir(&dir)?;
    for (name, bytes) in files {
        write_atomic(&dir.join(name), bytes)?;
    }
    let tmp = weights.join(format!(".{slot}.link"));
    match std::fs::remove_file(&tmp) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    std::os::unix::fs::symlink(&next, &tmp)?;
    std::fs::rename(&tmp, &link)?;
    std::fs::File::open(weights)?.sync_all()?;
    Ok(link)
}

fn snapshot_toml(step: u64, eval_return: Option<f64>) -> Vec<u8> {
    let mut text = format!("step = {step}\n");
    if let Some(r) = eval_return {
        let _ = writeln!(text, "eval_return = {r:?}");
    }
    text.into_bytes()
}

fn io_error(weights: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| {
        TrainError::RunDir(RunDirError::Io {
            what: "cannot write weights into",
            path: weights.to_path_buf(),
            source,
        })
    }
}

/// The files of `nets` at `step`, with `snapshot.toml`.
fn snapshot_files(
    nets: &[NetworkFile],
    config: &TrainConfig,
    step: u64,
    eval_return: Option<f64>,
) -> Vec<(String, Vec<u8>)> {
    let meta = run_metadata(config, step);
    let meta = borrowed(&meta);
    let mut files: Vec<(String, Vec<u8>)> = nets.iter().flat_map(|n| n.files(&meta)).collect();
    files.push((SNAPSHOT.to_string(), snapshot_toml(step, eval_return)));
    files
}

/// `weights/latest/`: every network the learner exports, at checkpoint `step`.
pub fn write_latest(
    run: &Path,
    config: &TrainConfig,
    spec: &EnvSpec,
    learner: &dyn Learner,
    step: u64,
) -> Result<(), TrainError> {
    let nets = learner.export(spec)?;
    if nets.is_empty() {
        return Ok(());
    }
    let weights = run.join(WEIGHTS);
    publish(&weights, LATEST, &snapshot_files(&nets, config, step, None))
        .map_err(io_error(&weights))?;
    Ok(())
}

/// `weights/best/`: the learner's actor after the evaluation at `step` returned `eval_return`.
pub fn write_best(
    run: &Path,
    config: &TrainConfig,
    spec: &EnvSpec,
    learner: &dyn Learner,
    step: u64,
    eval_return: f64,
) -> Result<(), TrainError> {
    let nets: Vec<NetworkFile> = learner
        .export(spec)?
        .into_iter()
        .filter(|n| n.name == "actor")
        .collect();
    if nets.is_empty() {
        return Ok(());
    }
    let weights = run.join(WEIGHTS);
    let files = snapshot_files(&nets, config, step, Some(eval_return));
    publish(&weights, BEST, &files).map_err(io_error(&weights))?;
    Ok(())
}

/// Which of a run's policies a command reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Which {
    /// The end of a finished run, else the newest checkpoint's (`weights/latest/`).
    Final,
    /// The best evaluation's (`weights/best/`).
    Best,
}

/// Why a run folder has no policy to read.
#[derive(Debug, Error)]
pub enum WeightsError {
    #[error(
        "{} has no exported networks: the run has not reached its first checkpoint (weights/latest/ is written with each one; export a checkpoint with --checkpoint FILE)",
        run.display()
    )]
    NoWeights { run: PathBuf },
    /// A folder of a run's small files alone (a `results/` copy: no weights/, no checkpoints/ and
    /// no run.lock, which every run folder gets when its run starts).
    #[error(
        "{} keeps a run's logs but no networks (no weights/ and no checkpoints/, as in results/, which keeps only the small files): train it again with `dembpo train --config {}`",
        run.display(),
        run.join("config.toml").display()
    )]
    LogsOnly { run: PathBuf },
    #[error(
        "{} has no weights/best/: no evaluation of the run has finished yet (train.eval_interval)",
        run.display()
    )]
    NoBest { run: PathBuf },
}

/// The folder holding the networks `which` names in the run folder `run`: `weights/` of a
/// finished run (it holds `actor.dcw`), else `weights/latest/`; or `weights/best/`.
pub fn folder(run: &Path, which: Which) -> Result<PathBuf, WeightsError> {
    let weights = run.join(WEIGHTS);
    let has_actor = |dir: &Path| dir.join("actor.dcw").is_file();
    match which {
        Which::Best => {
            let best = weights.join(BEST);
            if has_actor(&best) {
                Ok(best)
            } else {
                Err(WeightsError::NoBest {
                    run: run.to_path_buf(),
                })
            }
        }
        Which::Final => {
            let latest = weights.join(LATEST);
            if has_actor(&weights) {
                Ok(weights)
            } else if has_actor(&latest) {
                Ok(latest)
            } else if !weights.exists()
                && !run.join(crate::checkpoint::DIR).exists()
                && !run.join(crate::rl::run_lock::LOCK_FILE).exists()
                && run.join("config.toml").is_file()
            {
                Err(WeightsError::LogsOnly {
                    run: run.to_path_buf(),
                })
            } else {
                Err(WeightsError::NoWeights {
                    run: run.to_path_buf(),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("dembpo-run-weights-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn read(dir: &Path, name: &str) -> String {
        std::fs::read_to_string(dir.join(name)).unwrap()
    }

    #[test]
    fn publishing_swaps_the_whole_folder_and_keeps_the_previous_one() {
        let weights = tmp("publish");
        let one = [
            ("a.txt".to_string(), b"1".to_vec()),
            ("b.txt".into(), b"1".to_vec()),
        ];
        let link = publish(&weights, "latest", &one).unwrap();
        assert_eq!(std::fs::read_link(&link).unwrap(), Path::new(".latest.a"));
        assert_eq!(
            (read(&link, "a.txt"), read(&link, "b.txt")),
            ("1".into(), "1".into())
        );
        let two = [("a.txt".to_string(), b"2".to_vec())];
        publish(&weights, "latest", &two).unwrap();
        assert_eq!(std::fs::read_link(&link).unwrap(), Path::new(".latest.b"));
        assert_eq!(read(&link, "a.txt"), "2");
        // Only the new set is visible; the previous one stays until the next swap.
        assert!(!link.join("b.txt").exists());
        assert_eq!(read(&weights.join(".latest.a"), "b.txt"), "1");
        publish(&weights, "latest", &one).unwrap();
        assert_eq!(std::fs::read_link(&link).unwrap(), Path::new(".latest.a"));
        assert_eq!(read(&link, "b.txt"), "1");
        // A leftover link of a crashed swap does not get in the way.
        std::os::unix::fs::symlink("nowhere", weights.join(".latest.link")).unwrap();
        publish(&weights, "latest", &two).unwrap();
        assert_eq!(read(&link, "a.txt"), "2");
        let _ = std::fs::remove_dir_all(&weights);
    }

    #[test]
    fn a_new_best_must_beat_every_earlier_evaluation() {
        assert!(is_new_best(&[], -5.0));
        assert!(is_new_best(&[(1, 3.0), (2, 7.0)], 7.5));
        assert!(!is_new_best(&[(1, 3.0), (2, 7.0)], 7.0));
        assert!(!is_new_best(&[], f64::NAN));
    }

    #[test]
    fn the_folder_read_is_the_finished_one_then_latest_and_best_on_request() {
        let run = tmp("folder");
        let err = folder(&run, Which::Final).unwrap_err();
        assert!(
            err.to_string().contains("has no exported networks"),
            "{err}"
        );
        // a folder of logs alone (a results/ copy) says how to get networks back
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(run.join("config.toml"), "").unwrap();
        let err = folder(&run, Which::Final).unwrap_err().to_string();
        assert!(err.contains("keeps a run's logs but no networks"), "{err}");
        assert!(err.contains("dembpo train --config"), "{err}");
        // with its lock file it is a run that has not written a checkpoint yet
        std::fs::write(run.join(crate::rl::run_lock::LOCK_FILE), "").unwrap();
        let err = folder(&run, Which::Final).unwrap_err().to_string();
        assert!(
            err.contains("has not reached its first checkpoint"),
            "{err}"
        );
        let weights = run.join(WEIGHTS);
        publish(&weights, LATEST, &[("actor.dcw".into(), b"x".to_vec())]).unwrap();
        assert_eq!(folder(&run, Which::Final).unwrap(), weights.join(LATEST));
        let err = folder(&run, Which::Best).unwrap_err();
        assert!(err.to_string().contains("has no weights/best/"), "{err}");
        publish(&weights, BEST, &[("actor.dcw".into(), b"y".to_vec())]).unwrap();
        assert_eq!(folder(&run, Which::Best).unwrap(), weights.join(BEST));
        std::fs::write(weights.join("actor.dcw"), b"z").unwrap();
        assert_eq!(folder(&run, Which::Final).unwrap(), weights);
        let _ = std::fs::remove_dir_all(&run);
    }
}
