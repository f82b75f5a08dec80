//! Issue 18, items 2, 6 and 7, through the `dembpo` binary: TensorBoard event files read by the
//! real `tensorboard` package and checked against the CSVs (also across a SIGKILL and resume),
//! the plain progress line of a batch log, one writer per run folder, and the memory estimate
//! that refuses a run too large for the machine.
//!
//! The TensorBoard test sets up its own pinned virtual environment (`scripts/venv.sh tensorboard
//! fixtures/requirements-tensorboard.txt`, cached in `.venv-tensorboard`: a second run needs no
//! network). Runs are small (InvertedPendulum-v5, 32–64-wide networks), seconds each on the
//! release binary (`$DEMBPO_BIN`).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{assert_same_outputs, dembpo_bin, ok, replaced, stderr, tmp};

/// SAC, small networks, checkpoints every 250 steps.
const SAC: &[&str] = &[
    "--algo",
    "sac",
    "--env",
    "InvertedPendulum-v5",
    "--steps",
    "3000",
    "--seed",
    "4",
    "--set",
    "train.init_steps=300",
    "--set",
    "train.eval_interval=500",
    "--set",
    "train.eval_episodes=2",
    "--set",
    "train.checkpoint_interval=250",
    "--set",
    "sac.hidden=[64,64]",
    "--set",
    "sac.batch_size=128",
];

/// DEMBPO (model.csv, both ensembles) with small networks, checkpoints every 1000 steps.
fn dembpo() -> Vec<&'static str> {
    replaced(
        common::DEMBPO,
        "train.checkpoint_interval=250",
        "train.checkpoint_interval=1000",
    )
}

fn train(args: &[&str], out: &Path) -> Command {
    let mut c = Command::new(dembpo_bin());
    c.arg("train")
        .args(args)
        .args(["--quiet", "--out", out.to_str().unwrap()])
        .env_remove("DEMBPO_TEST_FAULT")
        .env_remove("DEMBPO_PROGRESS_EVERY")
        .env_remove("DEMBPO_MEMORY_CHECK");
    c
}

fn resume(dir: &Path) -> Output {
    Command::new(dembpo_bin())
        .args(["train", "--quiet", "--resume", dir.to_str().unwrap()])
        .env_remove("DEMBPO_TEST_FAULT")
        .output()
        .expect("run dembpo")
}

fn newest_checkpoint(dir: &Path) -> Option<u64> {
    std::fs::read_dir(dir.join("checkpoints"))
        .ok()?
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            name.strip_prefix("step-")?
                .strip_suffix(".ckpt")?
                .parse()
                .ok()
        })
        .max()
}

/// Waits until `ready()` or panics when the child ends first.
fn wait_until(child: &mut Child, what: &str, mut ready: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before {what}");
        }
        assert!(t0.elapsed() < Duration::from_secs(600), "waited for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn sigkill(child: &mut Child) {
    // SAFETY: kill(2) on the pid of our own child.
    let r = unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    assert_eq!(r, 0, "kill failed");
    child.wait().unwrap();
}

/// The last `step` in `progress.csv` (0 before the first row).
fn last_progress_step(dir: &Path) -> u64 {
    let text = std::fs::read_to_string(dir.join("progress.csv")).unwrap_or_default();
    text.lines()
        .skip(1)
        .filter_map(|l| l.split(',').next()?.parse().ok())
        .last()
        .unwrap_or(0)
}

/// The venv's python (set up on first use).
fn tensorboard_python() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let script = root.join("scripts/venv.sh");
    let o = Command::new("bash")
        .arg(&script)
        .arg("tensorboard")
        .arg(root.join("fixtures/requirements-tensorboard.txt"))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{} failed: {}",
        script.display(),
        stderr(&o)
    );
    PathBuf::from(String::from_utf8(o.stdout).unwrap().trim())
}

