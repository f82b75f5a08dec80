//! TensorBoard event files of a run: every row of `progress.csv`, `eval.csv` and `model.csv`
//! also goes into `<run>/tb/events.out.tfevents.dembpo` as one event of scalars at the row's
//! env step, so `tensorboard --logdir runs/` shows a run while it trains.
//!
//! - Tags are the CSV columns (`episode/return`, `eval/return`, `train/critic_loss`,
//!   `model/lambda`, …); `step` is the event's step. A column that two of the files share
//!   (`model/reverse_nll` is a per-episode mean in `progress.csv` and a per-round value in
//!   `model.csv`) is tagged with its file's name in both: `model/reverse_nll (progress)` and
//!   `model/reverse_nll (model)`. Empty cells write nothing; values are stored as `f32`, the
//!   only scalar type of a summary.
//! - Each row is written with one `write` as it is logged, so a live TensorBoard sees it.
//! - Resume: the file's byte length is recorded in every checkpoint beside the CSVs' (it is
//!   tracked through [`RunDir::length_slot`]), and a resumed run cuts the file back to it and
//!   appends, exactly as it does with the CSVs. Nothing up to the checkpoint is written twice,
//!   and what a killed run wrote after its checkpoint is replaced by the same events written
//!   again (the run is deterministic, so the records even have the same lengths, and a
//!   TensorBoard that had read past the cut reads on at a record boundary). If the event file
//!   was deleted, a resumed run starts a new one holding the steps after the checkpoint.
//!
//! The file name is fixed (not the usual timestamp and host) so that checkpoints of the same
//! run are the same bytes on every machine.

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

use super::run_dir::{Cell, LengthSlot, RowSink, RunDir, RunDirError};
use crate::tfevents;

/// The folder of the event file inside a run folder.
pub const DIR: &str = "tb";
/// The event file's name (TensorBoard reads files whose name holds `tfevents`).
pub const FILE: &str = "events.out.tfevents.dembpo";
/// The logs whose rows become events.
pub const LOGGED: [&str; 3] = ["progress.csv", "eval.csv", "model.csv"];

