//! `dembpo experiment --backend slurm` on a real Slurm: the single-node cluster of
//! `scripts/slurm-dev.sh` (Debian's slurm-wlm and munge).
//!
//! CI (scripts/test.sh) brings the cluster up before the suite and takes it down after it, and
//! sets DEMBPO_REQUIRE_SLURM=1 so that these tests fail rather than skip. Run alone
//! (`cargo test --test slurm`), they bring it up themselves when it is not up and take it down
//! again when the last of them ends. They skip, loudly, only where Slurm cannot run at all: not
//! root (slurmd starts jobs as their owner), or Slurm missing with no apt-get to install it.
//!
//! - `experiment_on_slurm_runs_every_variant_and_collects`: the compare study's five variants as
//!   one job array, followed with `dembpo experiment status` until every run is done; then the
//!   same command again writes results.md and curves.png.
//! - `a_requeued_task_continues_byte_identically`: one run, stopped twice while it runs, once by
//!   SIGUSR1 to its batch shell (what Slurm sends before the time limit: the task requeues
//!   itself) and once by `scontrol requeue` (SIGTERM, as a preemption), ends with the same
//!   progress.csv, eval.csv and model.csv bytes as the same run done locally without a stop.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use common::{dembpo_bin, tmp};

/// Small enough for seconds per run, with every phase of every variant (model rounds, stage 2,
/// reverse rollouts, evaluations, checkpoints).
const TINY: [&str; 30] = [
    "--set",
    "train.init_steps=100",
    "--set",
    "train.eval_interval=200",
    "--set",
    "train.eval_episodes=1",
    "--set",
    "train.checkpoint_interval=500",
    "--set",
    "sac.hidden=[32,32]",
    "--set",
    "sac.batch_size=64",
    "--set",
    "model_based.model_train_freq=200",
    "--set",
    "model_based.rollout_batch=100",
    "--set",
    "model_based.updates_per_step=1",
    "--set",
    "model_based.model_hidden=[16,16]",
    "--set",
    "model_based.reverse_hidden=[16,16]",
    "--set",
    "model_based.members=3",
    "--set",
    "model_based.elites=2",
    "--set",
    "model_based.stage2_steps=5",
    "--set",
    "model_based.stage2_batch=64",
];

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/slurm-dev.sh")
}

fn slurm_conf() -> PathBuf {
    let dir =
        std::env::var_os("DEMBPO_SLURM_DIR").map_or("/tmp/dembpo-slurm".into(), PathBuf::from);
    dir.join("slurm.conf")
}

/// How many tests hold the cluster, and whether this process started it.
static CLUSTER: Mutex<(usize, bool)> = Mutex::new((0, false));

/// One test at a time submits to the cluster: its one node has only this machine's CPUs
/// (two in CI), so a test's jobs running beside another test's would wait behind them, and the
/// requeue test's waits would measure the other test rather than the requeue.
static TURN: Mutex<()> = Mutex::new(());

/// A test's hold on the cluster and its turn on it: the last one to let go takes down a cluster
/// this process brought up.
struct Cluster {
    _turn: MutexGuard<'static, ()>,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let mut c = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
        c.0 -= 1;
        if c.0 == 0 && c.1 {
            c.1 = false;
            let o = Command::new(script()).arg("down").output().unwrap();
            eprintln!(
                "slurm-dev.sh down: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            );
        }
    }
}

/// Why this platform cannot run Slurm at all, if it cannot.
fn cannot_run_slurm() -> Option<String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Some("not root (slurmd runs jobs as their owner)".into());
    }
    let found = |cmd: &str| {
        Command::new("sh")
            .args(["-c", &format!("command -v {cmd}")])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let installed = ["sbatch", "slurmctld", "slurmd", "munged"]
        .iter()
        .all(|c| found(c));
    if !installed && !found("apt-get") {
        return Some("Slurm is not installed and there is no apt-get to install it".into());
    }
    None
}

