//! End-to-end runs of `dembpo env …` and `dembpo train` on tiny budgets, including the errors a
//! user sees for bad input (one line on stderr, exit code 2).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dembpo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(args)
        .output()
        .expect("run dembpo")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The last stderr line (MuJoCo may print model-compiler warnings before it).
fn error_line(o: &Output) -> String {
    stderr(o)
        .lines()
        .rfind(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_string()
}

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/envs")
        .join(rel)
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn env_list_shows_every_environment() {
    let o = dembpo(&["env", "list"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8(o.stdout).unwrap();
    for (id, obs, act) in [
        ("Hopper-v5", 11, 3),
        ("Ant-v5", 105, 8),
        ("Humanoid-v5", 348, 17),
    ] {
        let line = out
            .lines()
            .find(|l| l.starts_with(id))
            .unwrap_or_else(|| panic!("{id} missing:\n{out}"));
        let cols: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(
            (cols[1], cols[2]),
            (obs.to_string().as_str(), act.to_string().as_str()),
            "{line}"
        );
    }
    assert_eq!(out.lines().count(), 8, "header + 7 environments");
}

#[test]
fn replay_reproduces_the_gymnasium_fixture() {
    let dir = tmp("replay");
    let out = dir.join("out.csv");
    let traj = fixture("Hopper-v5/traj0");
    let o = dembpo(&[
        "env",
        "replay",
        "--env",
        "Hopper-v5",
        "--init",
        traj.join("init.csv").to_str().unwrap(),
        "--actions",
        traj.join("actions.csv").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let got = std::fs::read_to_string(&out).unwrap();
    let want = std::fs::read_to_string(traj.join("expected.csv")).unwrap();
    assert_eq!(got.lines().next(), want.lines().next(), "same header");
    assert_eq!(got.lines().count(), want.lines().count());
    for (g, w) in got.lines().zip(want.lines()).skip(1) {
        let g: Vec<f64> = g.split(',').map(|v| v.parse().unwrap()).collect();
        let w: Vec<f64> = w.split(',').map(|v| v.parse().unwrap()).collect();
        for (a, b) in g.iter().zip(&w) {
            assert!(
                (a - b).abs() <= 1e-8 || (a - b).abs() <= 1e-8 * b.abs(),
                "{a} vs {b}"
            );
        }
    }
    // At least 12 significant digits per value.
    let first_obs = got.lines().nth(1).unwrap().split(',').nth(4).unwrap();
    let mantissa: String = first_obs
        .split('e')
        .next()
        .unwrap()
        .chars()
        .filter(|c| c.is_ascii_digit())
        .collect();
    assert!(mantissa.len() >= 12, "{first_obs}");
}

#[test]
fn replay_bad_input_errors() {
    let dir = tmp("replay-bad");
    let init = dir.join("init.csv");
    let actions = dir.join("actions.csv");
    std::fs::write(&init, "0,1.25,0,0,0,0,0,0,0,0,0,0\n").unwrap();
    let run = |env: &str, init: &Path, actions: &Path| {
        dembpo(&[
            "env",
            "replay",
            "--env",
            env,
            "--init",
            init.to_str().unwrap(),
            "--actions",
            actions.to_str().unwrap(),
        ])
    };

    // Unknown environment, with a suggestion.
    std::fs::write(&actions, "0,0,0\n").unwrap();
    let o = run("Hoper-v5", &init, &actions);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).starts_with(
        "error: unknown environment 'Hoper-v5' (did you mean 'Hopper-v5'?); valid ids:"
    ));

    // Action row of the wrong length.
    std::fs::write(&actions, "0,0,0\n0,0\n").unwrap();
    let o = run("Hopper-v5", &init, &actions);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        error_line(&o),
        "error: ACTIONS: row 2: action has 2 values, Hopper-v5 expects 3"
    );

    // NaN action.
    std::fs::write(&actions, "0,nan,0\n").unwrap();
    let o = run("Hopper-v5", &init, &actions);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        error_line(&o),
        "error: ACTIONS: row 1: action value 1 is NaN; actions must be finite (no NaN or infinity)"
    );

    // Not a number.
    std::fs::write(&actions, "action_0,action_1,action_2\n0,zero,0\n").unwrap();
    let o = run("Hopper-v5", &init, &actions);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        error_line(&o),
        format!(
            "error: {}, line 2: 'zero' is not a number",
            actions.display()
        )
    );

    // Initial state of the wrong length.
    std::fs::write(&actions, "0,0,0\n").unwrap();
    std::fs::write(&init, "0,1.25,0\n").unwrap();
    let o = run("Hopper-v5", &init, &actions);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        error_line(&o),
        "error: INIT: the initial state has 3 values, Hopper-v5 needs 12 (qpos: 6, then qvel: 6)"
    );

    // Two rows in INIT.csv.
    std::fs::write(
        &init,
        "0,1.25,0,0,0,0,0,0,0,0,0,0\n0,1.25,0,0,0,0,0,0,0,0,0,0\n",
    )
    .unwrap();
    let o = run("Hopper-v5", &init, &actions);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        error_line(&o).ends_with(
            "holds 2 data rows; it must hold exactly one (qpos values, then qvel values)"
        )
    );

    // Missing file.
    let o = run("Hopper-v5", &dir.join("nope.csv"), &actions);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).starts_with(&format!(
        "error: cannot read {}",
        dir.join("nope.csv").display()
    )));
}

#[test]
fn train_writes_a_run_folder_and_refuses_to_overwrite() {
    let dir = tmp("train");
    let run = dir.join("run");
    let o = dembpo(&[
        "train",
        "--env",
        "InvertedPendulum-v5",
        "--steps",
        "300",
        "--seed",
        "1",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(
        config.contains("env = \"InvertedPendulum-v5\"") && config.contains("seed = 1"),
        "{config}"
    );
    let progress = std::fs::read_to_string(run.join("progress.csv")).unwrap();
    assert!(progress.starts_with("step,episode,episode/return"));
    assert!(
        progress.lines().count() > 5,
        "random play on the pendulum ends many episodes in 300 steps"
    );

    let o = dembpo(&[
        "train",
        "--env",
        "InvertedPendulum-v5",
        "--steps",
        "300",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        error_line(&o).contains("already exists and is not empty"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read_to_string(run.join("progress.csv")).unwrap(),
        progress,
        "nothing overwritten"
    );

    let o = dembpo(&[
        "train",
        "--env",
        "InvertedPendulum-v5",
        "--steps",
        "0",
        "--quiet",
        "--out",
        dir.join("zero").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        error_line(&o),
        "error: invalid value '0' for '--steps <STEPS>': must be at least 1, got 0 (see --help)"
    );
    let o = dembpo(&["train", "--steps", "-5"]);
    assert_eq!(o.status.code(), Some(2), "clap rejects a negative count");
}
