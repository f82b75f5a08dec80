//! Issue 18, artifacts of a run: a `dembpo train` stopped with Ctrl-C (SIGINT) after its first
//! checkpoint and evaluations has a usable policy — `weights/latest/` beside its newest
//! checkpoint, `weights/best/` with its best evaluation's actor — which `dembpo eval` and
//! `dembpo export` read (`--best` for the best one), and `export --checkpoint` gives the same
//! networks. `eval` writes per-episode returns and samples with `--stochastic`. Resumed to the
//! end, the run keeps the best of all its evaluations.

mod common;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{dembpo_bin, tmp};

/// SAC with small networks on InvertedPendulum: evaluations every 250 steps, checkpoints every 500.
const SAC: &[&str] = &[
    "--algo",
    "sac",
    "--env",
    "InvertedPendulum-v5",
    "--steps",
    "1500",
    "--seed",
    "3",
    "--set",
    "train.init_steps=250",
    "--set",
    "train.eval_interval=250",
    "--set",
    "train.eval_episodes=2",
    "--set",
    "train.checkpoint_interval=500",
    "--set",
    "sac.hidden=[32,32]",
    "--set",
    "sac.batch_size=64",
];

fn dembpo(args: &[&str]) -> Output {
    Command::new(dembpo_bin()).args(args).output().unwrap()
}

fn ok(o: &Output, what: &str) -> String {
    assert!(
        o.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn refused(args: &[&str], message: &str) {
    let o = dembpo(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(
        err.contains(message),
        "{args:?}: expected '{message}' in {err}"
    );
}

/// `(step, mean return)` of every row of eval.csv.
fn evals(run: &Path) -> Vec<(u64, f64)> {
    let text = std::fs::read_to_string(run.join("eval.csv")).unwrap_or_default();
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let mut cells = l.split(',');
            Some((cells.next()?.parse().ok()?, cells.next()?.parse().ok()?))
        })
        .collect()
}

/// The first evaluation with the highest mean.
fn best(evals: &[(u64, f64)]) -> (u64, f64) {
    evals
        .iter()
        .copied()
        .fold((0, f64::NEG_INFINITY), |b, e| if e.1 > b.1 { e } else { b })
}

/// `step` and `eval_return` of a snapshot.toml.
fn snapshot(dir: &Path) -> (u64, Option<f64>) {
    let text = std::fs::read_to_string(dir.join("snapshot.toml")).unwrap();
    let value = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{key} = ")).map(str::to_string))
    };
    (
        value("step").unwrap().parse().unwrap(),
        value("eval_return").map(|v| v.parse().unwrap()),
    )
}

/// The mean of a `--returns` file, checking its shape.
fn mean_return(path: &Path, episodes: usize) -> f64 {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("episode,seed,return,length"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), episodes, "{text}");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0], i.to_string());
        // The evaluation seeds of the training loop: run seed 3 + 1 000 000 + i.
        assert_eq!(r[1], (1_000_003 + i).to_string());
        assert!(r[3].parse::<u64>().unwrap() >= 1);
    }
    rows.iter()
        .map(|r| r[2].parse::<f64>().unwrap())
        .sum::<f64>()
        / episodes as f64
}

fn same_file(a: &Path, b: &Path) {
    assert!(
        std::fs::read(a).unwrap() == std::fs::read(b).unwrap(),
        "{} and {} differ",
        a.display(),
        b.display()
    );
}

/// Core inference against the loop's shell inference over the same episodes (as cli_eval).
fn close(core: f64, shell: f64) -> bool {
    (core - shell).abs() <= 0.02 * shell.abs() + 1.0
}