/// The cluster, up; `None` (after a loud message) when this platform cannot run Slurm and CI
/// did not ask for it.
fn cluster() -> Option<Cluster> {
    if let Some(why) = cannot_run_slurm() {
        assert!(
            std::env::var_os("DEMBPO_REQUIRE_SLURM").is_none(),
            "DEMBPO_REQUIRE_SLURM is set but Slurm cannot run here: {why}"
        );
        // straight to the file descriptor: libtest's capture would hide an eprintln of a test
        // that passes
        let _ = std::io::Write::write_all(
            &mut std::io::stderr(),
            format!(
                "\n*** SKIPPED: the Slurm tests need a machine that can run Slurm: {why} ***\n"
            )
            .as_bytes(),
        );
        return None;
    }
    let mut c = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    if c.0 == 0 {
        let up = Command::new(script()).arg("status").output().unwrap();
        if !up.status.success() {
            let start = Instant::now();
            let o = Command::new(script()).arg("up").output().unwrap();
            assert!(
                o.status.success(),
                "slurm-dev.sh up failed: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            eprintln!(
                "{} ({:.1} s)",
                String::from_utf8_lossy(&o.stderr).trim(),
                start.elapsed().as_secs_f64()
            );
            c.1 = true;
        }
    }
    c.0 += 1;
    // counted before waiting, so that the test before this one does not take the cluster down
    drop(c);
    let turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    Some(Cluster { _turn: turn })
}

/// A command against the development cluster.
fn cmd(program: &str) -> Command {
    let mut c = Command::new(program);
    c.env("SLURM_CONF", slurm_conf());
    c
}

