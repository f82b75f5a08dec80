//! Facts about the machine a run is on: its host name, its CPU's model and the memory a new
//! process can use.
//!
//! Available memory is the smallest of the kernel's estimate (`MemAvailable` in
//! `/proc/meminfo`: free memory plus what can be reclaimed without swapping) and the room left
//! under each memory limit of the process's control groups (a Slurm job's `--mem`, a container's
//! limit): cgroup v2 `memory.max − memory.current` (with the reclaimable `inactive_file` added
//! back), or v1 `memory.limit_in_bytes − memory.usage_in_bytes` (likewise), from the process's
//! own group up to the root.

use std::path::{Path, PathBuf};

/// The host name (`/proc/sys/kernel/hostname`, else `HOSTNAME`, else `unknown`).
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| "unknown".into())
}

/// The CPU's model name (`model name` in `/proc/cpuinfo`, as `lscpu` shows it), else the
/// architecture (aarch64's `/proc/cpuinfo` names no model).
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines().find_map(|l| {
                let (key, value) = l.split_once(':')?;
                (key.trim() == "model name")
                    .then(|| value.split_whitespace().collect::<Vec<_>>().join(" "))
            })
        })
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// Memory a new allocation can get, and where the figure comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Available {
    pub bytes: u64,
    /// `MemAvailable`, or the control group whose limit is lower.
    pub source: String,
}

/// The memory this process can still allocate, or `None` when the system does not say
/// (not Linux, or `/proc` not mounted).
pub fn available_memory() -> Option<Available> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok()?;
    let mut best = Available {
        bytes: meminfo_field(&meminfo, "MemAvailable:")?,
        source: "MemAvailable".into(),
    };
    let groups = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    for (root, limit) in cgroup_limits(&groups, Path::new("/sys/fs/cgroup")) {
        if limit < best.bytes {
            best = Available {
                bytes: limit,
                source: format!("the memory limit of cgroup {}", root.display()),
            };
        }
    }
    Some(best)
}

/// A `Name:   123 kB` field of `/proc/meminfo`, in bytes.
fn meminfo_field(text: &str, name: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(name))?;
    let kb: u64 = line[name.len()..].split_whitespace().next()?.parse().ok()?;
    Some(kb.saturating_mul(1024))
}

fn read_u64(path: &Path) -> Option<u64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// A `name value` line of a cgroup's `memory.stat`.
fn stat_field(dir: &Path, name: &str) -> u64 {
    std::fs::read_to_string(dir.join("memory.stat"))
        .ok()
        .and_then(|t| {
            t.lines().find_map(|l| {
                let (k, v) = l.split_once(' ')?;
                (k == name).then(|| v.trim().parse().ok())?
            })
        })
        .unwrap_or(0)
}

/// The room left under each limited control group from the process's own up to the root of
/// its hierarchy, as `(group folder, bytes)`; `mount` is where the hierarchies are mounted.
fn cgroup_limits(proc_self_cgroup: &str, mount: &Path) -> Vec<(PathBuf, u64)> {
    let mut out = Vec::new();
    for line in proc_self_cgroup.lines() {
        // "0::/path" (v2) or "4:memory:/path" (v1)
        let mut parts = line.splitn(3, ':');
        let (Some(id), Some(controllers), Some(path)) = (parts.next(), parts.next(), parts.next())
        else {
            continue;
        };
        let (base, v2) = if id == "0" && controllers.is_empty() {
            // the unified hierarchy: /sys/fs/cgroup itself, or /sys/fs/cgroup/unified beside v1
            let base = if mount.join("cgroup.controllers").is_file() {
                mount.to_path_buf()
            } else {
                mount.join("unified")
            };
            (base, true)
        } else if controllers.split(',').any(|c| c == "memory") {
            (mount.join("memory"), false)
        } else {
            continue;
        };
        // Inside a container the group's path may not exist under the mount (the mount shows
        // the container's own group as its root): walk up what exists.
        let mut dir = base.join(path.trim_start_matches('/'));
        loop {
            if let Some(room) = cgroup_room(&dir, v2) {
                out.push((dir.clone(), room));
            }
            if dir == base || !dir.pop() || !dir.starts_with(&base) {
                break;
            }
        }
    }
    out
}

/// `limit − (usage − inactive_file)` of one group, or `None` when it has no limit.
fn cgroup_room(dir: &Path, v2: bool) -> Option<u64> {
    let (limit, usage, inactive) = if v2 {
        let max = std::fs::read_to_string(dir.join("memory.max")).ok()?;
        let limit: u64 = max.trim().parse().ok()?; // "max": no limit
        let usage = read_u64(&dir.join("memory.current")).unwrap_or(0);
        (limit, usage, stat_field(dir, "inactive_file"))
    } else {
        let limit = read_u64(&dir.join("memory.limit_in_bytes"))?;
        // v1 writes "no limit" as a page-rounded i64::MAX
        if limit >= 1 << 62 {
            return None;
        }
        let usage = read_u64(&dir.join("memory.usage_in_bytes")).unwrap_or(0);
        (limit, usage, stat_field(dir, "total_inactive_file"))
    };
    Some(limit.saturating_sub(usage.saturating_sub(inactive)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meminfo_fields_read_in_bytes() {
        let text = "MemTotal:       24683532 kB\nMemFree:         6641228 kB\nMemAvailable:   22727288 kB\n";
        assert_eq!(meminfo_field(text, "MemAvailable:"), Some(22727288 * 1024));
        assert_eq!(meminfo_field(text, "SwapTotal:"), None);
    }

    #[test]
    fn cgroup_limits_are_found_for_v1_and_v2() {
        let root = std::env::temp_dir().join(format!("dembpo-cgroup-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        // v2 with a limited job group inside an unlimited parent
        let job = root.join("v2/slurm/job_7");
        std::fs::create_dir_all(&job).unwrap();
        std::fs::write(root.join("v2/cgroup.controllers"), "memory\n").unwrap();
        std::fs::write(root.join("v2/slurm/memory.max"), "max\n").unwrap();
        std::fs::write(job.join("memory.max"), "1000000\n").unwrap();
        std::fs::write(job.join("memory.current"), "300000\n").unwrap();
        std::fs::write(job.join("memory.stat"), "anon 1\ninactive_file 100000\n").unwrap();
        let limits = cgroup_limits("0::/slurm/job_7\n", &root.join("v2"));
        assert_eq!(limits, vec![(job.clone(), 1_000_000 - 200_000)]);
        // v1, the group's path absent under the mount (a container): the mount's root counts
        let v1 = root.join("v1/memory");
        std::fs::create_dir_all(&v1).unwrap();
        std::fs::write(v1.join("memory.limit_in_bytes"), "5000\n").unwrap();
        std::fs::write(v1.join("memory.usage_in_bytes"), "1000\n").unwrap();
        let limits = cgroup_limits("4:memory:/docker/abc\n1:cpu:/\n", &root.join("v1"));
        assert_eq!(limits, vec![(v1.clone(), 4000)]);
        // unlimited v1 (i64::MAX rounded to pages) is no limit
        std::fs::write(v1.join("memory.limit_in_bytes"), "9223372036854771712\n").unwrap();
        assert!(cgroup_limits("4:memory:/\n", &root.join("v1")).is_empty());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn this_machine_reports_memory() {
        let a = available_memory().expect("Linux has /proc/meminfo");
        assert!(a.bytes > 0, "{a:?}");
        assert!(!hostname().is_empty());
    }
}
