//! The firmware path end to end: a tiny training run writes its networks (`weights/*.dcw` in the
//! core's format, `*.safetensors`), `dembpo export` copies them out after checking each blob with
//! the core's parser, and `dembpo eval` runs the exported actor through `dembpo-core`'s inference
//! in the real environment — with the same return the training loop's own evaluation reported.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-eval-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn dembpo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(args)
        .output()
        .unwrap()
}

fn last_eval(run: &Path) -> f64 {
    let text = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    text.lines()
        .last()
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap()
}

fn eval_return(o: &Output) -> f64 {
    let out = String::from_utf8_lossy(&o.stdout);
    let after = out
        .split("return ")
        .nth(1)
        .unwrap_or_else(|| panic!("{out}"));
    after.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn train_export_and_evaluate_through_the_core() {
    let run = tmp("run");
    let o = dembpo(&[
        "train",
        "--algo",
        "dembpo",
        "--env",
        "InvertedPendulum-v5",
        "--steps",
        "400",
        "--seed",
        "2",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
        "--set",
        "train.init_steps=150",
        "--set",
        "train.eval_interval=200",
        "--set",
        "train.eval_episodes=3",
        "--set",
        "model_based.model_train_freq=100",
        "--set",
        "model_based.rollout_batch=200",
        "--set",
        "model_based.updates_per_step=1",
        "--set",
        "model_based.model_hidden=[32,32]",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for name in ["actor", "forward_model", "backward_model", "reverse_policy"] {
        for ext in ["dcw", "safetensors"] {
            assert!(
                run.join("weights").join(format!("{name}.{ext}")).is_file(),
                "{name}.{ext}"
            );
        }
    }
    // Same episodes (seeds) as the loop's last evaluation, through the core's inference instead
    // of the shell's: the same return.
    let o = dembpo(&["eval", "--run", run.to_str().unwrap(), "--episodes", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (core, shell) = (eval_return(&o), last_eval(&run));
    assert!(
        (core - shell).abs() <= 0.02 * shell.abs() + 1.0,
        "core {core} vs training loop {shell}"
    );

    let out = tmp("exported");
    let o = dembpo(&[
        "export",
        "--run",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 8);
    let actor = out.join("actor.dcw");
    let o = dembpo(&[
        "eval",
        "--policy",
        actor.to_str().unwrap(),
        "--env",
        "InvertedPendulum-v5",
        "--episodes",
        "3",
    ]);
    assert!(o.status.success());
    assert_eq!(eval_return(&o), core);

    // Bad input: the wrong kind of blob, the wrong environment, a corrupt file, a missing run.
    let o = dembpo(&[
        "eval",
        "--policy",
        out.join("forward_model.dcw").to_str().unwrap(),
        "--env",
        "InvertedPendulum-v5",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("blob holds Ensemble, expected TanhGaussianActor")
    );
    let o = dembpo(&[
        "eval",
        "--policy",
        actor.to_str().unwrap(),
        "--env",
        "Hopper-v5",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: the policy reads 4 observation values, Hopper-v5 gives 11"
    );
    let mut bytes = std::fs::read(&actor).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    let bad = out.join("corrupt.dcw");
    std::fs::write(&bad, bytes).unwrap();
    let o = dembpo(&[
        "eval",
        "--policy",
        bad.to_str().unwrap(),
        "--env",
        "InvertedPendulum-v5",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("is not a valid dembpo policy"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = dembpo(&["eval", "--run", "/nonexistent/run"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is not a run folder"));
    let _ = std::fs::remove_dir_all(&run);
    let _ = std::fs::remove_dir_all(&out);
}