fn dembpo() -> Command {
    cmd(&dembpo_bin())
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "{:?}: {}", o.status, text(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The cluster's queue with each job's state, the reason it waits and its begin time, to show
/// when a wait ran out.
fn queue() -> String {
    let o = cmd("squeue")
        .args(["--all", "--format=%.14i %.9T %.20r %.20S %.10M %j"])
        .output();
    match o {
        Ok(o) => format!("squeue:\n{}", text(&o)),
        Err(e) => format!("squeue could not run: {e}"),
    }
}

/// Every log of the experiment in `out`, to show when something went wrong.
fn logs(out: &Path) -> String {
    let mut s = String::new();
    let mut stack = vec![out.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() && !p.ends_with("checkpoints") && !p.ends_with("weights") {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "log" || x == "out") {
                s.push_str(&format!(
                    "--- {}\n{}",
                    p.display(),
                    std::fs::read_to_string(&p).unwrap_or_default()
                ));
            }
        }
    }
    s
}

fn status(out: &Path) -> String {
    ok(dembpo()
        .args(["experiment", "status", out.to_str().unwrap()])
        .output()
        .unwrap())
}

/// Polls `dembpo experiment status` until `done(first line)`, failing on a failed run or after
/// `limit`.
fn wait_status(out: &Path, limit: Duration, what: &str, done: impl Fn(&str) -> bool) -> String {
    let start = Instant::now();
    loop {
        let s = status(out);
        let first = s.lines().next().unwrap_or_default().to_string();
        assert!(
            !first.contains("failed"),
            "a run failed:\n{s}\n{}",
            logs(out)
        );
        if done(&first) {
            return s;
        }
        assert!(
            start.elapsed() < limit,
            "{what}: not within {limit:?}:\n{s}\n{}\n{}",
            queue(),
            logs(out)
        );
        std::thread::sleep(Duration::from_millis(250));
    }
}

#[test]
fn experiment_on_slurm_runs_every_variant_and_collects() {
    let Some(_cluster) = cluster() else { return };
    let out = tmp("slurm", "compare");
    let start = Instant::now();
    let experiment = || {
        let mut c = dembpo();
        c.args([
            "experiment",
            "compare",
            "--env",
            "InvertedPendulum-v5",
            "--seeds",
            "1",
            "--steps",
            "600",
            "--backend",
            "slurm",
            "--time",
            "20:00",
            "--mem",
            "1G",
            "--out",
            out.to_str().unwrap(),
        ])
        .args(TINY);
        c
    };
    let said = ok(experiment().output().unwrap());
    assert!(
        said.contains("submitted job ")
            && said.contains("array tasks 0-4 (5 run(s); 0 of 5 already done)"),
        "{said}"
    );
    // the script is a valid bash program, and asks for what preemption safety needs
    let job_sh = out.join("slurm/job.sh");
    ok(Command::new("bash")
        .arg("-n")
        .arg(&job_sh)
        .output()
        .unwrap());
    let script = std::fs::read_to_string(&job_sh).unwrap();
    for line in [
        "#SBATCH --requeue",
        "#SBATCH --signal=B:USR1@600",
        "#SBATCH --time=20:00",
    ] {
        assert!(script.contains(line), "{line} not in\n{script}");
    }

    // Not done yet: collect says which runs are not, and writes nothing.
    let o = dembpo()
        .args(["experiment", "collect", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("runs are not done (") && text(&o).contains("dembpo/seed0 "),
        "{}",
        text(&o)
    );
    assert!(!out.join("results.md").exists());

    let s = wait_status(&out, Duration::from_secs(240), "all five runs done", |l| {
        l.contains("5 runs (Slurm job(s) ") && l.ends_with(": 5 done")
    });
    println!("{s}");
    for (variant, task) in [
        ("dembpo", 0),
        ("mbpo", 1),
        ("bmpo", 2),
        ("usbpo", 3),
        ("sac", 4),
    ] {
        let line = s
            .lines()
            .find(|l| l.starts_with(&format!("{variant}/seed0 ")))
            .unwrap_or_else(|| panic!("no {variant} in\n{s}"));
        assert!(
            line.contains(" done ")
                && line.contains(&format!("_{task} "))
                && line.contains("at step 600"),
            "{line}"
        );
        assert!(out.join(variant).join("seed0/.complete").is_file());
    }
    // The same command again: nothing left to submit, so it writes the plots and the table.
    let said = ok(experiment().output().unwrap());
    assert!(said.contains("all 5 runs are done"), "{said}");
    let table = std::fs::read_to_string(out.join("results.md")).unwrap();
    for variant in ["dembpo", "mbpo", "bmpo", "usbpo", "sac"] {
        assert!(table.contains(&format!("| {variant} | 1 |")), "{table}");
    }
    let png = std::fs::read(out.join("curves.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    std::fs::remove_file(out.join("results.md")).unwrap();
    ok(dembpo()
        .args(["experiment", "collect", out.to_str().unwrap()])
        .output()
        .unwrap());
    assert!(out.join("results.md").is_file());
    println!(
        "slurm end-to-end: five runs submitted, run and collected in {:.1} s",
        start.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The last step in `progress.csv` of the run in `dir` (0 before its first episode).
fn last_step(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("progress.csv"))
        .ok()
        .and_then(|t| {
            t.lines()
                .last()
                .and_then(|l| l.split(',').next()?.parse().ok())
        })
        .unwrap_or(0)
}

fn squeue_state(job: &str) -> String {
    let o = cmd("squeue")
        .args(["--noheader", "--format=%T", "--jobs", job])
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout).trim().to_string()
}

/// Waits until `cond`, failing after `limit` with the logs of `out`.
fn wait_until(out: &Path, limit: Duration, what: &str, cond: impl Fn() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed() < limit,
            "{what}: not within {limit:?}\n{}\n{}\n{}",
            status(out),
            queue(),
            logs(out)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A requeued task is back in the queue, where it waits for its begin time: `cred_expire` after
/// the requeue, 10 s on the development cluster (`scripts/slurm-dev.sh`). It must not be started
/// sooner: a start within the second of the requeue finds the credential of the last start
/// still revoked on the node, and Slurm kills the job for good ("Job credential revoked").
fn back_in_the_queue(out: &Path, job: &str) {
    wait_until(
        out,
        Duration::from_secs(60),
        "the task back in the queue",
        || squeue_state(job) == "PENDING",
    );
}

#[test]
fn a_requeued_task_continues_byte_identically() {
    let Some(_cluster) = cluster() else { return };
    let steps = "4000";
    let experiment = |out: &Path, backend: &str| {
        let mut c = dembpo();
        c.args([
            "experiment",
            "compare",
            "--only",
            "mbpo",
            "--seeds",
            "1",
            "--steps",
            steps,
            "--backend",
            backend,
            "--out",
            out.to_str().unwrap(),
        ])
        .args(TINY);
        c
    };
    let start = Instant::now();
    let on_slurm = tmp("slurm", "requeue");
    ok(experiment(&on_slurm, "slurm").output().unwrap());
    let run = on_slurm.join("mbpo/seed0");
    let log = on_slurm.join("mbpo/seed0.log");
    let job = status(&on_slurm)
        .lines()
        .find(|l| l.starts_with("mbpo/seed0 "))
        .and_then(|l| l.split_whitespace().nth(2).map(str::to_string))
        .unwrap();
    assert!(job.ends_with("_0"), "{job}");
    let read_log = || std::fs::read_to_string(&log).unwrap_or_default();

    // 1. SIGUSR1 to the batch shell, as Slurm sends it --signal-lead seconds before the time
    //    limit, once the run has passed its first checkpoint.
    wait_until(
        &on_slurm,
        Duration::from_secs(120),
        "the first checkpoint",
        || last_step(&run) > 600,
    );
    ok(cmd("scancel")
        .args(["--signal=USR1", "--batch", &job])
        .output()
        .unwrap());
    wait_until(
        &on_slurm,
        Duration::from_secs(60),
        "the SIGUSR1 stop",
        || read_log().contains("requeueing"),
    );
    let stopped_at = last_step(&run);
    back_in_the_queue(&on_slurm, &job);

    // 2. `scontrol requeue` (SIGTERM to every process of the job, as a preemption) once the
    //    continued run has gone on for a while.
    wait_until(
        &on_slurm,
        Duration::from_secs(120),
        "the continued run",
        || read_log().contains("continuing ") && last_step(&run) > stopped_at + 600,
    );
    ok(cmd("scontrol").args(["requeue", &job]).output().unwrap());
    wait_until(
        &on_slurm,
        Duration::from_secs(60),
        "the SIGTERM stop",
        || read_log().matches("dembpo exited with").count() == 2,
    );
    back_in_the_queue(&on_slurm, &job);
    wait_status(&on_slurm, Duration::from_secs(180), "the run done", |l| {
        l.ends_with(": 1 done")
    });
    // the run is done once dembpo has marked its folder; the batch shell logs its exit after
    wait_until(
        &on_slurm,
        Duration::from_secs(30),
        "the batch shell's last line",
        || read_log().contains("dembpo exited with 0"),
    );
    let slurm_secs = start.elapsed().as_secs_f64();

    let log = read_log();
    for said in [
        "interrupted by SIGUSR1 at step ",
        "dembpo exited with 138",
        "interrupted by SIGTERM at step ",
        "dembpo exited with 143",
        "dembpo exited with 0",
        ", start 2, on ",
    ] {
        assert!(log.contains(said), "{said:?} not in the log:\n{log}");
    }
    assert_eq!(log.matches("continuing ").count(), 2, "{log}");

    // The same run on this machine, never stopped.
    let local = tmp("slurm", "requeue-local");
    ok(experiment(&local, "local")
        .arg("--jobs")
        .arg("1")
        .output()
        .unwrap());
    for file in ["progress.csv", "eval.csv", "model.csv"] {
        let (a, b) = (
            std::fs::read(run.join(file)).unwrap(),
            std::fs::read(local.join("mbpo/seed0").join(file)).unwrap(),
        );
        assert!(a.len() > 100, "{file} is almost empty");
        assert!(
            a == b,
            "{file} differs between the requeued run and the uninterrupted one"
        );
    }
    println!(
        "slurm requeue: stopped by SIGUSR1 at step {stopped_at} and by SIGTERM later, done and identical in {slurm_secs:.1} s (+{:.1} s for the local run)",
        start.elapsed().as_secs_f64() - slurm_secs
    );
    let _ = std::fs::remove_dir_all(&on_slurm);
    let _ = std::fs::remove_dir_all(&local);
}
