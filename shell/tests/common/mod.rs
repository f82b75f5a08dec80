//! What the training integration tests share: the binary, scratch folders, CSV columns, and
//! the learning criterion over several seeds.
#![allow(dead_code)] // each test crate uses its own part

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

/// The binary under test: `$DEMBPO_BIN` when set (scripts/test.sh builds the release binary
/// first and points it there: trainings run ≈ 3× faster than in the test profile, which keeps
/// CI inside its budget), else the one cargo built for this test.
pub fn dembpo_bin() -> String {
    std::env::var("DEMBPO_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_dembpo").to_string())
}

/// A fresh scratch folder for this process.
pub fn tmp(prefix: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// `(step, value)` of `column` in a CSV file (an empty cell reads as NaN).
pub fn column(path: &Path, name: &str) -> Vec<(u64, f64)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (s, c) = (
        header.iter().position(|h| *h == "step").unwrap(),
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{name} not in {header:?}")),
    );
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            (
                cells[s].parse().unwrap(),
                cells[c].parse().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

/// A learning criterion that does not hang on one seed's luck: of `seeds` (fixed, so that a
/// failure can be rerun), at least `needed` must reach `target` within `budget` env steps.
///
/// `run(seed)` trains one seed and returns its evaluations `(step, mean return)`. Seeds run in
/// order and stop as soon as the verdict is known (`needed` solved, or too few seeds left), so
/// a healthy variant costs `needed` runs. Every seed's evaluations are printed.
pub fn most_seeds_reach(
    what: &str,
    seeds: &[u64],
    needed: usize,
    target: f64,
    budget: u64,
    mut run: impl FnMut(u64) -> Vec<(u64, f64)>,
) {
    assert!(needed <= seeds.len());
    let (mut solved, mut report) = (0, Vec::new());
    for (i, &seed) in seeds.iter().enumerate() {
        let evals = run(seed);
        let first = evals
            .iter()
            .find(|(s, r)| *r >= target && *s <= budget)
            .map(|(s, _)| *s);
        println!("{what} seed {seed}: first {target} at {first:?}; evaluations {evals:?}");
        report.push(format!("seed {seed}: {first:?}"));
        solved += usize::from(first.is_some());
        let left = seeds.len() - i - 1;
        if solved >= needed || solved + left < needed {
            break;
        }
    }
    assert!(
        solved >= needed,
        "{what}: {solved} seed(s) reached {target} within {budget} steps, {needed} needed of \
         {seeds:?} ({})",
        report.join(", ")
    );
}

/// The files of a run folder whose bytes must not depend on how the run went (interrupted,
/// resumed, watched): every CSV log but the wall-clock `timing.csv` and the history
/// `provenance.csv`, `config.toml`, and the final weights, the newest checkpoint's
/// (`weights/latest/`) and the best evaluation's (`weights/best/`) — not the hidden folders
/// behind the two links, whose names depend on how often they moved.
pub fn run_outputs(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    for name in ["progress.csv", "eval.csv", "model.csv", "config.toml"] {
        if let Ok(b) = std::fs::read(dir.join(name)) {
            files.insert(name.to_string(), b);
        }
    }
    for sub in ["", "latest", "best"] {
        let folder = dir.join("weights").join(sub);
        for entry in std::fs::read_dir(&folder).expect("weights/, latest/ and best/ exist") {
            let entry = entry.unwrap();
            let name = entry.file_name().to_string_lossy().into_owned();
            if entry.path().is_file() && !name.starts_with('.') {
                let key = if sub.is_empty() {
                    format!("weights/{name}")
                } else {
                    format!("weights/{sub}/{name}")
                };
                files.insert(key, std::fs::read(entry.path()).unwrap());
            }
        }
    }
    files
}

/// Asserts that two run folders hold the same [`run_outputs`], byte for byte.
pub fn assert_same_outputs(a: &Path, b: &Path) {
    let (x, y) = (run_outputs(a), run_outputs(b));
    assert_eq!(
        x.keys().collect::<Vec<_>>(),
        y.keys().collect::<Vec<_>>(),
        "same files"
    );
    for (name, bytes) in &x {
        assert!(
            bytes == &y[name],
            "{name} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

/// DEMBPO (both ensembles, the reverse policy, stage 2, adaptive rollouts) with small networks:
/// 2 500 steps on InvertedPendulum-v5, checkpoints every 250, evaluations every 500.
pub const DEMBPO: &[&str] = &[
    "--algo",
    "dembpo",
    "--env",
    "InvertedPendulum-v5",
    "--steps",
    "2500",
    "--seed",
    "1",
    "--set",
    "train.init_steps=250",
    "--set",
    "train.eval_interval=500",
    "--set",
    "train.eval_episodes=2",
    "--set",
    "train.checkpoint_interval=250",
    "--set",
    "sac.hidden=[32,32]",
    "--set",
    "sac.batch_size=64",
    "--set",
    "model_based.rollout_batch=400",
    "--set",
    "model_based.updates_per_step=2",
    "--set",
    "model_based.model_hidden=[32,32]",
    "--set",
    "model_based.reverse_hidden=[32,32]",
    "--set",
    "model_based.max_model_epochs=3",
    "--set",
    "model_based.stage2_steps=5",
];

/// `args` with the one element `old` replaced by `new` (e.g. a budget or a setting).
pub fn replaced<'a>(args: &[&'a str], old: &str, new: &'a str) -> Vec<&'a str> {
    let mut v = args.to_vec();
    let at = v
        .iter()
        .position(|a| *a == old)
        .unwrap_or_else(|| panic!("{old} not in {args:?}"));
    v[at] = new;
    v
}

/// A finished command's stderr, as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts that the command succeeded, showing its stderr otherwise.
pub fn ok(o: &Output, what: &str) {
    assert!(o.status.success(), "{what}: {}", stderr(o));
}
