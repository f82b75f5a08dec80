//! A run folder: the resolved configuration (`config.toml`) and the CSV logs (`progress.csv`,
//! `eval.csv`, and whatever an algorithm adds), so a run can be reproduced and plotted from its
//! folder alone (docs/design.md §4).
//!
//! CSV files have a fixed header of namespaced metric names. Cells are integers, floats in
//! Rust's shortest round-trip form (deterministic: same values, same bytes), or empty where a
//! metric has no value in that row. Rows are flushed as they are written, so a long run can be
//! watched.

use std::collections::BTreeMap;
use std::fs;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::Serialize;
use thiserror::Error;

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RunDirError {
    /// The folder already holds something: runs never overwrite each other.
    #[error("run folder {0} already exists and is not empty; choose another --out or remove it")]
    NotEmpty(PathBuf),
    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot serialise the configuration: {0}")]
    Config(String),
    #[error("{file}: row has {got} cells, the header has {expected}")]
    Row {
        file: PathBuf,
        expected: usize,
        got: usize,
    },
    /// Resuming found a log that does not fit the checkpoint.
    #[error("{file}: {reason}; the run folder no longer matches its checkpoint")]
    Resume { file: PathBuf, reason: String },
}

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError {
    let path = path.to_path_buf();
    move |source| RunDirError::Io { what, path, source }
}

/// The completion marker: present once the run has finished (see [`RunDir::mark_complete`]).
pub const COMPLETE: &str = ".complete";

/// Whether the run in `dir` has finished (its completion marker is there).
pub fn is_complete(dir: &Path) -> bool {
    dir.join(COMPLETE).is_file()
}

/// Byte lengths of the CSV logs of a run folder, by file name.
pub type CsvLengths = BTreeMap<String, u64>;

/// Something that sees every row the run folder's CSV logs write (the TensorBoard writer, the
/// plain progress line): told when a log opens, then given each row once it is on disk.
pub trait RowSink: Send + std::fmt::Debug {
    /// `file` (e.g. `eval.csv`) opened with these columns.
    fn open(&mut self, file: &str, columns: &[String]) -> Result<(), RunDirError> {
        let _ = (file, columns);
        Ok(())
    }
    /// One row of `file`, one cell per column.
    fn row(&mut self, file: &str, columns: &[String], cells: &[Cell]) -> Result<(), RunDirError>;
}

/// A [`RowSink`] shared by every log of a run folder.
pub type SharedSink = Arc<Mutex<dyn RowSink>>;

