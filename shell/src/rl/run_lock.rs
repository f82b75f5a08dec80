//! One writer per run folder: an exclusive lock on `<run>/run.lock` held while a run trains.
//!
//! The lock is `flock(2)` (what `std::fs::File::try_lock` is on Linux): the kernel drops it when
//! the holder's file descriptor closes, so it goes away on any exit — a normal end, an error, a
//! signal, SIGKILL, an out-of-memory kill. A lock file left by a dead process therefore blocks
//! nothing: its content is only the last holder's name. The holder writes its PID and host into
//! the file, so that a refused second writer can say who holds the folder. The file stays in the
//! folder after the run (removing it would let a third process lock a new file while a second
//! still holds the old one).
//!
//! On NFS, Linux emulates `flock` with POSIX byte-range locks, which the NFS lock manager
//! shares between clients (NFSv4, or v3 with `lockd`); a file system mounted with `nolock`
//! locks each client on its own.

use std::fs::{self, File, OpenOptions, TryLockError};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use thiserror::Error;

/// The lock file's name inside a run folder.
pub const LOCK_FILE: &str = "run.lock";

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RunLockError {
    /// Another process holds the folder.
    #[error(
        "run folder {} is in use by another dembpo process ({holder}, lock {}); wait for it to end or stop it first",
        dir.display(), dir.join(LOCK_FILE).display()
    )]
    Held { dir: PathBuf, holder: Holder },
    #[error("{what} {}: {source}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Who holds a lock, as its lock file says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Holder {
    pub pid: Option<u32>,
    pub host: Option<String>,
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.pid {
            Some(pid) => write!(f, "pid {pid}")?,
            None => write!(f, "pid not yet written")?,
        }
        match &self.host {
            Some(host) => write!(f, " on host {host}"),
            None => Ok(()),
        }
    }
}

impl Holder {
    /// This process.
    fn me() -> Self {
        Self {
            pid: Some(std::process::id()),
            host: Some(crate::host::hostname()),
        }
    }

    /// `pid N` and `host H` lines (either may be missing: a holder that has just taken the lock
    /// may not have written them yet).
    fn parse(text: &str) -> Self {
        let field = |name: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
                .map(str::trim)
                .filter(|v| !v.is_empty())
        };
        Self {
            pid: field("pid").and_then(|v| v.parse().ok()),
            host: field("host").map(String::from),
        }
    }

    fn text(&self) -> String {
        let mut s = String::new();
        if let Some(pid) = self.pid {
            s.push_str(&format!("pid {pid}\n"));
        }
        if let Some(host) = &self.host {
            s.push_str(&format!("host {host}\n"));
        }
        s
    }
}

/// The held lock of a run folder; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RunLockError {
    let path = path.to_path_buf();
    move |source| RunLockError::Io { what, path, source }
}

/// How long a writer keeps trying a lock that is held by no live dembpo process it can name.
/// A probe ([`RunLock::is_held`], which `dembpo experiment status` runs on every run folder)
/// holds the lock for microseconds without writing its name; without this patience, a run
/// resumed at that moment would be turned away as if another writer had the folder. A holder
/// whose name is in the file and whose process is alive on this host is refused at once.
const PATIENCE: Duration = Duration::from_secs(2);
const RETRY_EVERY: Duration = Duration::from_millis(20);

impl Holder {
    /// Whether this names a process that is running on this host now.
    fn is_alive_here(&self) -> bool {
        match (self.pid, &self.host) {
            (Some(pid), Some(host)) => {
                *host == crate::host::hostname() && Path::new(&format!("/proc/{pid}")).exists()
            }
            _ => false,
        }
    }
}

/// Takes the lock of an open lock file, or says who holds it: at once when the file names a
/// live process on this host, after trying again for [`PATIENCE`] otherwise (a probe, a holder
/// that has not written its name yet, or one on another host).
fn try_lock(file: &mut File, dir: &Path, path: &Path) -> Result<(), RunLockError> {
    let deadline = Instant::now() + PATIENCE;
    loop {
        match file.try_lock() {
            Ok(()) => return Ok(()),
            Err(TryLockError::WouldBlock) => {
                // a holder that has not written its name yet reads as empty
                let holder = Holder::parse(&fs::read_to_string(path).unwrap_or_default());
                if holder.is_alive_here() || Instant::now() >= deadline {
                    return Err(RunLockError::Held {
                        dir: dir.to_path_buf(),
                        holder,
                    });
                }
                std::thread::sleep(RETRY_EVERY);
            }
            Err(TryLockError::Error(e)) => return Err(io("cannot lock", path)(e)),
        }
    }
}