/// The run's event file, fed by the run folder's CSV logs.
#[derive(Debug)]
pub struct TensorBoard {
    path: PathBuf,
    out: File,
    written: u64,
    slot: LengthSlot,
    /// Columns of every logged file opened so far.
    headers: BTreeMap<String, Vec<String>>,
    /// Per logged file, the tag of each column (`None` for `step`), rebuilt when a file opens.
    tags: BTreeMap<String, Vec<Option<String>>>,
    record: Vec<u8>,
    event: Vec<u8>,
    scratch: Vec<u8>,
}

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError {
    let path = path.to_path_buf();
    move |source| RunDirError::Io { what, path, source }
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl TensorBoard {
    /// The name under which checkpoints record the event file's length.
    pub fn log_name() -> String {
        format!("{DIR}/{FILE}")
    }

    /// Opens the event file of `run`: a new file for a new run; for a resumed run the existing
    /// file cut back to the length its checkpoint recorded (or a new file when it is gone).
    pub fn open(run: &RunDir) -> Result<Self, RunDirError> {
        let dir = run.path().join(DIR);
        fs::create_dir_all(&dir).map_err(io("cannot create", &dir))?;
        let path = dir.join(FILE);
        let name = Self::log_name();
        let resumed = run.resumed_length(&name).filter(|_| path.exists());
        let (out, written) = match resumed {
            Some(len) => {
                let mut file = OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(io("cannot open", &path))?;
                let have = file.metadata().map_err(io("cannot read", &path))?.len();
                if have < len {
                    return Err(RunDirError::Resume {
                        file: path,
                        reason: format!(
                            "it holds {have} bytes, fewer than the {len} the checkpoint recorded"
                        ),
                    });
                }
                file.set_len(len).map_err(io("cannot truncate", &path))?;
                file.seek(std::io::SeekFrom::End(0))
                    .map_err(io("cannot seek", &path))?;
                (file, len)
            }
            None => {
                let mut file = File::create(&path).map_err(io("cannot create", &path))?;
                let mut record = Vec::new();
                tfevents::append_record(&mut record, &tfevents::file_version_event(now()));
                file.write_all(&record).map_err(io("cannot write", &path))?;
                (file, record.len() as u64)
            }
        };
        let slot = run.length_slot(&name);
        slot.set(written);
        Ok(Self {
            path,
            out,
            written,
            slot,
            headers: BTreeMap::new(),
            tags: BTreeMap::new(),
            record: Vec::new(),
            event: Vec::new(),
            scratch: Vec::new(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The tag of each column of `file`: its name, or `name (file stem)` when another logged
    /// file has the same column.
    fn tags_of(&self, file: &str) -> Vec<Option<String>> {
        let stem = file.strip_suffix(".csv").unwrap_or(file);
        let columns = self.headers.get(file).map(Vec::as_slice).unwrap_or(&[]);
        columns
            .iter()
            .map(|c| {
                if c == "step" {
                    return None;
                }
                let shared = self
                    .headers
                    .iter()
                    .any(|(f, cols)| f != file && cols.contains(c));
                Some(if shared {
                    format!("{c} ({stem})")
                } else {
                    c.clone()
                })
            })
            .collect()
    }
}

impl RowSink for TensorBoard {
    fn open(&mut self, file: &str, columns: &[String]) -> Result<(), RunDirError> {
        if LOGGED.contains(&file) {
            self.headers.insert(file.to_string(), columns.to_vec());
            let files: Vec<String> = self.headers.keys().cloned().collect();
            self.tags = files.iter().map(|f| (f.clone(), self.tags_of(f))).collect();
        }
        Ok(())
    }

    fn row(&mut self, file: &str, columns: &[String], cells: &[Cell]) -> Result<(), RunDirError> {
        let Some(tags) = self.tags.get(file) else {
            return Ok(());
        };
        let step = columns
            .iter()
            .position(|c| c == "step")
            .and_then(|i| match cells.get(i) {
                Some(Cell::Int(s)) => i64::try_from(*s).ok(),
                _ => None,
            });
        let Some(step) = step else {
            return Ok(());
        };
        let values = tags.iter().zip(cells).filter_map(|(tag, cell)| {
            let value = match cell {
                Cell::Int(v) => *v as f32,
                Cell::Float(v) => *v as f32,
                Cell::Empty => return None,
            };
            Some((tag.as_deref()?, value))
        });
        tfevents::scalars_event_into(&mut self.event, &mut self.scratch, now(), step, values);
        self.record.clear();
        tfevents::append_record(&mut self.record, &self.event);
        self.out
            .write_all(&self.record)
            .map_err(io("cannot write", &self.path))?;
        self.written += self.record.len() as u64;
        self.slot.set(self.written);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dembpo-tb-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    /// The events of a file as `(step, [(tag, value)])`, decoded by hand for the test.
    fn events(path: &Path) -> Vec<(i64, Vec<(String, f32)>)> {
        let bytes = fs::read(path).unwrap();
        let mut out = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            assert_eq!(
                u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()),
                tfevents::masked_crc32c(&bytes[at..at + 8])
            );
            let data = &bytes[at + 12..at + 12 + len];
            let crc = &bytes[at + 12 + len..at + 16 + len];
            assert_eq!(
                u32::from_le_bytes(crc.try_into().unwrap()),
                tfevents::masked_crc32c(data)
            );
            at += 16 + len;
            out.push(decode_event(data));
        }
        out
    }

    fn varint(b: &[u8], at: &mut usize) -> u64 {
        let (mut v, mut shift) = (0u64, 0);
        loop {
            let byte = b[*at];
            *at += 1;
            v |= u64::from(byte & 0x7f) << shift;
            if byte < 0x80 {
                return v;
            }
            shift += 7;
        }
    }

    fn decode_event(b: &[u8]) -> (i64, Vec<(String, f32)>) {
        let (mut at, mut step, mut values) = (0, 0i64, Vec::new());
        while at < b.len() {
            let key = varint(b, &mut at);
            match (key >> 3, key & 7) {
                (1, 1) => at += 8,
                (2, 0) => step = varint(b, &mut at) as i64,
                (3, 2) => at += varint(b, &mut at) as usize,
                (5, 2) => {
                    let end = varint(b, &mut at) as usize + at;
                    while at < end {
                        assert_eq!(varint(b, &mut at), (1 << 3) | 2);
                        let vend = varint(b, &mut at) as usize + at;
                        let (mut tag, mut val) = (String::new(), f32::NAN);
                        while at < vend {
                            match varint(b, &mut at) {
                                0x0a => {
                                    let n = varint(b, &mut at) as usize;
                                    tag = String::from_utf8(b[at..at + n].to_vec()).unwrap();
                                    at += n;
                                }
                                0x15 => {
                                    val = f32::from_le_bytes(b[at..at + 4].try_into().unwrap());
                                    at += 4;
                                }
                                k => panic!("unexpected key {k}"),
                            }
                        }
                        values.push((tag, val));
                    }
                }
                k => panic!("unexpected field {k:?}"),
            }
        }
        (step, values)
    }

    #[test]
    fn rows_become_events_and_a_resume_cuts_back_to_the_checkpoint() {
        let dir = tmp("rows");
        let mut run = RunDir::create(&dir).unwrap();
        let tb = std::sync::Arc::new(std::sync::Mutex::new(TensorBoard::open(&run).unwrap()));
        run.add_sink(tb.clone());
        let mut progress = run
            .csv("progress.csv", &["step", "episode/return", "model/x"])
            .unwrap();
        let mut model = run.csv("model.csv", &["round", "step", "model/x"]).unwrap();
        let mut timing = run.csv("timing.csv", &["step", "time/s"]).unwrap();
        progress
            .write_row(&[Cell::Int(10), Cell::Float(1.5), Cell::Empty])
            .unwrap();
        model
            .write_row(&[Cell::Int(0), Cell::Int(10), Cell::Float(0.1)])
            .unwrap();
        timing
            .write_row(&[Cell::Int(10), Cell::Float(9.0)])
            .unwrap();
        let at_checkpoint = run.csv_lengths();
        progress
            .write_row(&[Cell::Int(20), Cell::Float(-2.0), Cell::Float(3.0)])
            .unwrap();
        let path = dir.join(DIR).join(FILE);
        let all = events(&path);
        assert_eq!(
            all,
            vec![
                (0, vec![]),
                (10, vec![("episode/return".into(), 1.5)]),
                (
                    10,
                    vec![("round".into(), 0.0), ("model/x (model)".into(), 0.1)]
                ),
                (
                    20,
                    vec![
                        ("episode/return".into(), -2.0),
                        ("model/x (progress)".into(), 3.0)
                    ]
                ),
            ]
        );
        drop((progress, model, timing, run, tb));

        // resume from the lengths of the "checkpoint": the last event is cut off
        let len = at_checkpoint[&TensorBoard::log_name()];
        let run = RunDir::reopen(&dir, at_checkpoint).unwrap();
        let tb = TensorBoard::open(&run).unwrap();
        assert_eq!(fs::metadata(tb.path()).unwrap().len(), len);
        assert_eq!(events(&path), all[..3].to_vec());
        drop(tb);
        let _ = fs::remove_dir_all(&dir);
    }
}
