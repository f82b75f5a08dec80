//! `dembpo experiment` end to end on a tiny budget: 2 variants × 2 seeds run as separate
//! processes, the experiment is interrupted (Ctrl-C to its process group) and run again, which
//! keeps the finished runs and completes the rest, then writes the plot and the table.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-exp-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A budget small enough for CI: every phase of both variants runs (model rounds, rollouts,
/// evaluations), each run takes seconds.
const TINY: [&str; 14] = [
    "--set",
    "train.init_steps=100",
    "--set",
    "train.eval_interval=100",
    "--set",
    "train.eval_episodes=1",
    "--set",
    "model_based.model_train_freq=100",
    "--set",
    "model_based.rollout_batch=200",
    "--set",
    "model_based.updates_per_step=1",
    "--set",
    "model_based.model_hidden=[32,32]",
];

fn experiment(out: &Path) -> Command {
    experiment_with_seeds(out, 2)
}

fn experiment_with_seeds(out: &Path, seeds: u64) -> Command {
    experiment_sized(out, seeds, 300)
}

fn experiment_sized(out: &Path, seeds: u64, steps: u64) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dembpo"));
    c.args([
        "experiment",
        "compare",
        "--env",
        "InvertedPendulum-v5",
        "--seeds",
        &seeds.to_string(),
        "--steps",
        &steps.to_string(),
        "--jobs",
        "1",
    ])
    .args(["--only", "mbpo,sac", "--out", out.to_str().unwrap()])
    .args(TINY);
    c
}

fn complete(out: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for variant in ["mbpo", "sac"] {
        for seed in 0..2 {
            let d = out.join(variant).join(format!("seed{seed}"));
            if d.join(".complete").is_file() {
                v.push(d);
            }
        }
    }
    v
}