/// Runs tensorboard_check.py on `run` and returns its summary line.
fn check_tensorboard(python: &Path, run: &Path) -> String {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tensorboard_check.py");
    let o = Command::new(python).arg(&script).arg(run).output().unwrap();
    assert!(
        o.status.success(),
        "tensorboard's reader disagrees with the CSVs of {}: {}{}",
        run.display(),
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
    String::from_utf8(o.stdout).unwrap().trim().to_string()
}

#[test]
fn tensorboard_reads_every_csv_scalar_also_after_a_kill_and_resume() {
    let python = tensorboard_python();
    let whole = tmp("monitor", "tb-whole");
    ok(
        &train(&dembpo(), &whole).output().unwrap(),
        "uninterrupted run",
    );
    let said = check_tensorboard(&python, &whole);
    eprintln!("uninterrupted: {said}");
    assert!(said.contains("progress.csv, eval.csv, model.csv"), "{said}");

    // SIGKILL well after the checkpoint at step 1000, so that the event file holds events the
    // checkpoint does not: the resume must cut them and write them once.
    let killed = tmp("monitor", "tb-killed");
    let mut child = train(&dembpo(), &killed)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_until(&mut child, "checkpoint 1000 and rows after it", || {
        newest_checkpoint(&killed) == Some(1000) && last_progress_step(&killed) >= 1200
            || newest_checkpoint(&killed).is_some_and(|s| s > 1000)
    });
    sigkill(&mut child);
    let at = newest_checkpoint(&killed).unwrap();
    eprintln!(
        "killed at progress step {} with checkpoint {at}",
        last_progress_step(&killed)
    );
    ok(&resume(&killed), "resume after SIGKILL");
    let said = check_tensorboard(&python, &killed);
    eprintln!("killed and resumed: {said}");
    assert_same_outputs(&whole, &killed);
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&killed);
}

/// `progress: step S/T (P%), R steps/s, ETA E, last eval …` lines of a stderr text.
fn progress_lines(text: &str) -> Vec<&str> {
    text.lines()
        .filter(|l| l.starts_with("progress: "))
        .collect()
}

