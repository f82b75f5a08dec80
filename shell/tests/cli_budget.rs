//! A finished run trained on to a larger budget (`dembpo train --resume DIR --steps N`, and
//! `--continue` given a larger `--steps`) writes the bytes a run started with that budget writes:
//! CSV logs, config.toml and every weight folder. What cannot be raised is refused with the
//! error a user sees.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{DEMBPO, assert_same_outputs, dembpo_bin, ok, replaced, stderr, tmp};

/// DEMBPO's small run with its budget (2 500 in [`DEMBPO`]) replaced.
fn dembpo_with(steps: &str) -> Vec<&str> {
    replaced(DEMBPO, "2500", steps)
}

fn train(args: &[&str], extra: &[&str]) -> Output {
    Command::new(dembpo_bin())
        .arg("train")
        .args(args)
        .args(["--quiet"])
        .args(extra)
        .env_remove("DEMBPO_TEST_FAULT")
        .output()
        .expect("run dembpo")
}

fn refused(o: &Output, message: &str) {
    assert_eq!(o.status.code(), Some(2), "{}", stderr(o));
    assert!(stderr(o).contains(message), "{}", stderr(o));
}

fn out(dir: &Path) -> [&str; 2] {
    ["--out", dir.to_str().unwrap()]
}

#[test]
fn a_raised_run_writes_the_bytes_of_the_longer_run() {
    let direct = tmp("budget", "direct");
    ok(
        &train(&dembpo_with("2500"), &out(&direct)),
        "the 2 500-step run",
    );

    // --resume --steps: finished at 1 500 (on the evaluation interval), then raised
    let resumed = tmp("budget", "resumed");
    ok(
        &train(&dembpo_with("1500"), &out(&resumed)),
        "the 1 500-step run",
    );
    let dir = resumed.to_str().unwrap();
    let o = train(&["--resume", dir, "--steps", "2500"], &[]);
    ok(&o, "raised by --resume");
    assert!(
        stderr(&o).contains("from 1500 to 2500 steps"),
        "{}",
        stderr(&o)
    );
    assert_same_outputs(&direct, &resumed);
    let provenance = std::fs::read_to_string(resumed.join("provenance.csv")).unwrap();
    assert!(provenance.contains(",extend,1500,"), "{provenance}");

    // --continue with the larger budget (a scheduler's task given more steps)
    let continued = tmp("budget", "continued");
    let (short, long) = (dembpo_with("1500"), dembpo_with("2500"));
    ok(
        &train(&short, &[&out(&continued)[..], &["--continue"]].concat()),
        "--continue 1 500",
    );
    let o = train(&long, &[&out(&continued)[..], &["--continue"]].concat());
    ok(&o, "--continue 2 500");
    assert_same_outputs(&direct, &continued);
    // and again: finished at the new budget, nothing to do
    let o = train(&long, &[&out(&continued)[..], &["--continue"]].concat());
    ok(&o, "--continue once more");
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("nothing to do"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );

    // what cannot be raised
    refused(
        &train(&["--resume", dir, "--steps", "1000"], &[]),
        "holds a run of 2500 steps; a budget can be raised but not lowered (--steps 2500 or more)",
    );
    refused(
        &train(&["--resume", dir], &[]),
        &format!(
            "finished at step 2500; nothing to resume (to train it further: dembpo train --resume {dir} --steps N"
        ),
    );
    let missing = tmp("budget", "missing");
    refused(
        &train(
            &["--resume", missing.to_str().unwrap(), "--steps", "9"],
            &[],
        ),
        "is not a folder (give a run folder",
    );
    // a folder that is there but holds no run
    std::fs::create_dir_all(&missing).unwrap();
    refused(
        &train(
            &["--resume", missing.to_str().unwrap(), "--steps", "9"],
            &[],
        ),
        "holds no run (no config.toml)",
    );
    let _ = std::fs::remove_dir_all(&missing);
    for d in [direct, resumed, continued] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_run_that_stopped_at_its_target_return_is_not_raised() {
    let dir = tmp("budget", "target");
    let sac = [
        "--algo",
        "sac",
        "--env",
        "InvertedPendulum-v5",
        "--steps",
        "2000",
        "--set",
        "train.init_steps=200",
        "--set",
        "train.eval_interval=500",
        "--set",
        "train.eval_episodes=1",
        "--set",
        "train.stop_at_return=1",
        "--set",
        "sac.hidden=[32,32]",
    ];
    ok(&train(&sac, &out(&dir)), "the run");
    let d = dir.to_str().unwrap();
    refused(
        &train(&["--resume", d, "--steps", "4000"], &[]),
        "stopped at step 500, when its evaluation reached train.stop_at_return",
    );
    assert!(
        dir.join(".complete").is_file(),
        "a refused raise changes nothing"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// A finished run whose checkpoints were removed (to free the disk) has nothing to train on
/// from: raising it is refused and the run is left as it was, never thrown away and started
/// again, by `train --resume` and by an experiment alike.
#[test]
fn a_finished_run_without_checkpoints_is_kept_not_restarted() {
    let out = tmp("budget", "no-checkpoints");
    let experiment = |steps: &str| {
        Command::new(dembpo_bin())
            .args(["experiment", "compare", "--env", "InvertedPendulum-v5"])
            .args([
                "--seeds", "1", "--steps", steps, "--jobs", "1", "--only", "sac",
            ])
            .args(["--out", out.to_str().unwrap()])
            .args([
                "--set",
                "train.init_steps=100",
                "--set",
                "train.eval_interval=100",
            ])
            .args([
                "--set",
                "train.eval_episodes=1",
                "--set",
                "sac.hidden=[32,32]",
            ])
            .output()
            .expect("run dembpo")
    };
    ok(&experiment("300"), "the 300-step experiment");
    let run = out.join("sac/seed0");
    std::fs::remove_dir_all(run.join("checkpoints")).unwrap();
    let eval = std::fs::read(run.join("eval.csv")).unwrap();
    refused(
        &experiment("500"),
        "holds no checkpoint to train on from; remove it to run it again with the larger budget",
    );
    refused(
        &train(&["--resume", run.to_str().unwrap(), "--steps", "500"], &[]),
        "holds no checkpoint to train on from",
    );
    assert!(run.join(".complete").is_file());
    assert_eq!(std::fs::read(run.join("eval.csv")).unwrap(), eval);
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(config.contains("steps = 300\n"), "{config}");
    let _ = std::fs::remove_dir_all(out);
}
