//! The batch script of an experiment's job array: one array task per run.
//!
//! Each task runs `dembpo train … --continue`, which starts its run, continues it from its
//! newest checkpoint, or does nothing when it has finished, so a task can be started any number
//! of times (requeue, node failure, a second submission).
//!
//! Signals, and why the script is not a bare `exec dembpo train`:
//! - Before the time limit Slurm sends SIGUSR1 to the batch shell only (`--signal=B:USR1@LEAD`).
//!   The shell passes it on to dembpo, which finishes its current step, writes a checkpoint and
//!   exits with 138; the shell then requeues its own task (`scontrol requeue`), which continues
//!   from that checkpoint. A bare `exec` would get the signal too, but then nothing would be
//!   left to requeue the task: a task that ends before its time limit is not requeued by Slurm.
//! - A requeue, a preemption, `scancel` and the time limit itself send SIGTERM to every process
//!   of the job. dembpo gets it directly (and checkpoints); the shell ignores it and waits for
//!   dembpo, because a batch shell that exits first has the rest of its job killed at once. So
//!   dembpo receives each signal exactly once (a second one would make it exit without
//!   checkpointing).
//! - `--requeue` lets Slurm put a task back in the queue after a node failure or preemption.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::Sbatch;

/// One run of the array.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// Its `SLURM_ARRAY_TASK_ID`.
    pub index: usize,
    /// `variant/seedK`, for the log lines.
    pub name: String,
    /// The run folder.
    pub dir: PathBuf,
    /// Where dembpo's output goes (appended, so a requeued task continues it).
    pub log: PathBuf,
    /// The `dembpo train` arguments (without `train`; `--continue` is added).
    pub args: Vec<String>,
}

/// Everything the script needs.
#[derive(Debug, Clone)]
pub struct JobArray<'a> {
    pub job_name: &'a str,
    /// A line saying what the experiment is, for the script's header.
    pub description: &'a str,
    /// The dembpo executable the tasks run (an absolute path).
    pub exe: &'a Path,
    /// Where Slurm writes each task's own output (`%A_%a.out`: what the script itself says).
    pub slurm_logs: &'a Path,
    pub sbatch: &'a Sbatch,
    pub tasks: &'a [Task],
}

/// The exit code of a dembpo run stopped by SIGUSR1 after writing its checkpoint (128 + 10).
pub const STOPPED_BY_USR1: i32 = 138;

/// `s` as one bash word.
pub fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_./=:,+@%".contains(&b))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn path_word(p: &Path) -> String {
    quote(&p.to_string_lossy())
}

