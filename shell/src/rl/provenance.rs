//! Where each stretch of a run came from: `provenance.csv` in the run folder gets one row per
//! start and per resume (`extend` for a resume that raised the budget), with the time, the step
//! it started from, the dembpo version and commit, the host, the CPU, the GEMM kernel and the
//! thread count.
//!
//! A run repeats to the byte only with the same binary on the same kind of CPU (the kernels
//! round differently), so a run resumed elsewhere is no longer the run its `config.toml` alone
//! would reproduce; this file says whether that happened. Unlike the CSV logs it is history, not
//! output: a resume appends to it and never cuts it back to the checkpoint, and no comparison of
//! two runs' bytes includes it.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use super::run_dir::RunDirError;
use crate::nn::backend::KernelKind;

/// The file's name in a run folder.
pub const FILE: &str = "provenance.csv";

const HEADER: &str = "utc,event,step,version,commit,host,cpu,gemm,threads";

/// The dembpo commit this binary was built from (`git rev-parse --short=12 HEAD` at build time,
/// `-dirty` when tracked files had changes), or `unknown` outside a git checkout.
pub const COMMIT: &str = env!("DEMBPO_GIT_COMMIT");

/// What began a stretch of the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    Start,
    Resume,
    /// A resume that raised the run's budget (`rl::budget`).
    Extend,
}

impl Event {
    fn word(self) -> &'static str {
        match self {
            Event::Start => "start",
            Event::Resume => "resume",
            Event::Extend => "extend",
        }
    }
}

/// Appends this process's row to `dir`'s provenance file (creating it with its header): `event`
/// from `step`, on `threads` GEMM threads.
pub fn record(dir: &Path, event: Event, step: u64, threads: usize) -> Result<(), RunDirError> {
    let path = dir.join(FILE);
    let cells = [
        utc(SystemTime::now()),
        event.word().to_string(),
        step.to_string(),
        env!("CARGO_PKG_VERSION").to_string(),
        COMMIT.to_string(),
        crate::host::hostname(),
        crate::host::cpu_model(),
        KernelKind::chosen()
            .unwrap_or_else(|_| KernelKind::detect())
            .name()
            .to_string(),
        threads.to_string(),
    ];
    let row: Vec<String> = cells.iter().map(|c| quoted(c)).collect();
    let new = !path.exists();
    let mut file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|source| RunDirError::Io {
            what: "cannot open",
            path: path.clone(),
            source,
        })?;
    let mut text = String::new();
    if new {
        text.push_str(HEADER);
        text.push('\n');
    }
    text.push_str(&row.join(","));
    text.push('\n');
    file.write_all(text.as_bytes())
        .map_err(|source| RunDirError::Io {
            what: "cannot write",
            path,
            source,
        })
}

/// When the newest stretch of the run in `dir` began, and from which step: the time and step of
/// its provenance file's last row, or `None` when it has none that reads.
pub fn last_stretch(dir: &Path) -> Option<(SystemTime, u64)> {
    let text = std::fs::read_to_string(dir.join(FILE)).ok()?;
    let line = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty() && *l != HEADER)?;
    // utc, event and step never need quotes, so the first three cells split plainly
    let mut cells = line.split(',');
    let at = parse_utc(cells.next()?)?;
    let step = cells.nth(1)?.parse().ok()?;
    Some((at, step))
}

/// A time as [`utc`] writes it, `YYYY-MM-DDTHH:MM:SSZ`; `None` for anything else.
fn parse_utc(s: &str) -> Option<SystemTime> {
    let b = s.as_bytes();
    let layout = b.len() == 20
        && [
            (4, b'-'),
            (7, b'-'),
            (10, b'T'),
            (13, b':'),
            (16, b':'),
            (19, b'Z'),
        ]
        .iter()
        .all(|&(i, c)| b[i] == c);
    if !layout {
        return None;
    }
    let num = |from: usize, to: usize| -> Option<i64> {
        let part = s.get(from..to)?;
        part.bytes()
            .all(|c| c.is_ascii_digit())
            .then(|| part.parse().ok())?
    };
    let (y, m, d) = (num(0, 4)?, num(5, 7)?, num(8, 10)?);
    let (hh, mm, ss) = (num(11, 13)?, num(14, 16)?, num(17, 19)?);
    if !(1..=12).contains(&m) || !(1..=31).contains(&d) || hh > 23 || mm > 59 || ss > 59 {
        return None;
    }
    let secs = days_from_civil(y, m, d) * 86_400 + hh * 3600 + mm * 60 + ss;
    u64::try_from(secs)
        .ok()
        .map(|s| UNIX_EPOCH + Duration::from_secs(s))
}

