//! `dembpo train … --out DIR --continue`, the command a Slurm array task runs each time it is
//! started: it starts a run, continues it from its newest checkpoint that is not the final one,
//! starts it again when it stopped before its first checkpoint, does nothing once the run has
//! written its completion marker, and refuses a folder that holds another run. Every way through
//! ends with the bytes of an uninterrupted run.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{dembpo_bin, tmp};

const RUN: &[&str] = &[
    "--algo",
    "sac",
    "--env",
    "InvertedPendulum-v5",
    "--steps",
    "600",
    "--seed",
    "2",
    "--quiet",
    "--set",
    "train.init_steps=100",
    "--set",
    "train.eval_interval=100",
    "--set",
    "train.eval_episodes=1",
    "--set",
    "train.checkpoint_interval=200",
    "--set",
    "sac.hidden=[32,32]",
    "--set",
    "sac.batch_size=64",
];

fn train(dir: &Path, extra: &[&str]) -> Output {
    Command::new(dembpo_bin())
        .arg("train")
        .args(RUN)
        .args(["--out", dir.to_str().unwrap(), "--continue"])
        .args(extra)
        .output()
        .unwrap()
}

fn logs(dir: &Path) -> Vec<Vec<u8>> {
    ["progress.csv", "eval.csv"]
        .iter()
        .map(|f| std::fs::read(dir.join(f)).unwrap())
        .collect()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn continue_starts_resumes_restarts_or_does_nothing() {
    let dir = tmp("continue", "run");
    // starts
    let o = train(&dir, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(dir.join(".complete")).unwrap(),
        "finished at step 600\n"
    );
    let reference = logs(&dir);

    // finished: nothing to do, nothing touched
    let o = train(&dir, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        format!("{}: finished at step 600; nothing to do", dir.display())
    );
    assert_eq!(logs(&dir), reference);

    // The final checkpoint written but not the marker (stopped while writing its weights): it
    // continues from the checkpoint before, with another GEMM thread count (no result changes).
    std::fs::remove_file(dir.join(".complete")).unwrap();
    let o = train(&dir, &["--set", "threads=3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("from its checkpoint at step 400"),
        "{}",
        stderr(&o)
    );
    assert!(dir.join(".complete").is_file());
    assert_eq!(logs(&dir), reference);

    // Stopped before its first checkpoint: started again.
    std::fs::remove_file(dir.join(".complete")).unwrap();
    std::fs::remove_dir_all(dir.join("checkpoints")).unwrap();
    let o = train(&dir, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o)
            .contains("holds this run without a checkpoint to continue from; starting it again"),
        "{}",
        stderr(&o)
    );
    assert_eq!(logs(&dir), reference);

    // Another run's folder is refused and left as it is.
    std::fs::remove_file(dir.join(".complete")).unwrap();
    let before = std::fs::read(dir.join("config.toml")).unwrap();
    let o = train(&dir, &["--set", "sac.batch_size=32"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(
        stderr(&o).trim(),
        format!(
            "error: {} holds another run: its config.toml differs from the configuration these flags give (compare it with `dembpo config show` of the same flags); choose another --out",
            dir.display()
        )
    );
    assert_eq!(std::fs::read(dir.join("config.toml")).unwrap(), before);
    assert_eq!(logs(&dir), reference);

    // --continue needs the folder it continues
    let o = Command::new(dembpo_bin())
        .args(["train", "--continue"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--out <OUT>"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}
