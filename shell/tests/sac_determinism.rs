//! Issue 5 acceptance: the same seed and configuration give byte-identical `progress.csv` and
//! `eval.csv` on the same machine — with SAC updating on 2 GEMM threads (both backends, the
//! engine's AVX-512 kernel and matrixmultiply, split output blocks between threads, so no sum's
//! order depends on the schedule) — and another seed
//! gives other bytes.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-sacdet-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn run(out: &Path, seed: &str) {
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args([
            "train",
            "--algo",
            "sac",
            "--env",
            "Hopper-v5",
            "--steps",
            "1200",
            "--seed",
            seed,
            "--set",
            "threads=2",
            "--set",
            "train.init_steps=400",
            "--set",
            "train.eval_interval=400",
            "--set",
            "train.eval_episodes=2",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("run dembpo");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn same_seed_same_bytes() {
    let (a, b, c) = (tmp("a"), tmp("b"), tmp("c"));
    run(&a, "7");
    run(&b, "7");
    run(&c, "8");
    for file in ["progress.csv", "eval.csv", "config.toml"] {
        let (x, y) = (
            std::fs::read(a.join(file)).unwrap(),
            std::fs::read(b.join(file)).unwrap(),
        );
        assert!(x == y, "{file} differs between two runs with seed 7");
    }
    let progress = std::fs::read_to_string(a.join("progress.csv")).unwrap();
    // the run did update: the last episodes carry SAC's losses
    let last = progress.lines().next_back().unwrap();
    assert!(
        last.split(',').nth(5).is_some_and(|c| !c.is_empty()),
        "{last}"
    );
    assert_ne!(
        std::fs::read(a.join("progress.csv")).unwrap(),
        std::fs::read(c.join("progress.csv")).unwrap(),
        "seed 8 should differ"
    );
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}
