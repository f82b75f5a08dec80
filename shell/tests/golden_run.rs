//! The golden run: a short DEMBPO run on Hopper-v5 at the presets' network sizes (both
//! ensembles, stage 2, the reverse policy, SAC at 256 wide), whose outputs must repeat the bytes
//! recorded in `fixtures/runs/hopper-dembpo/` (on an AMD EPYC, AVX2 + FMA): whichever GEMM kernel
//! runs, at every commit that does not mean to change training, and — the claim this test checks
//! whenever the suite runs on an AVX-512 CPU — on every x86-64 CPU.
//!
//! This is what lets a long study move to a newer binary without a rerun to check it: a commit
//! that changes training's arithmetic must rewrite the fixture with `scripts/golden-run.sh` and
//! say so. (`scripts/paper-study.sh` checks the study's own binary on each CPU it resumes on.)
//! On other architectures MuJoCo rounds differently (`tests/env_parity.rs`), so there the test
//! only checks that the run completes with the same files.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use dembpo::nn::backend::KERNEL_VAR;
use sha2::{Digest, Sha256};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/runs/hopper-dembpo")
}

/// `name → sha256` from the fixture's `sha256` file (`sha256sum`'s format).
fn recorded_hashes(dir: &Path) -> BTreeMap<String, String> {
    std::fs::read_to_string(dir.join("sha256"))
        .expect("fixtures/runs/hopper-dembpo/sha256")
        .lines()
        .map(|l| {
            let (hash, name) = l.split_once("  ").expect("`<sha256>  <name>` lines");
            (name.to_string(), hash.to_string())
        })
        .collect()
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Where a text output first departs from the fixture's copy, for the failure message.
fn first_difference(got: &[u8], want_path: &Path) -> String {
    let Ok(want) = std::fs::read_to_string(want_path) else {
        return "(the fixture keeps no copy of it)".into();
    };
    let got = String::from_utf8_lossy(got);
    let (g, w): (Vec<_>, Vec<_>) = (got.lines().collect(), want.lines().collect());
    match (0..g.len().max(w.len())).find(|&i| g.get(i) != w.get(i)) {
        Some(i) => format!(
            "first at line {}:\n  got      {}\n  recorded {}",
            i + 1,
            g.get(i).unwrap_or(&"(no line)"),
            w.get(i).unwrap_or(&"(no line)")
        ),
        None => "(the same lines: line endings differ)".into(),
    }
}

/// The fixture's arguments, one per line.
fn golden_args(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("args"))
        .expect("fixtures/runs/hopper-dembpo/args")
        .lines()
        .map(str::to_string)
        .collect()
}

/// Trains `args` into a fresh folder named `name` with `DEMBPO_GEMM_KERNEL` set to `kernel`
/// (unset: the fastest kernel this CPU runs); returns the folder.
fn train(name: &str, args: &[String], kernel: Option<&str>) -> PathBuf {
    let out = common::tmp("golden", name);
    let mut cmd = Command::new(common::dembpo_bin());
    cmd.arg("train")
        .args(args)
        .arg("--out")
        .arg(&out)
        .arg("--quiet");
    match kernel {
        Some(k) => cmd.env(KERNEL_VAR, k),
        None => cmd.env_remove(KERNEL_VAR),
    };
    let o = cmd.output().unwrap();
    common::ok(&o, &format!("the golden run ({name})"));
    out
}

/// The explanation every failure ends with.
fn advice(made_on: &str) -> String {
    format!(
        "(the fixture was recorded with\n{made_on})\nIf this commit changes training's arithmetic \
         on purpose, rewrite the fixture with scripts/golden-run.sh and say so in the commit. \
         Otherwise training has changed by accident, or it does not give the same bits on this \
         CPU or kernel as where the fixture was made: a determinism bug."
    )
}

#[test]
fn the_golden_run_repeats_its_recorded_bytes() {
    let dir = fixture();
    let out = train("fastest", &golden_args(&dir), None);
    let got = common::run_outputs(&out);
    let want = recorded_hashes(&dir);
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "the run's outputs are not the files fixtures/runs/hopper-dembpo/sha256 lists"
    );
    if !cfg!(target_arch = "x86_64") {
        println!("not x86-64: MuJoCo rounds differently here, so the bytes are not compared");
        return;
    }
    let made_on = std::fs::read_to_string(dir.join("made-on")).unwrap_or_default();
    let differ: Vec<String> = got
        .iter()
        .filter(|(name, bytes)| sha256_hex(bytes) != want[*name])
        .map(|(name, bytes)| {
            if name.ends_with(".csv") || name.ends_with(".toml") {
                format!("{name}: {}", first_difference(bytes, &dir.join(name)))
            } else {
                name.clone()
            }
        })
        .collect();
    assert!(
        differ.is_empty(),
        "the golden run's bytes differ from fixtures/runs/hopper-dembpo in {} of {} outputs:\n{}\n{}",
        differ.len(),
        got.len(),
        differ.join("\n"),
        advice(&made_on)
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Every other kernel this CPU runs (the portable one everywhere) gives the same run: its first
/// 1 000 steps (two evaluations, three model rounds with stage 2 on both ensembles) write the
/// first lines of the fixture's logs. (A run's lines do not depend on its budget, and 1 000 is
/// on the evaluation interval.)
#[test]
fn every_gemm_kernel_repeats_the_golden_run() {
    if !cfg!(target_arch = "x86_64") {
        println!("not x86-64: MuJoCo rounds differently here, so the bytes are not compared");
        return;
    }
    let dir = fixture();
    let mut args = golden_args(&dir);
    let at = args.iter().position(|a| a == "--steps").unwrap() + 1;
    args[at] = "1000".into();
    let fastest = dembpo::nn::backend::KernelKind::detect();
    let others: Vec<_> = dembpo::nn::backend::KernelKind::ALL
        .into_iter()
        .filter(|k| k.available() && *k != fastest)
        .collect();
    assert!(!others.is_empty(), "the portable kernel runs everywhere");
    let made_on = std::fs::read_to_string(dir.join("made-on")).unwrap_or_default();
    for kind in others {
        let out = train(kind.name(), &args, Some(kind.name()));
        let provenance = std::fs::read_to_string(out.join("provenance.csv")).unwrap();
        assert!(
            provenance.contains(&format!(",{},", kind.name())),
            "provenance.csv names the kernel: {provenance}"
        );
        for name in ["eval.csv", "progress.csv", "model.csv"] {
            let got = std::fs::read_to_string(out.join(name)).unwrap();
            let want = std::fs::read_to_string(dir.join(name)).unwrap();
            let n = got.lines().count();
            assert!(n >= 3, "{name} of the {} run has {n} lines", kind.name());
            let prefix: Vec<&str> = want.lines().take(n).collect();
            assert!(
                got.lines().eq(prefix.iter().copied()),
                "{name} of the 1 000-step run on the {} kernel is not the fixture's first {n} \
                 lines: {}\n{}",
                kind.name(),
                first_difference(got.as_bytes(), &dir.join(name)),
                advice(&made_on)
            );
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}