/// Days from 1970-01-01 to the proleptic Gregorian date `y-m-d` (H. Hinnant's
/// `days_from_civil`, the inverse of [`civil_from_days`]).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// A CSV cell: as it is, or in double quotes (inner quotes doubled) when it holds a comma, a
/// quote or a line break.
fn quoted(cell: &str) -> String {
    if cell.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", cell.replace('"', "\"\""))
    } else {
        cell.to_string()
    }
}

/// `t` as `YYYY-MM-DDTHH:MM:SSZ` (UTC, whole seconds).
fn utc(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// The proleptic Gregorian date `days` after 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn utc_times_match_known_dates() {
        let at = |s: u64| utc(UNIX_EPOCH + Duration::from_secs(s));
        assert_eq!(at(0), "1970-01-01T00:00:00Z");
        // `date -u -d @951782400 +%FT%TZ`: a leap day of a year divisible by 400
        assert_eq!(at(951_782_400), "2000-02-29T00:00:00Z");
        // `date -u -d @1798522087 +%FT%TZ`
        assert_eq!(at(1_798_522_087), "2026-12-29T05:28:07Z");
        assert_eq!(at(4_107_542_399), "2100-02-28T23:59:59Z");
        assert_eq!(at(4_107_542_400), "2100-03-01T00:00:00Z");
    }

    #[test]
    fn utc_times_read_back() {
        for secs in [0, 951_782_400, 1_798_522_087, 4_107_542_399, 4_107_542_400] {
            let t = UNIX_EPOCH + Duration::from_secs(secs);
            assert_eq!(parse_utc(&utc(t)), Some(t), "{}", utc(t));
        }
        for bad in [
            "2026-12-22 05:53:03Z",
            "2026-12-22T05:53:03",
            "2026-13-22T05:53:03Z",
            "2026-12-22T24:00:00Z",
            "2026-12-+2T05:53:03Z",
            "1969-12-31T23:59:59Z",
            "",
        ] {
            assert_eq!(parse_utc(bad), None, "{bad}");
        }
    }

    #[test]
    fn the_last_stretch_is_the_last_row() {
        let dir = std::env::temp_dir().join(format!("dembpo-prov-last-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(last_stretch(&dir), None);
        std::fs::write(
            dir.join(FILE),
            format!(
                "{HEADER}\n2026-12-22T05:53:03Z,resume,32335,0.1.0,e5587ef19b6f,vm,AMD EPYC,avx2+fma,1\n\
                 2026-12-22T06:55:28Z,resume,36750,0.1.0,e5587ef19b6f,vm,\"Xeon, 2.1GHz\",avx512,1\n"
            ),
        )
        .unwrap();
        // `date -u -d 2026-12-22T06:55:28Z +%s`
        let at = UNIX_EPOCH + Duration::from_secs(1_797_922_528);
        assert_eq!(last_stretch(&dir), Some((at, 36_750)));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn cells_with_commas_or_quotes_are_quoted() {
        assert_eq!(quoted("AMD EPYC"), "AMD EPYC");
        assert_eq!(quoted("Xeon, 2.1GHz"), "\"Xeon, 2.1GHz\"");
        assert_eq!(quoted("a \"b\""), "\"a \"\"b\"\"\"");
    }

    #[test]
    fn a_start_and_a_resume_append_rows_under_one_header() {
        let dir = std::env::temp_dir().join(format!("dembpo-prov-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        record(&dir, Event::Start, 0, 2).unwrap();
        record(&dir, Event::Resume, 1500, 1).unwrap();
        let text = std::fs::read_to_string(dir.join(FILE)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert_eq!(lines[0], HEADER);
        let row: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(row[1..3], ["resume", "1500"]);
        assert_eq!(row[3], env!("CARGO_PKG_VERSION"));
        assert_eq!(row[4], COMMIT);
        assert_eq!(row[7], KernelKind::chosen().unwrap().name());
        assert_eq!(row[8], "1");
        assert!(lines[1].contains(",start,0,"), "{text}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
