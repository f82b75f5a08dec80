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
    // ⚠ The loop seeds its evaluation episodes from the run's seed (2); `eval` defaults to 0.
    let o = dembpo(&[
        "eval",
        "--run",
        run.to_str().unwrap(),
        "--episodes",
        "3",
        "--seed",
        "2",
    ]);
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
        "--seed",
        "2",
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

    firmware_exports(&run, &out);
    let _ = std::fs::remove_dir_all(&run);
    let _ = std::fs::remove_dir_all(&out);
}

/// Issue 20 on the model-based run: the per-step trajectory of `eval`, the C arrays of every
/// network the C ABI runs, the checkpoint export, and their refusals.
fn firmware_exports(run: &Path, out: &Path) {
    let run_s = run.to_str().unwrap();
    let traj = out.join("trajectory.csv");
    let o = dembpo(&[
        "eval",
        "--run",
        run_s,
        "--episodes",
        "2",
        "--trajectory",
        traj.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&traj).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "episode,step,obs_0,obs_1,obs_2,obs_3,action_0,reward,terminated,truncated"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|r| r.len() == 10));
    // Two episodes, each numbered from step 0 and ended by its last row.
    let ends: Vec<&Vec<&str>> = rows.iter().filter(|r| r[8] == "1" || r[9] == "1").collect();
    assert_eq!(ends.len(), 2, "{text}");
    assert_eq!((rows[0][0], rows[0][1]), ("0", "0"));
    assert_eq!(rows.last().unwrap()[0], "1");
    // Actions are in the environment's units (±3).
    assert!(
        rows.iter()
            .all(|r| r[6].parse::<f32>().unwrap().abs() <= 3.0)
    );
    // The episodes' rewards add up to the returns eval prints.
    let total: f64 = rows.iter().map(|r| r[7].parse::<f64>().unwrap()).sum();
    assert!(
        (total / 2.0 - eval_return(&o)).abs() < 0.05,
        "{total} vs {}",
        eval_return(&o)
    );

    let arrays = out.join("c");
    let o = dembpo(&[
        "export",
        "--run",
        run_s,
        "--c-array",
        arrays.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("skipped reverse_policy: the C ABI has no engine for it"),
        "{said}"
    );
    let mut files: Vec<String> = std::fs::read_dir(&arrays)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "actor.c",
            "actor.h",
            "backward_model.c",
            "backward_model.h",
            "dembpo_config.h",
            "forward_model.c",
            "forward_model.h"
        ]
    );
    let config = std::fs::read_to_string(arrays.join("dembpo_config.h")).unwrap();
    // The actor is 4 -> 256 -> 256 -> 2, the models 5 -> 32 -> 32 -> 10 with 7 members.
    for define in [
        "#define DEMBPO_ACTOR_MAX_LAYERS 3\n",
        "#define DEMBPO_ACTOR_MAX_WIDTH 256\n",
        "#define DEMBPO_ENSEMBLE_MAX_LAYERS 3\n",
        "#define DEMBPO_ENSEMBLE_MAX_WIDTH 32\n",
    ] {
        assert!(config.contains(define), "{define} in:\n{config}");
    }
    let header = std::fs::read_to_string(arrays.join("forward_model.h")).unwrap();
    assert!(header.contains("#define DEMBPO_FORWARD_MODEL_OBS_DIM 4\n"));
    assert!(header.contains("#define DEMBPO_FORWARD_MODEL_TARGET_DIM 5\n"));

    // The final checkpoint holds the networks the run wrote into weights/.
    let ckpt = std::fs::read_dir(run.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .max()
        .unwrap();
    let from_ckpt = out.join("from-checkpoint");
    let o = dembpo(&[
        "export",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--out",
        from_ckpt.to_str().unwrap(),
        "--sizes",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for name in ["actor", "forward_model", "backward_model", "reverse_policy"] {
        let file = format!("{name}.dcw");
        assert_eq!(
            std::fs::read(from_ckpt.join(&file)).unwrap(),
            std::fs::read(run.join("weights").join(&file)).unwrap(),
            "{file}"
        );
    }
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("reverse_policy   reverse"), "{table}");

    // Refusals: one line, exit 2.
    let refused = |args: &[&str], message: &str| {
        let o = dembpo(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.contains(message),
            "{args:?}: expected '{message}' in {err}"
        );
    };
    refused(
        &["export", "--run", run_s],
        "the following required arguments were not provided: <--out <OUT>|--c-array <DIR>|--sizes> (see --help)",
    );
    let bare = out.join("unfinished");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::copy(run.join("config.toml"), bare.join("config.toml")).unwrap();
    // a run folder gets its lock file when the run starts (a folder without one is a copy of a
    // run's logs, as results/ keeps)
    std::fs::write(bare.join("run.lock"), "").unwrap();
    refused(
        &[
            "export",
            "--run",
            bare.to_str().unwrap(),
            "--c-array",
            arrays.to_str().unwrap(),
        ],
        "has no exported networks: the run has not reached its first checkpoint (weights/latest/ is written with each one; export a checkpoint with --checkpoint FILE)",
    );
    let mut bytes = std::fs::read(&ckpt).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    let bad = out.join("corrupt.ckpt");
    std::fs::write(&bad, bytes).unwrap();
    refused(
        &["export", "--checkpoint", bad.to_str().unwrap(), "--sizes"],
        "corrupt checkpoint",
    );
}