fn lock_sink(sink: &SharedSink) -> std::sync::MutexGuard<'_, dyn RowSink + 'static> {
    sink.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Where a log that is not a CSV (the TensorBoard event file) records its byte length, so that
/// checkpoints hold it beside the CSVs' and a resume can cut the file back to it.
#[derive(Debug, Clone)]
pub struct LengthSlot {
    name: String,
    lengths: Arc<Mutex<CsvLengths>>,
}

impl LengthSlot {
    pub fn set(&self, len: u64) {
        if let Ok(mut l) = self.lengths.lock() {
            l.insert(self.name.clone(), len);
        }
    }
}

/// A run folder: created empty for a new run, or reopened to resume one.
#[derive(Debug, Clone)]
pub struct RunDir {
    path: PathBuf,
    /// Current byte length of every log opened through [`RunDir::csv`] (for checkpoints).
    lengths: Arc<Mutex<CsvLengths>>,
    /// When resuming: the lengths the checkpoint recorded; logs are cut back to them.
    resume: Option<CsvLengths>,
    /// Told about every log opened after they were added, and each of its rows.
    sinks: Vec<SharedSink>,
}

impl RunDir {
    /// Creates `path` (and its parents), refusing a folder that exists and is not empty.
    pub fn create(path: &Path) -> Result<Self, RunDirError> {
        if path.exists() {
            let mut entries = fs::read_dir(path).map_err(io("cannot read", path))?;
            // the run lock (taken before the folder is checked) is not a run's content
            if entries.any(|e| e.is_ok_and(|e| e.file_name() != super::run_lock::LOCK_FILE)) {
                return Err(RunDirError::NotEmpty(path.to_path_buf()));
            }
        }
        fs::create_dir_all(path).map_err(io("cannot create run folder", path))?;
        Ok(Self {
            path: path.to_path_buf(),
            lengths: Arc::default(),
            resume: None,
            sinks: Vec::new(),
        })
    }

    /// Reopens the existing run folder `path` to resume it: every log named in `lengths` is cut
    /// back to its checkpointed length and appended to (rows written after the checkpoint are
    /// dropped; they are written again, identically).
    pub fn reopen(path: &Path, lengths: CsvLengths) -> Result<Self, RunDirError> {
        if !path.is_dir() {
            return Err(RunDirError::Io {
                what: "cannot open run folder",
                path: path.to_path_buf(),
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            lengths: Arc::default(),
            resume: Some(lengths),
            sinks: Vec::new(),
        })
    }

    /// The byte length of every log opened so far.
    pub fn csv_lengths(&self) -> CsvLengths {
        self.lengths.lock().map(|l| l.clone()).unwrap_or_default()
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Adds a sink that sees every log opened from now on.
    pub fn add_sink(&mut self, sink: SharedSink) {
        self.sinks.push(sink);
    }

    /// When resuming: the byte length the checkpoint recorded for the log `name`.
    pub fn resumed_length(&self, name: &str) -> Option<u64> {
        self.resume.as_ref().and_then(|r| r.get(name)).copied()
    }

    /// Whether this folder was reopened to resume a run.
    pub fn is_resumed(&self) -> bool {
        self.resume.is_some()
    }

    /// The slot where the log `name` (not a CSV) records its length for checkpoints.
    pub fn length_slot(&self, name: &str) -> LengthSlot {
        LengthSlot {
            name: name.to_string(),
            lengths: self.lengths.clone(),
        }
    }

    /// Writes `config` as TOML into `config.toml`.
    pub fn write_config<C: Serialize>(&self, config: &C) -> Result<(), RunDirError> {
        let text = toml::to_string(config).map_err(|e| RunDirError::Config(e.to_string()))?;
        let path = self.path.join("config.toml");
        fs::write(&path, text).map_err(io("cannot write", &path))
    }

    /// Writes the completion marker ([`COMPLETE`]): the run reached step `step` of its budget and
    /// everything it writes at its end is on disk.
    pub fn mark_complete(&self, step: u64) -> Result<(), RunDirError> {
        let path = self.path.join(COMPLETE);
        fs::write(&path, format!("finished at step {step}\n")).map_err(io("cannot write", &path))
    }

    /// Creates `name` with the given header (when resuming: reopens it at its checkpointed
    /// length, checking the header).
    pub fn csv(&self, name: &str, columns: &[&str]) -> Result<CsvLog, RunDirError> {
        let path = self.path.join(name);
        let mut log = match self.resume.as_ref().and_then(|r| r.get(name)) {
            Some(&len) => CsvLog::reopen(&path, columns, len)?,
            None => CsvLog::create(&path, columns)?,
        };
        log.track = Some((name.to_string(), self.lengths.clone()));
        log.publish();
        for sink in &self.sinks {
            lock_sink(sink).open(name, &log.columns)?;
        }
        log.sinks = self.sinks.clone();
        Ok(log)
    }
}

/// One CSV cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Cell {
    Int(u64),
    Float(f64),
    Empty,
}

impl From<u64> for Cell {
    fn from(v: u64) -> Self {
        Cell::Int(v)
    }
}
impl From<f64> for Cell {
    fn from(v: f64) -> Self {
        Cell::Float(v)
    }
}
impl From<Option<f64>> for Cell {
    fn from(v: Option<f64>) -> Self {
        v.map_or(Cell::Empty, Cell::Float)
    }
}
impl From<bool> for Cell {
    fn from(v: bool) -> Self {
        Cell::Int(u64::from(v))
    }
}

/// Why a log's header `found` is not `columns`, naming the columns on either side: a folder
/// written by another version of dembpo shows up as columns that only one side has.
fn header_difference(found: &str, columns: &[&str]) -> String {
    let found: Vec<&str> = found.split(',').collect();
    let only_file: Vec<&str> = found
        .iter()
        .filter(|c| !columns.contains(c))
        .copied()
        .collect();
    let only_here: Vec<&str> = columns
        .iter()
        .filter(|c| !found.contains(c))
        .copied()
        .collect();
    let mut parts = vec![format!(
        "its header ({} columns) differs from the {} this build writes",
        found.len(),
        columns.len()
    )];
    if !only_file.is_empty() {
        parts.push(format!("only in the file: {}", only_file.join(", ")));
    }
    if !only_here.is_empty() {
        parts.push(format!("only in this build: {}", only_here.join(", ")));
    }
    if only_file.is_empty() && only_here.is_empty() {
        parts.push("the same columns in another order".into());
    }
    let mut reason = parts.join("; ");
    if !only_file.is_empty() || !only_here.is_empty() {
        reason.push_str(" (a run written by another version of dembpo resumes with that version)");
    }
    reason
}

/// A CSV file with a fixed header.
#[derive(Debug)]
pub struct CsvLog {
    path: PathBuf,
    columns: Vec<String>,
    out: BufWriter<fs::File>,
    line: String,
    /// Bytes in the file (every row is flushed, so this is also its length on disk).
    written: u64,
    /// Where the run folder keeps this log's length.
    track: Option<(String, Arc<Mutex<CsvLengths>>)>,
    /// Told about each row once it is written.
    sinks: Vec<SharedSink>,
}

impl CsvLog {
    pub fn create(path: &Path, columns: &[&str]) -> Result<Self, RunDirError> {
        let file = fs::File::create(path).map_err(io("cannot create", path))?;
        let mut log = Self {
            path: path.to_path_buf(),
            columns: columns.iter().map(|c| c.to_string()).collect(),
            out: BufWriter::new(file),
            line: String::new(),
            written: 0,
            track: None,
            sinks: Vec::new(),
        };
        let header = columns.join(",");
        writeln!(log.out, "{header}")
            .and_then(|()| log.out.flush())
            .map_err(io("cannot write", path))?;
        log.written = header.len() as u64 + 1;
        Ok(log)
    }

    /// Opens an existing log to append after its first `len` bytes (cutting anything after
    /// them), after checking that its header is `columns`.
    pub fn reopen(path: &Path, columns: &[&str], len: u64) -> Result<Self, RunDirError> {
        let bad = |reason: String| RunDirError::Resume {
            file: path.to_path_buf(),
            reason,
        };
        let text = fs::read(path).map_err(io("cannot read", path))?;
        if (text.len() as u64) < len {
            return Err(bad(format!(
                "it holds {} bytes, fewer than the {len} the checkpoint recorded",
                text.len()
            )));
        }
        let header = columns.join(",");
        let first = text.split(|&b| b == b'\n').next().unwrap_or_default();
        if first != header.as_bytes() {
            return Err(bad(header_difference(
                &String::from_utf8_lossy(first),
                columns,
            )));
        }
        let mut file = fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io("cannot open", path))?;
        file.set_len(len).map_err(io("cannot truncate", path))?;
        file.seek(std::io::SeekFrom::End(0))
            .map_err(io("cannot seek", path))?;
        Ok(Self {
            path: path.to_path_buf(),
            columns: columns.iter().map(|c| c.to_string()).collect(),
            out: BufWriter::new(file),
            line: String::new(),
            written: len,
            track: None,
            sinks: Vec::new(),
        })
    }

    fn publish(&self) {
        if let Some((name, lengths)) = &self.track
            && let Ok(mut l) = lengths.lock()
        {
            l.insert(name.clone(), self.written);
        }
    }

    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// Writes one row (one cell per column) and flushes it.
    pub fn write_row(&mut self, cells: &[Cell]) -> Result<(), RunDirError> {
        use std::fmt::Write as _;
        if cells.len() != self.columns.len() {
            return Err(RunDirError::Row {
                file: self.path.clone(),
                expected: self.columns.len(),
                got: cells.len(),
            });
        }
        self.line.clear();
        for (i, cell) in cells.iter().enumerate() {
            if i > 0 {
                self.line.push(',');
            }
            // writing into a String cannot fail
            let _ = match cell {
                Cell::Int(v) => write!(self.line, "{v}"),
                Cell::Float(v) => write!(self.line, "{v}"),
                Cell::Empty => Ok(()),
            };
        }
        self.line.push('\n');
        self.out
            .write_all(self.line.as_bytes())
            .and_then(|()| self.out.flush())
            .map_err(io("cannot write", &self.path))?;
        self.written += self.line.len() as u64;
        self.publish();
        if let Some((name, _)) = &self.track {
            for sink in &self.sinks {
                lock_sink(sink).row(name, &self.columns, cells)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dembpo-rundir-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_header_from_another_version_names_the_columns_that_differ() {
        let dir = tmp("header");
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("model.csv");
        fs::write(&path, "round,step,old/x\n0,250,1\n").unwrap();
        let Err(e) = CsvLog::reopen(&path, &["round", "step", "new/y", "new/z"], 20) else {
            panic!("a different header was accepted");
        };
        assert_eq!(
            e.to_string(),
            format!(
                "{}: its header (3 columns) differs from the 4 this build writes; only in the file: old/x; only in this build: new/y, new/z (a run written by another version of dembpo resumes with that version); the run folder no longer matches its checkpoint",
                path.display()
            )
        );
        let Err(e) = CsvLog::reopen(&path, &["step", "round", "old/x"], 20) else {
            panic!("a reordered header was accepted");
        };
        assert!(
            e.to_string().contains("the same columns in another order"),
            "{e}"
        );
        // the refused file is left as it was
        assert_eq!(
            fs::read_to_string(&path).unwrap(),
            "round,step,old/x\n0,250,1\n"
        );
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn writes_config_and_csv_and_refuses_a_used_folder() {
        let dir = tmp("basic");
        let run = RunDir::create(&dir).unwrap();
        #[derive(Serialize)]
        struct C {
            seed: u64,
        }
        run.write_config(&C { seed: 7 }).unwrap();
        let mut log = run.csv("progress.csv", &["step", "a/b", "c"]).unwrap();
        log.write_row(&[3u64.into(), 0.1f64.into(), Cell::Empty])
            .unwrap();
        log.write_row(&[4u64.into(), Some(-2.5).into(), true.into()])
            .unwrap();
        assert!(log.write_row(&[Cell::Empty]).is_err());
        let text = fs::read_to_string(dir.join("progress.csv")).unwrap();
        assert_eq!(text, "step,a/b,c\n3,0.1,\n4,-2.5,1\n");
        assert_eq!(
            fs::read_to_string(dir.join("config.toml")).unwrap(),
            "seed = 7\n"
        );
        assert!(matches!(
            RunDir::create(&dir),
            Err(RunDirError::NotEmpty(_))
        ));
        // an existing empty folder is fine
        let empty = tmp("empty");
        fs::create_dir_all(&empty).unwrap();
        RunDir::create(&empty).unwrap();
        let _ = fs::remove_dir_all(&dir);
        let _ = fs::remove_dir_all(&empty);
    }
}