#[test]
fn interrupted_experiment_resumes_and_plots() {
    let out = tmp("compare");
    // First invocation: interrupt it once the first run has finished.
    let mut cmd = experiment(&out);
    let first_log = out.with_extension("first.log");
    cmd.process_group(0)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&first_log).unwrap());
    // A shell starts background jobs with SIGINT ignored, and children inherit that; restore the
    // default so the experiment reacts to Ctrl-C as in a terminal, however this test was started.
    // SAFETY: `signal` is async-signal-safe and the closure touches nothing else.
    unsafe {
        cmd.pre_exec(|| {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            Ok(())
        });
    }
    let mut child = cmd.spawn().unwrap();
    let start = Instant::now();
    while complete(&out).is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(240),
            "no run finished in time"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the experiment ended before it could be interrupted"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let first_done = complete(&out);
    // Let the next run get going (its folder locked), so that the stop catches one midway.
    let started = Instant::now();
    let midway = || {
        ["mbpo", "sac"].iter().any(|v| {
            (0..2).any(|s| {
                let d = out.join(v).join(format!("seed{s}"));
                d.join("run.lock").exists() && !d.join(".complete").exists()
            })
        })
    };
    while !midway() && started.elapsed() < Duration::from_secs(60) {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    // Ctrl-C reaches the experiment's process group, which holds the runner alone: its runs
    // are in groups of their own and get the stop from it, once (a `kill` of the runner's pid
    // takes the same path; a second signal to a run would stop it without its checkpoint).
    let pgid = i32::try_from(child.id()).unwrap();
    assert_ne!(
        pgid,
        unsafe { libc::getpgrp() },
        "the experiment must run in its own process group"
    );
    // SAFETY: killpg only sends a signal; the group is the child's own (checked above).
    assert_eq!(unsafe { libc::killpg(pgid, libc::SIGINT) }, 0);
    let status = child.wait().unwrap();
    assert!(
        !status.success(),
        "an interrupted experiment does not report success"
    );
    // The runner waits for its runs' checkpoints and says what to resume; nothing "failed".
    let first_err = std::fs::read_to_string(&first_log).unwrap();
    assert!(
        first_err.contains("error: interrupted: ")
            && first_err.contains("run the same command again to resume"),
        "{first_err}"
    );
    assert!(!first_err.contains("failed"), "{first_err}");
    assert!(
        first_err.contains("stopping: no new run starts"),
        "{first_err}"
    );
    let finished_before: Vec<String> = first_done
        .iter()
        .map(|d| std::fs::read_to_string(d.join("eval.csv")).unwrap())
        .collect();
    assert!(complete(&out).len() < 4, "the interruption left work to do");

    // Runs the interruption caught midway: their folders exist without `.complete`.
    let mut interrupted_runs = 0;
    for v in ["mbpo", "sac"] {
        for s in 0..2 {
            let d = out.join(v).join(format!("seed{s}"));
            if d.exists() && !d.join(".complete").is_file() {
                interrupted_runs += 1;
            }
        }
    }
    // `experiment status` of the stopped experiment: nothing reads as running any more (no
    // process holds a run's lock), a run whose log ends in the interruption notice reads as
    // interrupted, and the finished ones as done.
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(["experiment", "status", out.to_str().unwrap()])
        .output()
        .unwrap();
    let status_out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{status_out}");
    eprintln!("status after the interruption:\n{status_out}");
    for v in ["mbpo", "sac"] {
        for s in 0..2 {
            let d = out.join(v).join(format!("seed{s}"));
            let name = format!("{v}/seed{s}");
            let row = status_out
                .lines()
                .find(|l| l.split_whitespace().next() == Some(name.as_str()))
                .unwrap_or_else(|| panic!("no row for {name}:\n{status_out}"));
            let state = row.split_whitespace().nth(1).unwrap();
            let log = std::fs::read_to_string(d.with_extension("log")).unwrap_or_default();
            let want = if d.join(".complete").is_file() {
                "done"
            } else if !d.exists() {
                "pending"
            } else if log.contains(": interrupted by ") {
                assert!(
                    row.contains("(resumes from its checkpoint at step "),
                    "{name}: {row}"
                );
                "interrupted"
            } else {
                // stopped before its signal handlers were installed: it restarts below
                "failed"
            };
            assert_eq!(state, want, "{name}: {row}\n{status_out}");
        }
    }
    assert!(!status_out.contains("running"), "{status_out}");

    // Second invocation: the finished run is kept, the rest complete, plot and table appear.
    let o = experiment(&out).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains(&format!("({} already done)", first_done.len())),
        "{stdout}"
    );
    // The run Ctrl-C stopped wrote a checkpoint and continues from it (unless the signal came
    // before its handlers were installed: then it starts again).
    let stderr = String::from_utf8_lossy(&o.stderr);
    if interrupted_runs > 0 {
        assert!(
            stderr.contains("resuming interrupted run")
                || stderr.contains("restarting interrupted run"),
            "{stderr}"
        );
    }
    assert_eq!(complete(&out).len(), 4);
    for (d, before) in first_done.iter().zip(&finished_before) {
        assert_eq!(
            &std::fs::read_to_string(d.join("eval.csv")).unwrap(),
            before,
            "a finished run is not rerun"
        );
    }
    let table = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        table.contains("| mbpo | 2 |") && table.contains("| sac | 2 |"),
        "{table}"
    );
    let decoder = png::Decoder::new(std::fs::File::open(out.join("curves.png")).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (1000, 640));
    assert!(out.join("mbpo/seed0/model.csv").is_file());

    // A different experiment in the same folder is refused.
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args([
            "experiment",
            "compare",
            "--env",
            "InvertedPendulum-v5",
            "--seeds",
            "3",
            "--steps",
            "300",
        ])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("holds a different experiment"), "{err}");

    // The same experiment with one more seed keeps the four runs and adds two.
    let o = experiment_with_seeds(&out, 3).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("adding seeds 2..2"), "{stderr}");
    assert!(stdout.contains("= 6 runs (4 already done)"), "{stdout}");
    for variant in ["mbpo", "sac"] {
        assert!(out.join(variant).join("seed2/.complete").is_file());
    }
    let table = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        table.contains("| mbpo | 3 |") && table.contains("| sac | 3 |"),
        "{table}"
    );
    // Seeds are never taken away.
    let o = experiment(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("with 3 seeds; seeds can be added"), "{err}");

    // A larger budget: every run trains on from its end, to the bytes of a run started with it.
    let o = experiment_sized(&out, 3, 500).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("from 300 to 500 steps per run"), "{stderr}");
    assert!(stdout.contains("= 6 runs (0 already done)"), "{stdout}");
    assert!(stderr.contains("training finished run"), "{stderr}");
    let direct = tmp("direct-500");
    let mut train = Command::new(env!("CARGO_BIN_EXE_dembpo"));
    train
        .args(["train", "--algo", "mbpo", "--env", "InvertedPendulum-v5"])
        .args(["--steps", "500", "--seed", "1", "--quiet"])
        .args(["--out", direct.to_str().unwrap()])
        .args(TINY);
    let o = train.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for file in ["eval.csv", "progress.csv", "model.csv"] {
        assert_eq!(
            std::fs::read(out.join("mbpo/seed1").join(file)).unwrap(),
            std::fs::read(direct.join(file)).unwrap(),
            "{file} of the raised run and of the 500-step run"
        );
    }
    let table = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        table.contains(" | 500 |"),
        "the table ends at the new budget: {table}"
    );
    // and a budget is never lowered
    let o = experiment_sized(&out, 3, 300).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("with 500 steps per run; the budget can be raised (--steps 500 or more)"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&direct);
}

#[test]
fn experiment_bad_input() {
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_dembpo"))
            .arg("experiment")
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&["compare", "--steps", "10", "--only", "dembpo,ppo"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: --only ppo: no such variant in Compare; valid: dembpo, mbpo, bmpo, usbpo, sac"
    );
    let o = run(&["weighting", "--steps", "0"]);
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: --steps must be at least 1"
    );
    let o = run(&["ablation", "--steps", "10", "--env", "Hopper-v4"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("did you mean 'Hopper-v5'?"));
    // a --set that one variant's runs would refuse is said once, before anything is written
    // (it used to start every run and report each as failed)
    let out = std::env::temp_dir().join(format!("dembpo-exp-bad-set-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = run(&[
        "compare",
        "--steps",
        "10",
        "--set",
        "model_based.stage2_batch=0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: variant dembpo: model_based.stage2_batch must be at least 1"
    );
    assert!(
        !out.exists(),
        "a refused experiment wrote {}",
        out.display()
    );
}