#[test]
fn a_run_stopped_with_ctrl_c_is_exported_and_evaluated_and_keeps_its_best_policy() {
    let run = tmp("artifacts", "run");
    let out = tmp("artifacts", "out");
    std::fs::create_dir_all(&out).unwrap();
    let run_s = run.to_str().unwrap();
    let mut child = Command::new(dembpo_bin())
        .arg("train")
        .args(SAC)
        .args(["--quiet", "--out", run_s])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Until the first checkpoint (step 500) and two evaluations are on disk.
    let t0 = Instant::now();
    while !(run.join("weights/latest/snapshot.toml").is_file() && evals(&run).len() >= 2) {
        assert!(child.try_wait().unwrap().is_none(), "the run ended first");
        assert!(t0.elapsed() < Duration::from_secs(300), "no checkpoint");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let step: u64 = err
        .split("interrupted by SIGINT at step ")
        .nth(1)
        .and_then(|s| s.split(';').next())
        .unwrap_or_else(|| panic!("{err}"))
        .parse()
        .unwrap();
    assert!(step < 1500, "stopped before the end: {err}");
    assert!(!run.join("weights/actor.dcw").exists(), "not finished");

    // weights/latest/: the checkpoint the signal wrote.
    let latest = run.join("weights/latest");
    assert_eq!(snapshot(&latest), (step, None));
    let ckpt = run.join(format!("checkpoints/step-{step:012}.ckpt"));
    let from_ckpt = out.join("from-checkpoint");
    ok(
        &dembpo(&[
            "export",
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--out",
            from_ckpt.to_str().unwrap(),
        ]),
        "export --checkpoint",
    );
    let exported = out.join("exported");
    ok(
        &dembpo(&[
            "export",
            "--run",
            run_s,
            "--out",
            exported.to_str().unwrap(),
        ]),
        "export --run",
    );
    for file in ["actor.dcw", "actor.safetensors"] {
        same_file(&from_ckpt.join(file), &latest.join(file));
        same_file(&exported.join(file), &latest.join(file));
    }
    let returns = out.join("returns.csv");
    let said = ok(
        &dembpo(&[
            "eval",
            "--run",
            run_s,
            "--episodes",
            "3",
            "--seed",
            "3",
            "--returns",
            returns.to_str().unwrap(),
        ]),
        "eval --run",
    );
    assert!(said.contains("weights/latest/actor.dcw"), "{said}");
    assert!(said.contains("over 3 deterministic episodes"), "{said}");
    mean_return(&returns, 3);

    // weights/best/: the actor of the best evaluation so far, and what it returns.
    let history = evals(&run);
    assert!(history.iter().all(|e| e.0 <= step));
    let (best_step, best_return) = best(&history);
    let best_dir = run.join("weights/best");
    assert_eq!(snapshot(&best_dir), (best_step, Some(best_return)));
    let said = ok(
        &dembpo(&[
            "eval",
            "--run",
            run_s,
            "--best",
            "--episodes",
            "2",
            "--seed",
            "3",
            "--returns",
            returns.to_str().unwrap(),
        ]),
        "eval --best",
    );
    assert!(said.contains("weights/best/actor.dcw"), "{said}");
    let core = mean_return(&returns, 2);
    assert!(
        close(core, best_return),
        "best policy: {core} through the core, {best_return} in eval.csv at step {best_step}"
    );
    let exported_best = out.join("best");
    ok(
        &dembpo(&[
            "export",
            "--run",
            run_s,
            "--best",
            "--out",
            exported_best.to_str().unwrap(),
        ]),
        "export --best",
    );
    assert_eq!(std::fs::read_dir(&exported_best).unwrap().count(), 2);
    same_file(
        &exported_best.join("actor.dcw"),
        &best_dir.join("actor.dcw"),
    );

    // --stochastic: sampled actions, repeatable for a seed, unlike the mean's.
    let trajectory = |name: &str, extra: &[&str]| {
        let path = out.join(name);
        let mut args = vec![
            "eval",
            "--run",
            run_s,
            "--episodes",
            "1",
            "--trajectory",
            path.to_str().unwrap(),
        ];
        args.extend(extra);
        let said = ok(&dembpo(&args), "eval --trajectory");
        (said, std::fs::read_to_string(&path).unwrap())
    };
    let (said, sampled) = trajectory("s1.csv", &["--stochastic"]);
    assert!(said.contains("over 1 stochastic episodes"), "{said}");
    assert_eq!(trajectory("s2.csv", &["--stochastic"]).1, sampled);
    let (_, mean) = trajectory("d.csv", &[]);
    let first_action = |csv: &str| {
        csv.lines()
            .nth(1)
            .unwrap()
            .split(',')
            .nth(6)
            .unwrap()
            .to_string()
    };
    assert_ne!(first_action(&sampled), first_action(&mean));

    // Resumed to the end: the final weights, and the best of every evaluation.
    ok(
        &dembpo(&["train", "--quiet", "--resume", run_s]),
        "train --resume",
    );
    assert!(run.join("weights/actor.dcw").is_file());
    assert_eq!(snapshot(&latest), (1500, None));
    let (best_step, best_return) = best(&evals(&run));
    assert_eq!(snapshot(&best_dir), (best_step, Some(best_return)));
    let said = ok(
        &dembpo(&["eval", "--run", run_s, "--episodes", "1"]),
        "eval --run (finished)",
    );
    assert!(
        said.contains(&format!("{}/actor.dcw", run.join("weights").display())),
        "{said}"
    );

    // A folder without weights, and --best without --run.
    let bare = out.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::copy(run.join("config.toml"), bare.join("config.toml")).unwrap();
    // a run folder gets its lock file when the run starts (a folder without one is a copy of a
    // run's logs, as results/ keeps)
    std::fs::write(bare.join("run.lock"), "").unwrap();
    let bare_s = bare.to_str().unwrap();
    refused(
        &["eval", "--run", bare_s],
        &format!("{bare_s} has no exported networks: the run has not reached its first checkpoint"),
    );
    refused(
        &["eval", "--run", bare_s, "--best"],
        &format!("{bare_s} has no weights/best/: no evaluation of the run has finished yet"),
    );
    refused(
        &["export", "--run", bare_s, "--best", "--sizes"],
        "has no weights/best/",
    );
    refused(
        &[
            "eval",
            "--policy",
            "x.dcw",
            "--env",
            "InvertedPendulum-v5",
            "--best",
        ],
        "the argument '--policy <POLICY>' cannot be used with '--best' (see --help)",
    );
    let _ = std::fs::remove_dir_all(&run);
    let _ = std::fs::remove_dir_all(&out);
}
