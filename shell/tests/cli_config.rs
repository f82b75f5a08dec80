//! `dembpo config show`: the resolved configuration, layered defaults ← preset ← file ← flags ←
//! `--set`, printed as TOML that `--config` reads back unchanged.

use std::process::{Command, Output};

fn dembpo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn show_resolves_presets_and_round_trips() {
    let o = dembpo(&[
        "config",
        "show",
        "--algo",
        "dembpo",
        "--env",
        "Ant-v5",
        "--lambda",
        "inverted",
        "--set",
        "model_based.real_ratio=0.1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    for line in [
        "algo = \"dembpo\"",
        "observation = \"mbpo-truncated\"",
        "horizon = [20, 100, 1, 25]",
        "lambda = \"inverted\"",
        "real_ratio = 0.1",
        "target_entropy = -4.0",
        "rollout = \"adaptive-split\"",
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "missing {line:?} in\n{text}"
        );
    }
    let file = std::env::temp_dir().join(format!("dembpo-config-{}.toml", std::process::id()));
    std::fs::write(&file, &text).unwrap();
    let again = dembpo(&["config", "show", "--config", file.to_str().unwrap()]);
    assert_eq!(
        String::from_utf8(again.stdout).unwrap(),
        text,
        "the printed configuration reads back unchanged"
    );
    let _ = std::fs::remove_file(file);
}

#[test]
fn show_reports_bad_keys_and_values() {
    let o = dembpo(&[
        "config",
        "show",
        "--algo",
        "dembpo",
        "--set",
        "model_based.rolout=forward",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with(
            "error: unknown setting 'model_based.rolout' (did you mean 'model_based.rollout'?); \
             valid in [model_based]: model_train_freq,"
        ),
        "{err}"
    );
    let o = dembpo(&[
        "config",
        "show",
        "--algo",
        "dembpo",
        "--set",
        "model_based.horizon=[20,150,0,15]",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("model_based.horizon = [20, 150, 0, 15]"));
    let o = dembpo(&["config", "show", "--algo", "mbpoo"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("(did you mean 'mbpo'?)"));
}

#[test]
fn a_model_pool_that_would_not_fit_is_refused() {
    let out = std::env::temp_dir().join(format!("dembpo-pool-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = dembpo(&[
        "train",
        "--algo",
        "mbpo",
        "--env",
        "Humanoid-v5",
        "--steps",
        "10",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "observation=\"full\"",
        "--set",
        "model_based.rollout_batch=1000000",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("the model pool would need 332.9 GiB (125000000 transitions of 715 floats), more than model_based.max_pool_bytes = 16.0 GiB"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
