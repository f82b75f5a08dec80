//! `dembpo train` configuration handling: the resolved config.toml round-trips through
//! `--config`, `--set` overrides apply, and bad input is one line on stderr with exit code 2.

use std::path::PathBuf;
use std::process::{Command, Output};

fn dembpo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(args)
        .output()
        .expect("run dembpo")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-saccli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn error_line(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .rfind(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_string()
}

#[test]
fn config_round_trips_and_overrides_apply() {
    let (a, b) = (tmp("a"), tmp("b"));
    let o = dembpo(&[
        "train",
        "--algo",
        "sac",
        "--env",
        "InvertedPendulum-v5",
        "--steps",
        "300",
        "--set",
        "train.init_steps=200",
        "--set",
        "train.eval_interval=150",
        "--set",
        "train.eval_episodes=1",
        "--set",
        "sac.hidden=[32, 32]",
        "--set",
        "sac.batch_size=64",
        "--quiet",
        "--out",
        a.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let config = std::fs::read_to_string(a.join("config.toml")).unwrap();
    for want in [
        "algo = \"sac\"",
        "steps = 300",
        "init_steps = 200",
        "hidden = [32, 32]",
        "target_entropy = -1.0",
    ] {
        assert!(config.contains(want), "{want} missing from\n{config}");
    }
    let eval = std::fs::read_to_string(a.join("eval.csv")).unwrap();
    assert_eq!(
        eval.lines().count(),
        3,
        "evaluations at 150 and 300:\n{eval}"
    );
    // the run folder's config reproduces the run
    let o = dembpo(&[
        "train",
        "--config",
        a.join("config.toml").to_str().unwrap(),
        "--quiet",
        "--out",
        b.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for file in ["config.toml", "progress.csv", "eval.csv"] {
        assert_eq!(
            std::fs::read(a.join(file)).unwrap(),
            std::fs::read(b.join(file)).unwrap(),
            "{file}"
        );
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let out = tmp("bad");
    let out = out.to_str().unwrap();
    let cases: [(&[&str], &str); 5] = [
        (&["--algo", "ppo"], "error: unknown algorithm 'ppo'"),
        (
            &["--set", "train.init_step=3"],
            "unknown setting 'train.init_step' (did you mean 'train.init_steps'?)",
        ),
        (&["--set", "steps=0"], "error: steps must be at least 1"),
        (&["--set", "nonsense"], "expected key=value"),
        (
            &["--env", "Hoper-v5"],
            "error: unknown environment 'Hoper-v5' (did you mean 'Hopper-v5'?)",
        ),
    ];
    for (args, want) in cases {
        let mut all = vec!["train", "--quiet", "--steps", "10", "--out", out];
        all.extend(args);
        let o = dembpo(&all);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let line = error_line(&o);
        assert!(line.contains(want), "{args:?}: {line}");
        assert_eq!(
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .filter(|l| l.starts_with("error"))
                .count(),
            1
        );
    }
    assert!(
        !std::path::Path::new(out).exists(),
        "no folder for a refused run"
    );
    let o = dembpo(&[
        "train",
        "--config",
        "/nonexistent/x.toml",
        "--quiet",
        "--out",
        out,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).starts_with("error: cannot read config file /nonexistent/x.toml"));
}
