//! Issue 5 acceptance: SAC solves InvertedPendulum-v5 — an evaluation of the deterministic
//! policy returns 1000, the 1000-step time limit — within 15 000 env steps, with a fixed seed.
//!
//! The run uses the preset `configs/sac/InvertedPendulum-v5.toml`: SAC's default networks and
//! hyperparameters except CleanRL's learning rates for the critics and α (1e-3), 1 000 random
//! steps, evaluation every 1 000 steps over 5 episodes, and a stop at the first evaluation whose
//! mean is 1000 (`train.stop_at_return`), which keeps the test inside the CI budget.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-sac-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn sac_solves_inverted_pendulum_within_15000_steps() {
    let out = tmp("pendulum");
    let preset =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/sac/InvertedPendulum-v5.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args([
            "train",
            "--config",
            preset.to_str().unwrap(),
            "--seed",
            "1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("run dembpo");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let eval = std::fs::read_to_string(out.join("eval.csv")).unwrap();
    let rows: Vec<(u64, f64)> = eval
        .lines()
        .skip(1)
        .map(|l| {
            let mut cells = l.split(',');
            let step = cells.next().unwrap().parse().unwrap();
            let ret = cells.next().unwrap().parse().unwrap();
            (step, ret)
        })
        .collect();
    let solved = rows.iter().find(|(_, r)| *r >= 1000.0);
    println!("evaluations (step, mean return): {rows:?}");
    assert!(
        matches!(solved, Some((step, _)) if *step <= 15_000),
        "no evaluation reached 1000 within 15 000 steps: {rows:?}"
    );
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(config.contains("steps = 15000") && config.contains("hidden = [256, 256]"));
    let progress = std::fs::read_to_string(out.join("progress.csv")).unwrap();
    assert!(progress.starts_with(
        "step,episode,episode/return,episode/length,episode/terminated,train/critic_loss"
    ));
    let _ = std::fs::remove_dir_all(&out);
}
