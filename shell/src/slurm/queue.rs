//! The cluster's side: submitting an array (`sbatch --parsable`) and asking which of its tasks
//! are still queued or running (`squeue`).

use std::path::Path;
use std::process::Command;

use super::SlurmError;

fn run(command: &'static str, c: &mut Command) -> Result<String, SlurmError> {
    let o = c
        .output()
        .map_err(|source| SlurmError::Spawn { command, source })?;
    if !o.status.success() {
        return Err(SlurmError::Command {
            command,
            status: o.status,
            stderr: String::from_utf8_lossy(&o.stderr).trim().to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&o.stdout).into_owned())
}

/// Submits `script` as the array `array` (an [`super::array_spec`]); returns the job id.
pub fn submit(script: &Path, array: &str) -> Result<u64, SlurmError> {
    let out = run(
        "sbatch",
        Command::new("sbatch")
            .arg("--parsable")
            .arg(format!("--array={array}"))
            .arg(script),
    )?;
    // `--parsable` prints `id` or `id;cluster`
    let id = out.trim().split(';').next().unwrap_or_default();
    id.parse().map_err(|_| SlurmError::Output {
        command: "sbatch",
        output: out.clone(),
    })
}

/// One array task that Slurm still holds (pending, running, completing, …).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Queued {
    /// The array's job id (what `sbatch` printed).
    pub array_job: u64,
    pub task: usize,
    /// The task's own id, as squeue shows it (`123_4`).
    pub id: String,
    /// `PENDING`, `RUNNING`, `COMPLETING`, `REQUEUED`, …
    pub state: String,
    /// Why it waits (`Resources`, `BeginTime`, …; `None` when it does not).
    pub reason: String,
}

impl Queued {
    /// Whether the task is on a node now (rather than waiting for one).
    pub fn is_running(&self) -> bool {
        matches!(
            self.state.as_str(),
            "RUNNING" | "COMPLETING" | "CONFIGURING" | "SUSPENDED" | "STOPPED" | "SIGNALING"
        )
    }
}

const FORMAT: &str = "%F|%K|%i|%T|%r";

/// The tasks of the arrays `jobs` that Slurm still holds.
pub fn queued(jobs: &[u64]) -> Result<Vec<Queued>, SlurmError> {
    if jobs.is_empty() {
        return Ok(Vec::new());
    }
    let ids: Vec<String> = jobs.iter().map(u64::to_string).collect();
    let result = run(
        "squeue",
        Command::new("squeue")
            .args(["--noheader", "--array", "--format", FORMAT, "--jobs"])
            .arg(ids.join(",")),
    );
    match result {
        Ok(text) => parse(&text),
        // squeue refuses a list in which it knows none of the jobs any more: none is queued
        Err(SlurmError::Command { stderr, .. }) if stderr.contains("Invalid job id") => {
            Ok(Vec::new())
        }
        Err(e) => Err(e),
    }
}

/// Lines of `squeue --format '%F|%K|%i|%T|%r'`. Tasks still pending together show as one line
/// with a range (`3-5` or `3-5%2`) and are expanded here; `--array` already lists them one by one.
pub fn parse(text: &str) -> Result<Vec<Queued>, SlurmError> {
    let bad = || SlurmError::Output {
        command: "squeue",
        output: text.to_string(),
    };
    let mut out = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.trim().splitn(5, '|').collect();
        let [job, tasks, id, state, reason] = f.as_slice() else {
            return Err(bad());
        };
        let array_job: u64 = job.parse().map_err(|_| bad())?;
        let tasks = tasks
            .trim_matches(['[', ']'])
            .split('%')
            .next()
            .unwrap_or_default();
        let Some(indices) = super::parse_array_spec(tasks) else {
            // not an array task ("N/A"): not ours
            continue;
        };
        for task in indices {
            out.push(Queued {
                array_job,
                task,
                id: if id.contains('[') {
                    format!("{array_job}_{task}")
                } else {
                    id.to_string()
                },
                state: state.to_string(),
                reason: reason.to_string(),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squeue_lines_become_tasks() {
        let text = "12|0|12_0|RUNNING|None\n12|[1-2%4]|12_[1-2%4]|PENDING|Resources\n9|N/A|9|RUNNING|None\n";
        let q = parse(text).unwrap();
        let ids: Vec<&str> = q.iter().map(|t| t.id.as_str()).collect();
        assert_eq!(ids, ["12_0", "12_1", "12_2"]);
        let text = "12|0|12_0|RUNNING|None\n12|1|12_1|PENDING|BeginTime\n12|2-3%4|12_[2-3%4]|PENDING|Resources\n";
        let q = parse(text).unwrap();
        let got: Vec<(usize, &str, &str, bool)> = q
            .iter()
            .map(|t| (t.task, t.id.as_str(), t.state.as_str(), t.is_running()))
            .collect();
        assert_eq!(
            got,
            [
                (0, "12_0", "RUNNING", true),
                (1, "12_1", "PENDING", false),
                (2, "12_2", "PENDING", false),
                (3, "12_3", "PENDING", false),
            ]
        );
        assert!(parse("garbage\n").is_err());
    }
}
