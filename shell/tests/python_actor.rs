//! Issue 18, Python users: a run's exported `actor.safetensors` loads with the real `safetensors`
//! package (0.8.0, in a hash-pinned virtual environment that `scripts/venv.sh` creates once under
//! `.venv-safetensors/`, so a second run needs no network), its metadata holds what rebuilding the
//! network needs, and the numpy snippet of `docs/python.md` — read from the document, not copied —
//! gives the actions `dembpo eval` wrote into its `--trajectory` file for the same observations.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{dembpo_bin, tmp};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn dembpo(args: &[&str]) -> Output {
    Command::new(dembpo_bin()).args(args).output().unwrap()
}

fn ok(o: &Output, what: &str) -> String {
    assert!(
        o.status.success(),
        "{what}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The pinned interpreter (created on the first call).
fn python() -> PathBuf {
    let o = Command::new("bash")
        .arg(root().join("scripts/venv.sh"))
        .args(["safetensors", "fixtures/requirements-safetensors.txt"])
        .current_dir(root())
        .output()
        .unwrap();
    PathBuf::from(ok(&o, "scripts/venv.sh").trim())
}

/// The first ```python block of docs/python.md.
fn snippet() -> String {
    let doc = std::fs::read_to_string(root().join("docs/python.md")).unwrap();
    let start = doc
        .find("```python\n")
        .expect("a python block in docs/python.md")
        + 10;
    let len = doc[start..].find("```").unwrap();
    doc[start..start + len].to_string()
}

/// Runs after the snippet: prints the metadata as JSON, then compares the snippet's actions for
/// the trajectory's observations with the actions dembpo wrote.
const CHECK: &str = r#"
import csv, sys
path, trajectory = sys.argv[1], sys.argv[2]
with safe_open(path, framework="np") as f:
    print(json.dumps(f.metadata(), sort_keys=True))
rows = list(csv.DictReader(open(trajectory)))
obs_cols = [c for c in rows[0] if c.startswith("obs_")]
act_cols = [c for c in rows[0] if c.startswith("action_")]
obs = np.array([[float(r[c]) for c in obs_cols] for r in rows], np.float32)
want = np.array([[float(r[c]) for c in act_cols] for r in rows], np.float32)
policy = load_actor(path)
batch = policy(obs)
single = np.stack([policy(o) for o in obs])
print(f"rows {len(rows)} max_abs_diff {float(np.abs(batch - want).max()):.3e} "
      f"batch_vs_single {float(np.abs(batch - single).max()):.3e}")
"#;

#[test]
fn the_exported_actor_runs_in_numpy_as_dembpo_eval_runs_it() {
    let run = tmp("python", "run");
    let run_s = run.to_str().unwrap();
    // Hopper: three action dimensions, so the head's mean/log-std split is exercised.
    ok(
        &dembpo(&[
            "train",
            "--algo",
            "sac",
            "--env",
            "Hopper-v5",
            "--steps",
            "600",
            "--seed",
            "4",
            "--quiet",
            "--out",
            run_s,
            "--set",
            "train.init_steps=300",
            "--set",
            "train.eval_interval=600",
            "--set",
            "train.eval_episodes=1",
            "--set",
            "sac.hidden=[64,48]",
            "--set",
            "sac.batch_size=64",
        ]),
        "train",
    );
    let trajectory = run.join("trajectory.csv");
    ok(
        &dembpo(&[
            "eval",
            "--run",
            run_s,
            "--episodes",
            "2",
            "--trajectory",
            trajectory.to_str().unwrap(),
        ]),
        "eval",
    );

    let script = run.join("check.py");
    std::fs::write(&script, format!("{}\n{CHECK}", snippet())).unwrap();
    let actor = run.join("weights/actor.safetensors");
    let o = Command::new(python())
        .arg(&script)
        .arg(&actor)
        .arg(&trajectory)
        .output()
        .unwrap();
    let out = ok(&o, "python check");
    let mut lines = out.lines();
    let meta = lines.next().unwrap();
    for entry in [
        r#""action_dim": "3""#,
        r#""action_offset": "[0,0,0]""#,
        r#""action_scale": "[1,1,1]""#,
        r#""activation": "relu""#,
        r#""algo": "sac""#,
        r#""env": "Hopper-v5""#,
        r#""kind": "tanh_gaussian_actor""#,
        r#""layers": "[11,64,48,6]""#,
        r#""log_std_max": "2""#,
        r#""log_std_min": "-20""#,
        r#""obs_dim": "11""#,
        r#""observation_normalizer": "none (the actor reads raw observations)""#,
        r#""step": "600""#,
    ] {
        assert!(meta.contains(entry), "{entry} not in the metadata {meta}");
    }
    let stats: Vec<&str> = lines.next().unwrap().split_whitespace().collect();
    eprintln!("{}", stats.join(" "));
    let rows: usize = stats[1].parse().unwrap();
    let diff: f64 = stats[3].parse().unwrap();
    let batch_vs_single: f64 = stats[5].parse().unwrap();
    assert!(rows > 2, "two episodes of Hopper: {rows} rows");
    // dembpo-core's f32 inference against numpy's float32 BLAS: the same network, a different
    // summation order.
    assert!(diff < 1e-5, "actions differ by {diff}");
    assert!(batch_vs_single < 1e-5, "{batch_vs_single}");
    let _ = std::fs::remove_dir_all(&run);
}
