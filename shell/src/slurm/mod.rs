//! Slurm: the settings of a job array (validated once), the batch script that runs an
//! experiment's runs as one array ([`script`]), and the two commands it needs from the cluster,
//! `sbatch` and `squeue` ([`queue`]).
//!
//! Nothing here knows about studies or variants: a [`script::Task`] is a run folder, its log and
//! the `dembpo train` arguments that make it.

pub mod queue;
pub mod script;

use thiserror::Error;

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SlurmError {
    /// A setting the user gave that Slurm would refuse or that defeats the backend.
    #[error("{0}")]
    Setting(String),
    /// `sbatch` or `squeue` could not be started.
    #[error("cannot run {command}: {source} (is Slurm installed, and its commands on PATH?)")]
    Spawn {
        command: &'static str,
        source: std::io::Error,
    },
    /// `sbatch` or `squeue` ran and said no.
    #[error("{command} failed ({status}): {stderr}")]
    Command {
        command: &'static str,
        status: std::process::ExitStatus,
        stderr: String,
    },
    /// Output of `sbatch --parsable` or `squeue` that is not what was asked for.
    #[error("unexpected output from {command}: {output:?}")]
    Output {
        command: &'static str,
        output: String,
    },
}

fn setting(msg: impl Into<String>) -> SlurmError {
    SlurmError::Setting(msg.into())
}

/// Most seconds Slurm's `--signal=…@LEAD` accepts.
pub const MAX_SIGNAL_LEAD: u32 = 65_535;

/// sbatch options the script sets itself, so `--sbatch-arg` may not give them.
const OWN_OPTIONS: [&str; 8] = [
    "--array",
    "-a",
    "--output",
    "-o",
    "--error",
    "-e",
    "--signal",
    "--open-mode",
];

/// What every task of the array asks Slurm for, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Sbatch {
    pub partition: Option<String>,
    /// `--time` as the user wrote it (Slurm's own format), and in seconds.
    pub time: Option<(String, u64)>,
    pub cpus_per_task: u32,
    pub mem: Option<String>,
    /// Seconds before the time limit at which the batch shell gets SIGUSR1.
    pub signal_lead: u32,
    /// Further sbatch options, one per `#SBATCH` line.
    pub extra: Vec<String>,
}

impl Sbatch {
    pub fn new(
        partition: Option<String>,
        time: Option<String>,
        cpus_per_task: u32,
        mem: Option<String>,
        signal_lead: u32,
        extra: Vec<String>,
    ) -> Result<Self, SlurmError> {
        if let Some(p) = &partition
            && (p.is_empty() || p.contains(|c: char| c.is_whitespace()))
        {
            return Err(setting(format!("--partition {p:?}: not a partition name")));
        }
        if cpus_per_task == 0 {
            return Err(setting("--cpus-per-task must be at least 1"));
        }
        if let Some(m) = &mem
            && !is_memory(m)
        {
            return Err(setting(format!(
                "--mem {m}: expected a size such as 4G, 500M or 2048 (megabytes)"
            )));
        }
        if signal_lead == 0 || signal_lead > MAX_SIGNAL_LEAD {
            return Err(setting(format!(
                "--signal-lead {signal_lead}: must be 1 to {MAX_SIGNAL_LEAD} seconds"
            )));
        }
        let time = match time {
            Some(t) => {
                let secs = parse_time(&t)?;
                if u64::from(signal_lead) >= secs {
                    return Err(setting(format!(
                        "--signal-lead {signal_lead} s is not shorter than --time {t} ({secs} s): the run would be signalled before it starts; give a longer --time or a shorter --signal-lead"
                    )));
                }
                Some((t, secs))
            }
            None => None,
        };
        for arg in &extra {
            let name = arg.split('=').next().unwrap_or_default();
            if !arg.starts_with('-') || arg.contains('\n') {
                return Err(setting(format!(
                    "--sbatch-arg {arg:?}: expected one sbatch option, such as --account=NAME or --qos=high"
                )));
            }
            if OWN_OPTIONS.contains(&name) {
                return Err(setting(format!(
                    "--sbatch-arg {arg}: dembpo sets {name} itself (the array, the logs and the signal before the time limit; see --signal-lead)"
                )));
            }
        }
        Ok(Self {
            partition,
            time,
            cpus_per_task,
            mem,
            signal_lead,
            extra,
        })
    }
}

fn is_memory(m: &str) -> bool {
    let digits = m.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
    m.len() - digits.len() <= 1 && !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())
}