impl RunLock {
    /// Locks the existing folder `dir` for this process (creating the lock file if needed) and
    /// writes this process's PID and host into it; [`RunLockError::Held`] when another process
    /// holds it (at once when the file names a live process on this host, after 2 s
    /// otherwise).
    pub fn acquire(dir: &Path) -> Result<Self, RunLockError> {
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io("cannot open", &path))?;
        try_lock(&mut file, dir, &path)?;
        let text = Holder::me().text();
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| file.write_all(text.as_bytes()))
            .and_then(|()| file.flush())
            .map_err(io("cannot write", &path))?;
        Ok(Self { _file: file, path })
    }

    /// Refuses when another process holds `dir` (waiting as `acquire` does), without creating
    /// or changing anything. A folder without a lock file is free, and so is one whose lock file
    /// cannot be opened (no one can hold it through this path; [`RunLock::acquire`] says what is
    /// wrong).
    pub fn check_free(dir: &Path) -> Result<(), RunLockError> {
        let path = dir.join(LOCK_FILE);
        let Ok(mut file) = File::open(&path) else {
            return Ok(());
        };
        try_lock(&mut file, dir, &path)?;
        // released when `file` closes
        Ok(())
    }

    /// Whether a process holds `dir` now, without waiting and without creating or changing
    /// anything (the lock is taken and dropped at once when it is free). A folder without a lock
    /// file, or whose lock file cannot be opened, is not held.
    pub fn is_held(dir: &Path) -> Result<bool, RunLockError> {
        let path = dir.join(LOCK_FILE);
        let Ok(file) = File::open(&path) else {
            return Ok(false);
        };
        match file.try_lock() {
            // released when `file` closes
            Ok(()) => Ok(false),
            Err(TryLockError::WouldBlock) => Ok(true),
            Err(TryLockError::Error(e)) => Err(io("cannot lock", &path)(e)),
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Creates `dir` when it does not exist and locks it (see [`RunLock::acquire`]); the folder's
/// emptiness is for the caller to check once the lock is held.
pub fn create_and_lock(dir: &Path) -> Result<RunLock, RunLockError> {
    RunLock::check_free(dir)?;
    fs::create_dir_all(dir).map_err(io("cannot create run folder", dir))?;
    RunLock::acquire(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dembpo-lock-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_second_lock_names_the_holder_and_a_released_lock_is_free() {
        let dir = tmp("held");
        let lock = create_and_lock(&dir).unwrap();
        let text = fs::read_to_string(lock.path()).unwrap();
        assert_eq!(
            Holder::parse(&text),
            Holder {
                pid: Some(std::process::id()),
                host: Some(crate::host::hostname())
            }
        );
        // flock locks belong to the open file: a second open in this process is refused too,
        // at once, since the file names a live process on this host
        let asked = Instant::now();
        let Err(e) = RunLock::acquire(&dir) else {
            panic!("a held folder was locked twice");
        };
        assert!(asked.elapsed() < PATIENCE / 2, "{:?}", asked.elapsed());
        assert_eq!(
            e.to_string(),
            format!(
                "run folder {} is in use by another dembpo process (pid {} on host {}, lock {}); wait for it to end or stop it first",
                dir.display(),
                std::process::id(),
                crate::host::hostname(),
                dir.join(LOCK_FILE).display()
            )
        );
        assert!(matches!(
            RunLock::check_free(&dir),
            Err(RunLockError::Held { .. })
        ));
        assert!(RunLock::is_held(&dir).unwrap());
        // a refused writer leaves the holder's file as it was
        assert_eq!(fs::read_to_string(dir.join(LOCK_FILE)).unwrap(), text);
        drop(lock);
        assert!(!RunLock::is_held(&dir).unwrap());
        RunLock::check_free(&dir).unwrap();
        let again = RunLock::acquire(&dir).unwrap();
        drop(again);
        let _ = fs::remove_dir_all(&dir);
    }

    /// A writer that arrives while a probe holds the lock for a moment waits for it instead of
    /// refusing: here the "probe" holds it for 300 ms, well within the writer's patience.
    #[test]
    fn a_writer_waits_out_a_momentary_holder() {
        let dir = tmp("probe");
        fs::create_dir_all(&dir).unwrap();
        let probe = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(dir.join(LOCK_FILE))
            .unwrap();
        probe.try_lock().unwrap();
        let release = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            drop(probe);
        });
        let start = Instant::now();
        let lock = RunLock::acquire(&dir).unwrap();
        assert!(start.elapsed() >= Duration::from_millis(250));
        release.join().unwrap();
        drop(lock);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn holders_parse_from_partial_files() {
        assert_eq!(
            Holder::parse(""),
            Holder {
                pid: None,
                host: None
            }
        );
        let h = Holder::parse("pid 42\n");
        assert_eq!(h.to_string(), "pid 42");
        let h = Holder::parse("pid 42\nhost node-7\n");
        assert_eq!(h.to_string(), "pid 42 on host node-7");
        assert_eq!(Holder::parse(&h.text()), h);
    }

    #[test]
    fn a_missing_folder_or_lock_file_is_free() {
        let dir = tmp("missing");
        RunLock::check_free(&dir).unwrap();
        assert!(!dir.exists(), "checking creates nothing");
    }
}
