//! How long a run still needs, for `experiment status`: from a model-based run's recent rounds
//! (`timing.csv`), with its model phase growing with the data as it has so far, or else from
//! the pace of its newest stretch (`provenance.csv`). Both are wall time on whatever shared the
//! cores with the run, so they hold for as long as that stays the same.

use std::path::Path;
use std::time::{Duration, SystemTime};

use dembpo::report::csv_table::Table;

/// A running run's stretch must be this old before its pace is trusted.
const PACE_AFTER: Duration = Duration::from_secs(600);

/// How many of the newest model rounds the estimate reads, and how many it needs at least.
const ROUNDS: usize = 20;
const MIN_ROUNDS: usize = 5;

/// The time a run at `step` needs to reach `total`, as `8.4h` or `35m`, or `-` when there is
/// nothing to go by: from its recent model rounds when it has them (so also for a run that is
/// stopped), else, while it is `running`, from its pace since its newest start or resume.
pub(super) fn time_left(
    dir: &Path,
    step: u64,
    total: u64,
    running: bool,
    now: SystemTime,
) -> String {
    if step >= total {
        return "-".into();
    }
    let secs = rounds_left(dir, step, total).or_else(|| {
        running
            .then(|| stretch_left(dir, step, total, now))
            .flatten()
    });
    secs.map_or("-".into(), duration_words)
}

/// From `timing.csv`'s newest rounds: each remaining round costs the median of their rollout,
/// policy and other phases, plus a model phase of the median seconds per env step of theirs
/// times the round's step (MBPO trains on all the data every round, so that phase grows with
/// it). Medians, so that a round stopped by SIGSTOP or slowed by a build does not count.
fn rounds_left(dir: &Path, step: u64, total: u64) -> Option<f64> {
    let t = Table::read(&dir.join("timing.csv")).ok()?;
    let col = |name: &str| t.column(name);
    let (steps, model) = (col("step")?, col("time/model_s")?);
    let (rollout, policy, other) = (
        col("time/rollout_s")?,
        col("time/policy_s")?,
        col("time/other_s")?,
    );
    // rounds after the first (which has no policy phase), newest last
    let rows: Vec<usize> = (1..steps.len())
        .filter(|&i| steps[i] > steps[i - 1] && policy[i] > 0.0)
        .collect();
    let rows = &rows[rows.len().saturating_sub(ROUNDS)..];
    if rows.len() < MIN_ROUNDS {
        return None;
    }
    let round_len = median(rows.iter().map(|&i| steps[i] - steps[i - 1]))?;
    let fixed = median(rows.iter().map(|&i| rollout[i] + policy[i] + other[i]))?;
    let per_step = median(rows.iter().map(|&i| model[i] / steps[i]))?;
    if !(round_len > 0.0 && fixed.is_finite() && per_step.is_finite()) {
        return None;
    }
    // the rounds at step + L, step + 2L, …, up to the total
    let n = ((total - step) as f64 / round_len).ceil();
    let step_sum = n * step as f64 + round_len * n * (n + 1.0) / 2.0;
    Some(n * fixed + per_step * step_sum)
}

/// From `provenance.csv`: the steps made since the newest start or resume, over the time since;
/// `None` when that stretch is younger than [`PACE_AFTER`] or has made no learning step.
/// ⚠ Only steps past the random warm-up (`train.init_steps`, from the run's `config.toml`)
/// count: a stretch from step 0 makes its first 5 000 Hopper steps in seconds, and their pace
/// would make the hours of learning after them look like minutes. The warm-up's own seconds
/// stay in the elapsed time, so the estimate errs long by those.
fn stretch_left(dir: &Path, step: u64, total: u64, now: SystemTime) -> Option<f64> {
    let (since, from) = dembpo::rl::provenance::last_stretch(dir)?;
    let warm_up = dembpo::rl::budget::read_config(dir).map_or(0, |c| c.train.init_steps);
    let from = from.max(warm_up);
    let elapsed = now.duration_since(since).ok()?;
    if elapsed < PACE_AFTER || step <= from {
        return None;
    }
    Some(elapsed.as_secs_f64() * (total - step) as f64 / (step - from) as f64)
}

/// The median of the finite values, `None` when there are none.
fn median(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let mid = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[mid]
    } else {
        (v[mid - 1] + v[mid]) / 2.0
    })
}