/// The batch script of `job`.
pub fn write(job: &JobArray<'_>) -> String {
    let s = job.sbatch;
    let mut o = String::new();
    // `write!` into a String cannot fail
    let _ = writeln!(o, "#!/bin/bash");
    let _ = writeln!(o, "# {}", job.description);
    let _ = writeln!(
        o,
        "# Written by `dembpo experiment … --backend slurm`, which submits it with --array set to the runs that are not done."
    );
    let _ = writeln!(o, "#SBATCH --job-name={}", quote(job.job_name));
    let _ = writeln!(
        o,
        "#SBATCH --output={}",
        path_word(&job.slurm_logs.join("%A_%a.out"))
    );
    let _ = writeln!(o, "#SBATCH --open-mode=append");
    let _ = writeln!(o, "#SBATCH --requeue");
    let _ = writeln!(o, "#SBATCH --signal=B:USR1@{}", s.signal_lead);
    let _ = writeln!(o, "#SBATCH --ntasks=1");
    let _ = writeln!(o, "#SBATCH --cpus-per-task={}", s.cpus_per_task);
    if let Some(p) = &s.partition {
        let _ = writeln!(o, "#SBATCH --partition={p}");
    }
    if let Some((t, _)) = &s.time {
        let _ = writeln!(o, "#SBATCH --time={t}");
    }
    if let Some(m) = &s.mem {
        let _ = writeln!(o, "#SBATCH --mem={m}");
    }
    for a in &s.extra {
        let _ = writeln!(o, "#SBATCH {a}");
    }
    o.push_str(
        r#"
# Why this is not a bare `exec dembpo train`: see shell/src/slurm/script.rs (SIGUSR1 before the
# time limit goes to this shell, which passes it on and requeues the task once dembpo has written
# its checkpoint; SIGTERM goes to every process of the job, so this shell only waits).
set -u
"#,
    );
    let _ = writeln!(o, "dembpo={}", path_word(job.exe));
    o.push_str("case \"${SLURM_ARRAY_TASK_ID:?this script runs as a Slurm array task}\" in\n");
    for t in job.tasks {
        let _ = writeln!(o, "  {})", t.index);
        let _ = writeln!(o, "    name={}", quote(&t.name));
        let _ = writeln!(o, "    log={}", path_word(&t.log));
        let args: Vec<String> = t.args.iter().map(|a| quote(a)).collect();
        let _ = writeln!(o, "    args=({})", args.join(" "));
        let _ = writeln!(o, "    ;;");
    }
    o.push_str(
        r#"  *)
    echo "array task $SLURM_ARRAY_TASK_ID is no run of this experiment" >&2
    exit 2
    ;;
esac
mkdir -p "$(dirname "$log")"
echo "== $(date -u +%FT%TZ) $name: job ${SLURM_JOB_ID} (array ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}), start ${SLURM_RESTART_COUNT:-0}, on $(hostname)" >>"$log"
# the traps are set before dembpo starts (it does not inherit them: exec resets them)
child=
trap '[ -n "$child" ] && kill -USR1 "$child" 2>/dev/null' USR1
trap ':' TERM
"$dembpo" train "${args[@]}" --continue >>"$log" 2>&1 &
child=$!
# `wait` also returns when a trapped signal arrives: wait until dembpo itself has ended
while :; do
  wait "$child"
  code=$?
  kill -0 "$child" 2>/dev/null || break
done
echo "== $(date -u +%FT%TZ) $name: dembpo exited with $code" >>"$log"
"#,
    );
    let _ = writeln!(o, "if [ \"$code\" = {STOPPED_BY_USR1} ]; then");
    o.push_str(
        r#"  # stopped at a checkpoint before the time limit: back into the queue, to continue from it
  echo "== $name: requeueing ${SLURM_JOB_ID} to continue from its checkpoint" >>"$log"
  scontrol requeue "$SLURM_JOB_ID"
fi
exit "$code"
"#,
    );
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_are_quoted_for_bash() {
        assert_eq!(quote("--set"), "--set");
        assert_eq!(quote("train.init_steps=100"), "train.init_steps=100");
        assert_eq!(
            quote("model_based.model_hidden=[32,32]"),
            "'model_based.model_hidden=[32,32]'"
        );
        assert_eq!(quote("it's"), r"'it'\''s'");
        assert_eq!(quote(""), "''");
        assert_eq!(quote("a b"), "'a b'");
    }

    #[test]
    fn the_script_maps_tasks_to_runs_and_asks_for_the_signal() {
        let sbatch = Sbatch::new(
            Some("cpu".into()),
            Some("2:00:00".into()),
            4,
            Some("8G".into()),
            600,
            vec!["--account=rl".into()],
        )
        .unwrap();
        let tasks = [Task {
            index: 3,
            name: "sac/seed1".into(),
            dir: "/x/sac/seed1".into(),
            log: "/x/sac/seed1.log".into(),
            args: vec![
                "--algo".into(),
                "sac".into(),
                "--out".into(),
                "/x/sac/seed1".into(),
            ],
        }];
        let text = write(&JobArray {
            job_name: "dembpo-compare",
            description: "compare on InvertedPendulum-v5",
            exe: Path::new("/opt/dembpo"),
            slurm_logs: Path::new("/x/slurm"),
            sbatch: &sbatch,
            tasks: &tasks,
        });
        for line in [
            "#SBATCH --output=/x/slurm/%A_%a.out",
            "#SBATCH --requeue",
            "#SBATCH --signal=B:USR1@600",
            "#SBATCH --cpus-per-task=4",
            "#SBATCH --partition=cpu",
            "#SBATCH --time=2:00:00",
            "#SBATCH --mem=8G",
            "#SBATCH --account=rl",
            "dembpo=/opt/dembpo",
            "  3)",
            "    args=(--algo sac --out /x/sac/seed1)",
            "\"$dembpo\" train \"${args[@]}\" --continue >>\"$log\" 2>&1 &",
            "if [ \"$code\" = 138 ]; then",
        ] {
            assert!(text.lines().any(|l| l == line), "{line:?} not in\n{text}");
        }
    }
}
