//! scripts/collect-results.sh on copies of a real run (fixtures/runs/hopper-dembpo): a run
//! collected before is never shortened by a folder that is behind it (a lost run started
//! again), and a folder that is not the same run is refused with the line where they differ.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{dembpo_bin, ok, stderr, tmp};

const FILES: [&str; 4] = ["config.toml", "eval.csv", "progress.csv", "model.csv"];

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A run folder `runs/dembpo/seed0` holding the fixture's files, each cut to its first
/// `keep(file)` lines.
fn run_copy(runs: &Path, keep: impl Fn(&str) -> usize) -> PathBuf {
    let run = runs.join("dembpo/seed0");
    fs::create_dir_all(&run).unwrap();
    for f in FILES {
        let text = fs::read_to_string(repo().join("fixtures/runs/hopper-dembpo").join(f)).unwrap();
        let lines: Vec<&str> = text.lines().take(keep(f)).collect();
        fs::write(run.join(f), lines.join("\n") + "\n").unwrap();
    }
    run
}

fn collect(results: &Path, args: &[&Path], replace: bool) -> Output {
    let mut cmd = Command::new("bash");
    cmd.arg(repo().join("scripts/collect-results.sh"));
    if replace {
        cmd.arg("--replace");
    }
    cmd.args(args)
        .arg("study")
        .env("DEMBPO_RESULTS_DIR", results)
        .env("DEMBPO_BIN", dembpo_bin())
        .output()
        .unwrap()
}

fn read(p: PathBuf) -> String {
    fs::read_to_string(p).unwrap()
}

#[test]
fn keeps_a_longer_copy_and_refuses_another_run() {
    let dir = tmp("collect", "guard");
    let results = dir.join("results");
    let copy = results.join("study/dembpo/seed0");

    // the whole run, collected first: its files and a table land in results/
    let full = dir.join("full");
    run_copy(&full, |_| usize::MAX);
    ok(&collect(&results, &[&full], false), "first collection");
    let eval = read(copy.join("eval.csv"));
    assert_eq!(eval.lines().count(), 4, "{eval}");
    assert!(results.join("study/results.md").is_file());

    // the same run started again, 1 of 3 evaluations in: results' copy stays whole
    let behind = dir.join("behind");
    run_copy(&behind, |f| if f == "config.toml" { usize::MAX } else { 2 });
    let o = collect(&results, &[&behind], false);
    ok(&o, "collection of a run that is behind");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("kept results/study/dembpo/seed0 (3 evaluations)")
            && out.contains("has 1 so far"),
        "{out}"
    );
    assert_eq!(read(copy.join("eval.csv")), eval);
    assert_eq!(
        read(copy.join("progress.csv")),
        read(repo().join("fixtures/runs/hopper-dembpo/progress.csv"))
    );

    // another run: its second evaluation's return differs in the last digit
    let other = dir.join("other");
    let run = run_copy(&other, |_| usize::MAX);
    let changed = eval.replacen("75.55557469492493", "75.55557469492494", 1);
    assert_ne!(changed, eval);
    fs::write(run.join("eval.csv"), &changed).unwrap();
    let o = collect(&results, &[&other], false);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("eval.csv and results/study/dembpo/seed0/eval.csv differ at line 3")
            && err.contains("collect with --replace"),
        "{err}"
    );
    assert_eq!(
        read(copy.join("eval.csv")),
        eval,
        "a refused collection changes nothing"
    );

    // --replace takes the other run
    ok(
        &collect(&results, &[&other], true),
        "collection with --replace",
    );
    assert_eq!(read(copy.join("eval.csv")), changed);
    let _ = fs::remove_dir_all(&dir);
}