/// Seconds of a Slurm time limit: `minutes`, `minutes:seconds`, `hours:minutes:seconds`,
/// `days-hours`, `days-hours:minutes` or `days-hours:minutes:seconds`.
pub fn parse_time(t: &str) -> Result<u64, SlurmError> {
    let bad = || {
        setting(format!(
            "--time {t}: expected minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS"
        ))
    };
    let num = |s: &str| -> Result<u64, SlurmError> {
        if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        s.parse().map_err(|_| bad())
    };
    let (days, rest) = match t.split_once('-') {
        Some((d, rest)) => (Some(num(d)?), rest),
        None => (None, t),
    };
    let parts = rest.split(':').map(num).collect::<Result<Vec<u64>, _>>()?;
    let secs = match (days, parts.as_slice()) {
        (None, [m]) => m * 60,
        (None, [m, s]) => m * 60 + s,
        (None, [h, m, s]) | (Some(_), [h, m, s]) => h * 3600 + m * 60 + s,
        (Some(_), [h]) => h * 3600,
        (Some(_), [h, m]) => h * 3600 + m * 60,
        _ => return Err(bad()),
    } + days.unwrap_or(0) * 86_400;
    if secs == 0 {
        return Err(setting(format!("--time {t}: must be longer than zero")));
    }
    Ok(secs)
}

/// `0-3,5,7-8`: Slurm's `--array` form of `indices` (sorted, without repeats).
pub fn array_spec(indices: &[usize]) -> String {
    let mut sorted = indices.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            sorted[i].to_string()
        } else {
            format!("{}-{}", sorted[i], sorted[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

/// The indices of an [`array_spec`] (`None` when it is not one).
pub fn parse_array_spec(spec: &str) -> Option<Vec<usize>> {
    let mut out = Vec::new();
    for part in spec.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (a.parse().ok()?, b.parse().ok()?);
                if a > b {
                    return None;
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse().ok()?),
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sbatch(time: Option<&str>, lead: u32, extra: &[&str]) -> Result<Sbatch, SlurmError> {
        Sbatch::new(
            None,
            time.map(str::to_string),
            1,
            None,
            lead,
            extra.iter().map(|s| s.to_string()).collect(),
        )
    }

    #[test]
    fn time_limits_in_every_slurm_form() {
        for (t, secs) in [
            ("30", 1800),
            ("30:15", 1815),
            ("2:00:00", 7200),
            ("1-0", 86_400),
            ("1-2", 93_600),
            ("1-2:30", 95_400),
            ("1-02:30:05", 95_405),
        ] {
            assert_eq!(parse_time(t).unwrap(), secs, "{t}");
        }
        for t in ["", "1:2:3:4", "a", "1-", "-5", "1-2:3:4:5", "0", "1.5"] {
            assert!(parse_time(t).is_err(), "{t} accepted");
        }
    }

    #[test]
    fn settings_are_checked_with_the_message_a_user_sees() {
        let e = sbatch(Some("4:00"), 300, &[]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--signal-lead 300 s is not shorter than --time 4:00 (240 s): the run would be signalled before it starts; give a longer --time or a shorter --signal-lead"
        );
        assert_eq!(
            sbatch(None, 300, &["--array=0-3"]).unwrap_err().to_string(),
            "--sbatch-arg --array=0-3: dembpo sets --array itself (the array, the logs and the signal before the time limit; see --signal-lead)"
        );
        assert!(sbatch(None, 300, &["account=x"]).is_err());
        assert!(sbatch(None, 0, &[]).is_err());
        assert!(sbatch(None, 70_000, &[]).is_err());
        let ok = sbatch(Some("1:00:00"), 300, &["--account=rl", "--qos=high"]).unwrap();
        assert_eq!(ok.time, Some(("1:00:00".to_string(), 3600)));
        for m in ["4G", "500M", "2048", "1t"] {
            assert!(is_memory(m), "{m}");
        }
        for m in ["", "G", "4GB", "1.5G", "-1"] {
            assert!(!is_memory(m), "{m}");
        }
    }

    #[test]
    fn array_specs_round_trip() {
        assert_eq!(array_spec(&[0, 1, 2, 3, 5, 7, 8]), "0-3,5,7-8");
        assert_eq!(array_spec(&[4, 2, 2, 3]), "2-4");
        assert_eq!(array_spec(&[9]), "9");
        assert_eq!(
            parse_array_spec("0-3,5,7-8").unwrap(),
            [0, 1, 2, 3, 5, 7, 8]
        );
        assert_eq!(parse_array_spec("3-1"), None);
        assert_eq!(parse_array_spec("x"), None);
    }
}