#[test]
fn a_plain_progress_line_replaces_the_bar_when_stderr_is_not_a_terminal() {
    let dir = tmp("monitor", "line");
    // not quiet, stderr a pipe: the start lines on stdout, progress lines on stderr
    let o = Command::new(dembpo_bin())
        .arg("train")
        .args(SAC)
        .args(["--out", dir.to_str().unwrap(), "--progress-every", "0.2"])
        .env_remove("DEMBPO_PROGRESS_EVERY")
        .output()
        .unwrap();
    ok(&o, "run with progress lines");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.lines()
            .any(|l| l.starts_with("memory: estimated ") && l.contains(" available (")),
        "{out}"
    );
    let err = stderr(&o);
    let lines = progress_lines(&err);
    assert!(!lines.is_empty(), "no progress line in: {err}");
    for l in &lines {
        let rest = l.strip_prefix("progress: step ").unwrap();
        let (step, rest) = rest.split_once("/3000 (").unwrap_or_else(|| panic!("{l}"));
        assert!(step.parse::<u64>().unwrap() <= 3000, "{l}");
        assert!(
            rest.contains("%), ") && rest.contains(" steps/s, ETA "),
            "{l}"
        );
        assert!(rest.contains(", last eval "), "{l}");
    }
    // once an evaluation has happened, the line says it
    if lines.len() > 1 {
        let last = lines[lines.len() - 1];
        let step: u64 = last["progress: step ".len()..]
            .split('/')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        if step >= 600 {
            assert!(last.contains(" at step "), "{last}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);

    // --quiet silences it unless asked for: the variable asks
    let o = train(SAC, &dir)
        .env("DEMBPO_PROGRESS_EVERY", "0.2")
        .output()
        .unwrap();
    ok(&o, "quiet run with DEMBPO_PROGRESS_EVERY");
    assert!(!progress_lines(&stderr(&o)).is_empty(), "{}", stderr(&o));
    // and --quiet still prints no start lines
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!out.contains("memory: estimated"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);

    let o = train(SAC, &dir)
        .env("DEMBPO_PROGRESS_EVERY", "soon")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        stderr(&o),
        "error: DEMBPO_PROGRESS_EVERY: expected a number of seconds ≥ 0, got 'soon'\n"
    );
    assert!(!dir.exists(), "a refused run leaves no folder");
}

#[test]
fn a_second_writer_is_refused_while_a_run_trains_and_a_killed_run_blocks_nothing() {
    let reference = tmp("monitor", "lock-reference");
    let o = train(SAC, &reference).output().unwrap();
    ok(&o, "reference run");
    assert!(
        progress_lines(&stderr(&o)).is_empty(),
        "--quiet prints no progress line"
    );

    let dir = tmp("monitor", "lock-held");
    let mut first = train(SAC, &dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_until(&mut first, "the first checkpoint", || {
        newest_checkpoint(&dir).is_some()
    });
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .unwrap()
        .trim()
        .to_string();
    let lock = dir.join("run.lock");
    let holder = std::fs::read_to_string(&lock).unwrap();
    assert_eq!(holder, format!("pid {}\nhost {host}\n", first.id()));
    let refused = format!(
        "error: run folder {} is in use by another dembpo process (pid {} on host {host}, lock {}); wait for it to end or stop it first\n",
        dir.display(),
        first.id(),
        lock.display()
    );
    let second = resume(&dir);
    assert!(
        first.try_wait().unwrap().is_none(),
        "the first run ended before the second writer came; make SAC's run longer"
    );
    assert_eq!(second.status.code(), Some(2), "{}", stderr(&second));
    assert_eq!(stderr(&second), refused);
    let fresh = train(SAC, &dir).output().unwrap();
    assert_eq!(fresh.status.code(), Some(2), "{}", stderr(&fresh));
    assert_eq!(stderr(&fresh), refused);
    assert_eq!(std::fs::read_to_string(&lock).unwrap(), holder);
    // the first run goes on undisturbed and finishes with the bytes of an undisturbed run
    let status = first.wait().unwrap();
    assert!(status.success(), "first run: {status}");
    assert_same_outputs(&reference, &dir);
    let _ = std::fs::remove_dir_all(&dir);

    // a SIGKILLed holder leaves its lock file, which blocks nothing
    let killed = tmp("monitor", "lock-killed");
    let mut child = train(SAC, &killed)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    wait_until(&mut child, "checkpoint 500", || {
        newest_checkpoint(&killed).is_some_and(|s| s >= 500)
    });
    sigkill(&mut child);
    assert!(
        std::fs::read_to_string(killed.join("run.lock"))
            .unwrap()
            .starts_with(&format!("pid {pid}\n"))
    );
    ok(&resume(&killed), "resume after the holder was killed");
    assert_same_outputs(&reference, &killed);
    let _ = std::fs::remove_dir_all(&killed);
    let _ = std::fs::remove_dir_all(&reference);
}

#[test]
fn a_run_too_large_for_memory_is_refused_before_its_folder_exists() {
    let cwd = tmp("monitor", "memory");
    std::fs::create_dir_all(&cwd).unwrap();
    // the command, with the default run folder (runs/… under the working directory)
    let o = Command::new(dembpo_bin())
        .args([
            "train",
            "--algo",
            "sac",
            "--env",
            "InvertedPendulum-v5",
            "--steps",
            "1000",
            "--set",
            "sac.hidden=[100000000,100000000]",
        ])
        .current_dir(&cwd)
        .env_remove("DEMBPO_MEMORY_CHECK")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: this run needs an estimated ")
            && err.contains("(networks 355.3 PiB, optimiser state 213.2 PiB, replay 43.0 KiB,")
            && err.contains(" of memory but ")
            && err.contains(" is available (")
            && err
                .trim_end()
                .ends_with("or, if the estimate is wrong, set DEMBPO_MEMORY_CHECK=off"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_dir(&cwd).unwrap().count(),
        0,
        "the refused run left something in {}",
        cwd.display()
    );
    // the same through --out
    let out = cwd.join("huge");
    let o = train(&["--algo", "sac", "--steps", "1000"], &out)
        .args(["--set", "sac.hidden=[100000000,100000000]"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&cwd);
}