/// `secs` as whole minutes below an hour, else hours to one decimal (days past 99 h).
fn duration_words(secs: f64) -> String {
    if secs < 3600.0 {
        format!("{}m", (secs / 60.0).ceil() as u64)
    } else if secs < 99.0 * 3600.0 {
        format!("{:.1}h", secs / 3600.0)
    } else {
        format!("{:.0}d", secs / 86_400.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("dembpo-left-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Without model rounds, the time left follows the pace since the newest (re)start, and is
    /// only given while the run runs, once that stretch is 10 minutes old and has made steps.
    #[test]
    fn at_the_pace_since_the_last_start() {
        let dir = folder("stretch");
        // 2026-12-22T06:55:28Z (`date -u -d … +%s`)
        let since = SystemTime::UNIX_EPOCH + Duration::from_secs(1_797_922_528);
        let left = |step, total, now| time_left(&dir, step, total, true, now);
        assert_eq!(left(37_000, 100_000, since), "-", "no provenance");
        std::fs::write(
            dir.join(dembpo::rl::provenance::FILE),
            "utc,event,step,version,commit,host,cpu,gemm,threads\n\
             2026-12-22T06:55:28Z,resume,36750,0.1.0,e5587ef19b6f,vm,AMD EPYC,avx2+fma,1\n",
        )
        .unwrap();
        let hour = Duration::from_secs(3600);
        // 1 250 steps in an hour, 62 000 to go: 49.6 h
        assert_eq!(left(38_000, 100_000, since + hour), "49.6h");
        // 36 000 steps in an hour, 1 250 to go: 2.08 min, shown as 3m
        assert_eq!(left(72_750, 74_000, since + hour), "3m");
        assert_eq!(left(36_800, 1_000_000, since + hour), "803d");
        // too young, no step yet, a clock behind the file, finished, not running
        assert_eq!(left(38_000, 100_000, since + hour / 10), "-");
        assert_eq!(left(36_750, 100_000, since + hour), "-");
        assert_eq!(left(38_000, 100_000, since - hour), "-");
        assert_eq!(left(100_000, 100_000, since + hour), "-");
        assert_eq!(time_left(&dir, 38_000, 100_000, false, since + hour), "-");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A stretch from the start counts only the steps past the random warm-up: 5 000 random
    /// steps and 1 000 learning steps in an hour leave 19 h for 19 000 more, not 3.2 h.
    #[test]
    fn the_warm_up_s_steps_do_not_set_the_pace() {
        let dir = folder("warm-up");
        let since = SystemTime::UNIX_EPOCH + Duration::from_secs(1_797_922_528);
        std::fs::write(
            dir.join(dembpo::rl::provenance::FILE),
            "utc,event,step,version,commit,host,cpu,gemm,threads\n\
             2026-12-22T06:55:28Z,start,0,0.1.0,e5587ef19b6f,vm,AMD EPYC,avx512,1\n",
        )
        .unwrap();
        let mut config = dembpo::rl::TrainConfig::default();
        config.train.init_steps = 5_000;
        std::fs::write(dir.join("config.toml"), toml::to_string(&config).unwrap()).unwrap();
        let hour = Duration::from_secs(3600);
        let left = |step, now| time_left(&dir, step, 25_000, true, now);
        assert_eq!(left(6_000, since + hour), "19.0h");
        // still in the warm-up, or just past it: nothing to go by yet
        assert_eq!(left(4_000, since + hour), "-");
        assert_eq!(left(5_000, since + hour), "-");
        // a resume after the warm-up counts from where it resumed, as before
        std::fs::write(
            dir.join(dembpo::rl::provenance::FILE),
            "utc,event,step,version,commit,host,cpu,gemm,threads\n\
             2026-12-22T06:55:28Z,resume,8000,0.1.0,e5587ef19b6f,vm,AMD EPYC,avx512,1\n",
        )
        .unwrap();
        assert_eq!(left(9_000, since + hour), "16.0h");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// With model rounds, each remaining round costs the recent median of its fixed phases plus
    /// a model phase that grows with the step; outlying rounds do not move the medians, and a
    /// stopped run gets the estimate too.
    #[test]
    fn from_the_recent_rounds_with_the_model_phase_growing() {
        let dir = folder("rounds");
        let mut csv =
            String::from("round,step,time/model_s,time/rollout_s,time/policy_s,time/other_s\n");
        csv += "0,1000,50,1,0,2\n";
        for r in 1..=10u64 {
            let step = 1000 + 250 * r;
            // the model phase 0.01 s per env step, the rest 60 s; round 5 was stopped for an hour
            let policy = if r == 5 { 3600.0 } else { 58.0 };
            csv += &format!("{r},{step},{},1.5,{policy},0.5\n", step as f64 * 0.01);
        }
        std::fs::write(dir.join("timing.csv"), csv).unwrap();
        let now = SystemTime::now();
        // from 3 500 to 4 500: 4 rounds at 3 750, 4 000, 4 250 and 4 500, 60 s each plus
        // 0.01 s per step: 240 + 165 = 405 s, shown as 7m
        assert_eq!(time_left(&dir, 3_500, 4_500, false, now), "7m");
        // to 100 000: 386 rounds, 23 160 s fixed plus 0.01 · (386 · 3 500 + 250 · 386 · 387 / 2)
        // = 200 238 s of model phase: 223 398 s, 62.1 h
        assert_eq!(time_left(&dir, 3_500, 100_000, true, now), "62.1h");
        // fewer than 5 rounds: nothing to go by for a stopped run
        std::fs::write(
            dir.join("timing.csv"),
            "round,step,time/model_s,time/rollout_s,time/policy_s,time/other_s\n0,1000,50,1,0,2\n1,1250,12.5,1.5,58,0.5\n",
        )
        .unwrap();
        assert_eq!(time_left(&dir, 1_250, 4_500, false, now), "-");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
