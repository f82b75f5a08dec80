//! Checkpoints: the whole state of a training run in one file, so that `dembpo train --resume`
//! continues it byte for byte (issue 9).
//!
//! File layout (all integers little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `DEMBPOCK` |
//! | 4 | format version ([`FORMAT_VERSION`]) |
//! | 8 | payload length `n` |
//! | n | payload: a sequence of named, typed records |
//! | 4 | CRC-32 (IEEE) of everything before it |
//!
//! A record is `name length (u16) | name | kind (u8) | count (u64) | count values`. The reader
//! asks for each record by name and kind in the order the writer wrote them, so a checkpoint of
//! another configuration (other network sizes, another algorithm) fails on the first record that
//! differs, with its name, instead of loading garbage.
//!
//! Files are written atomically ([`crate::files::write_atomic`]: temporary file, fsync, rename,
//! fsync of the folder) as `checkpoints/step-<N>.ckpt`; the two newest are kept. A crash or a
//! second SIGINT while one is being written leaves the previous ones untouched.

use std::fs;
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use thiserror::Error;

/// The checkpoint format this build writes and reads.
/// Version 3: the model-based learner's `D_model` is in the learner's scope (version 2 kept it
/// in the loop's).
pub const FORMAT_VERSION: u32 = 3;
const MAGIC: [u8; 8] = *b"DEMBPOCK";
const HEADER_LEN: usize = 8 + 4 + 8;
const TRAILER_LEN: usize = 4;
/// Checkpoints kept in a run folder.
pub const KEEP: usize = 2;
/// The folder inside a run folder.
pub const DIR: &str = "checkpoints";

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CheckpointError {
    #[error("{0}: not a dembpo checkpoint (wrong magic bytes)")]
    NotACheckpoint(PathBuf),
    #[error(
        "{path}: checkpoint format version {found}, but this dembpo reads version {FORMAT_VERSION}; resume it with the dembpo version that wrote it"
    )]
    Version { path: PathBuf, found: u32 },
    #[error(
        "{path}: truncated checkpoint ({got} bytes, its header announces {expected}); resume from an older checkpoint with --checkpoint FILE"
    )]
    Truncated {
        path: PathBuf,
        got: u64,
        expected: u64,
    },
    #[error(
        "{path}: corrupt checkpoint (CRC-32 {computed:08x}, stored {stored:08x}); resume from an older checkpoint with --checkpoint FILE"
    )]
    Checksum {
        path: PathBuf,
        stored: u32,
        computed: u32,
    },
    /// A record differs from what this run expects: another configuration wrote the checkpoint.
    #[error("checkpoint does not match this run: expected record '{expected}', found '{found}'")]
    Layout { expected: String, found: String },
    #[error("checkpoint record '{name}' holds {got} values, this run needs {expected}")]
    Length {
        name: String,
        expected: usize,
        got: usize,
    },
    #[error("checkpoint record '{name}': {reason}")]
    Invalid { name: String, reason: String },
    #[error("no checkpoint in {0}")]
    None(PathBuf),
    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
}

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError {
    let path = path.to_path_buf();
    move |source| CheckpointError::Io { what, path, source }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
enum Kind {
    U64 = 1,
    F64 = 2,
    F32s = 3,
    F64s = 4,
    U64s = 5,
    Bytes = 6,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::U64 => "u64",
            Kind::F64 => "f64",
            Kind::F32s => "f32 array",
            Kind::F64s => "f64 array",
            Kind::U64s => "u64 array",
            Kind::Bytes => "bytes",
        }
    }
    /// Bytes per element of a record of this kind.
    fn width(self) -> usize {
        match self {
            Kind::U64 | Kind::F64 | Kind::F64s | Kind::U64s => 8,
            Kind::F32s => 4,
            Kind::Bytes => 1,
        }
    }
    fn from_u8(b: u8) -> Option<Self> {
        Some(match b {
            1 => Kind::U64,
            2 => Kind::F64,
            3 => Kind::F32s,
            4 => Kind::F64s,
            5 => Kind::U64s,
            6 => Kind::Bytes,
            _ => return None,
        })
    }
}

/// Builds a checkpoint payload record by record.
#[derive(Debug, Default)]
pub struct StateWriter {
    buf: Vec<u8>,
    prefix: String,
}

impl StateWriter {
    pub fn new() -> Self {
        Self::default()
    }

    /// Records written inside `f` get `scope/` in front of their names.
    pub fn scope(&mut self, scope: &str, f: impl FnOnce(&mut Self)) {
        let len = self.prefix.len();
        self.prefix.push_str(scope);
        self.prefix.push('/');
        f(self);
        self.prefix.truncate(len);
    }

    fn tag(&mut self, name: &str, kind: Kind, count: usize) {
        let full = self.prefix.len() + name.len();
        let full = u16::try_from(full).expect("record names are short");
        self.buf.extend_from_slice(&full.to_le_bytes());
        self.buf.extend_from_slice(self.prefix.as_bytes());
        self.buf.extend_from_slice(name.as_bytes());
        self.buf.push(kind as u8);
        self.buf.extend_from_slice(&(count as u64).to_le_bytes());
    }

    pub fn u64(&mut self, name: &str, v: u64) {
        self.tag(name, Kind::U64, 1);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn usize(&mut self, name: &str, v: usize) {
        self.u64(name, v as u64);
    }
    pub fn bool(&mut self, name: &str, v: bool) {
        self.u64(name, u64::from(v));
    }
    pub fn f64(&mut self, name: &str, v: f64) {
        self.tag(name, Kind::F64, 1);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f32s(&mut self, name: &str, v: &[f32]) {
        self.tag(name, Kind::F32s, v.len());
        self.buf.reserve(4 * v.len());
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn f64s(&mut self, name: &str, v: &[f64]) {
        self.tag(name, Kind::F64s, v.len());
        self.buf.reserve(8 * v.len());
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn u64s(&mut self, name: &str, v: &[u64]) {
        self.tag(name, Kind::U64s, v.len());
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn bytes(&mut self, name: &str, v: &[u8]) {
        self.tag(name, Kind::Bytes, v.len());
        self.buf.extend_from_slice(v);
    }
    /// The generator's 256-bit state.
    pub fn rng(&mut self, name: &str, rng: &Xoshiro256PlusPlus) {
        self.u64s(name, &rng_state(rng));
    }

    /// The payload written so far.
    pub fn into_payload(self) -> Vec<u8> {
        self.buf
    }
}

/// A value type of the array records: its record kind and little-endian width.
trait Element: Sized {
    const KIND: Kind;
    const SIZE: usize;
    fn from_le(bytes: &[u8]) -> Self;
}

impl Element for f32 {
    const KIND: Kind = Kind::F32s;
    const SIZE: usize = 4;
    fn from_le(b: &[u8]) -> Self {
        f32::from_le_bytes(b.try_into().expect("4 bytes"))
    }
}

impl Element for f64 {
    const KIND: Kind = Kind::F64s;
    const SIZE: usize = 8;
    fn from_le(b: &[u8]) -> Self {
        f64::from_le_bytes(b.try_into().expect("8 bytes"))
    }
}

impl Element for u64 {
    const KIND: Kind = Kind::U64s;
    const SIZE: usize = 8;
    fn from_le(b: &[u8]) -> Self {
        u64::from_le_bytes(b.try_into().expect("8 bytes"))
    }
}

/// Reads a payload back in the order it was written.
#[derive(Debug)]
pub struct StateReader<'a> {
    buf: &'a [u8],
    pos: usize,
    prefix: String,
}

impl<'a> StateReader<'a> {
    pub fn new(payload: &'a [u8]) -> Self {
        Self {
            buf: payload,
            pos: 0,
            prefix: String::new(),
        }
    }

    /// The counterpart of [`StateWriter::scope`].
    pub fn scope<T>(
        &mut self,
        scope: &str,
        f: impl FnOnce(&mut Self) -> Result<T, CheckpointError>,
    ) -> Result<T, CheckpointError> {
        let len = self.prefix.len();
        self.prefix.push_str(scope);
        self.prefix.push('/');
        let out = f(self);
        self.prefix.truncate(len);
        out
    }

    fn take(&mut self, n: usize, expected: &str) -> Result<&'a [u8], CheckpointError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        match end {
            Some(end) => {
                let s = &self.buf[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(CheckpointError::Layout {
                expected: expected.to_string(),
                found: "the end of the checkpoint".into(),
            }),
        }
    }

    /// The next record's full name (its length prefix and the name itself, consumed).
    fn record_name(&mut self, expected: &str) -> Result<&'a [u8], CheckpointError> {
        let len = u16::from_le_bytes(self.take(2, expected)?.try_into().expect("2 bytes"));
        self.take(usize::from(len), expected)
    }

    /// The kind byte and element count that follow a record's name (consumed).
    fn record_kind_and_count(&mut self, expected: &str) -> Result<(u8, u64), CheckpointError> {
        let kind = self.take(1, expected)?[0];
        let count = u64::from_le_bytes(self.take(8, expected)?.try_into().expect("8 bytes"));
        Ok((kind, count))
    }

    /// Reads the next record's header, which must be `name` of `kind`; returns its count.
    fn expect(&mut self, name: &str, kind: Kind) -> Result<usize, CheckpointError> {
        let expected = format!("{}{name} ({})", self.prefix, kind.name());
        let found_name = self.record_name(&expected)?;
        let (found_kind, count) = self.record_kind_and_count(&expected)?;
        let name_ok = found_name.len() == self.prefix.len() + name.len()
            && found_name.starts_with(self.prefix.as_bytes())
            && &found_name[self.prefix.len()..] == name.as_bytes();
        let kind = Some(kind);
        if !name_ok || Kind::from_u8(found_kind) != kind {
            return Err(CheckpointError::Layout {
                expected,
                found: format!(
                    "{} ({})",
                    String::from_utf8_lossy(found_name),
                    Kind::from_u8(found_kind).map_or("unknown kind", Kind::name)
                ),
            });
        }
        usize::try_from(count).map_err(|_| CheckpointError::Invalid {
            name: name.into(),
            reason: "count too large".into(),
        })
    }

    /// Whether the next record is called `name` (in the current scope), without consuming it:
    /// for fields a later layout added.
    pub fn next_is(&mut self, name: &str) -> bool {
        let pos = self.pos;
        let want = self.full(name);
        let found = self.record_name(&want).is_ok_and(|n| n == want.as_bytes());
        self.pos = pos;
        found
    }

    fn full(&self, name: &str) -> String {
        format!("{}{name}", self.prefix)
    }

    pub fn u64(&mut self, name: &str) -> Result<u64, CheckpointError> {
        let n = self.expect(name, Kind::U64)?;
        self.check_len(name, 1, n)?;
        Ok(u64::from_le_bytes(
            self.take(8, name)?.try_into().expect("8 bytes"),
        ))
    }
    pub fn usize(&mut self, name: &str) -> Result<usize, CheckpointError> {
        let v = self.u64(name)?;
        usize::try_from(v).map_err(|_| CheckpointError::Invalid {
            name: self.full(name),
            reason: format!("{v} does not fit this machine's usize"),
        })
    }
    pub fn bool(&mut self, name: &str) -> Result<bool, CheckpointError> {
        match self.u64(name)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(CheckpointError::Invalid {
                name: self.full(name),
                reason: format!("{v} is not a boolean"),
            }),
        }
    }
    pub fn f64(&mut self, name: &str) -> Result<f64, CheckpointError> {
        let n = self.expect(name, Kind::F64)?;
        self.check_len(name, 1, n)?;
        Ok(f64::from_le_bytes(
            self.take(8, name)?.try_into().expect("8 bytes"),
        ))
    }

    fn check_len(&self, name: &str, expected: usize, got: usize) -> Result<(), CheckpointError> {
        if expected == got {
            Ok(())
        } else {
            Err(CheckpointError::Length {
                name: self.full(name),
                expected,
                got,
            })
        }
    }

    /// An `f32` array of exactly `out.len()` values into `out`.
    pub fn f32s_into(&mut self, name: &str, out: &mut [f32]) -> Result<(), CheckpointError> {
        self.array_into(name, out)
    }
    /// An `f32` array of any length.
    pub fn f32s(&mut self, name: &str) -> Result<Vec<f32>, CheckpointError> {
        self.array(name)
    }
    pub fn f64s_into(&mut self, name: &str, out: &mut [f64]) -> Result<(), CheckpointError> {
        self.array_into(name, out)
    }
    pub fn f64s(&mut self, name: &str) -> Result<Vec<f64>, CheckpointError> {
        self.array(name)
    }
    pub fn u64s(&mut self, name: &str) -> Result<Vec<u64>, CheckpointError> {
        self.array(name)
    }

    /// An array of exactly `out.len()` values into `out`.
    fn array_into<T: Element>(&mut self, name: &str, out: &mut [T]) -> Result<(), CheckpointError> {
        let n = self.expect(name, T::KIND)?;
        self.check_len(name, out.len(), n)?;
        let bytes = self.take(T::SIZE * n, name)?;
        for (o, b) in out.iter_mut().zip(bytes.chunks_exact(T::SIZE)) {
            *o = T::from_le(b);
        }
        Ok(())
    }
    /// An array of any length.
    fn array<T: Element>(&mut self, name: &str) -> Result<Vec<T>, CheckpointError> {
        let n = self.expect(name, T::KIND)?;
        let bytes = self.take(n.saturating_mul(T::SIZE), name)?;
        Ok(bytes.chunks_exact(T::SIZE).map(T::from_le).collect())
    }
    pub fn bytes(&mut self, name: &str) -> Result<&'a [u8], CheckpointError> {
        let n = self.expect(name, Kind::Bytes)?;
        self.take(n, name)
    }
    pub fn rng(&mut self, name: &str) -> Result<Xoshiro256PlusPlus, CheckpointError> {
        let s = self.u64s(name)?;
        let state: [u64; 4] = s
            .as_slice()
            .try_into()
            .map_err(|_| CheckpointError::Length {
                name: self.full(name),
                expected: 4,
                got: s.len(),
            })?;
        if state == [0; 4] {
            return Err(CheckpointError::Invalid {
                name: self.full(name),
                reason: "the all-zero state is not a xoshiro state".into(),
            });
        }
        Ok(rng_from_state(state))
    }

    /// Passes over every record whose name starts with `scope/` (inside the current scope),
    /// e.g. the loop's replay pools when only the learner's networks are wanted.
    pub fn skip_scope(&mut self, scope: &str) -> Result<(), CheckpointError> {
        let prefix = format!("{}{scope}/", self.prefix);
        // a record header needs at least its 2-byte name length; fewer bytes is the end
        while self.buf.len().saturating_sub(self.pos) >= 2 {
            let at = self.pos;
            let name = self.record_name("a record name")?;
            if !name.starts_with(prefix.as_bytes()) {
                self.pos = at;
                return Ok(());
            }
            let expected = String::from_utf8_lossy(name).into_owned();
            let (kind, count) = self.record_kind_and_count(&expected)?;
            let Some(kind) = Kind::from_u8(kind) else {
                return Err(CheckpointError::Invalid {
                    name: expected,
                    reason: format!("unknown record kind {kind}"),
                });
            };
            let n = usize::try_from(count)
                .ok()
                .and_then(|c| c.checked_mul(kind.width()))
                .unwrap_or(usize::MAX);
            self.take(n, &expected)?;
        }
        Ok(())
    }

    /// Fails unless every record was read.
    pub fn finish(self) -> Result<(), CheckpointError> {
        if self.pos == self.buf.len() {
            Ok(())
        } else {
            Err(CheckpointError::Layout {
                expected: "the end of the checkpoint".into(),
                found: format!("{} more bytes", self.buf.len() - self.pos),
            })
        }
    }
}

/// The 256-bit state of a xoshiro256++ generator (through its serde form, the crate's only
/// accessor).
pub fn rng_state(rng: &Xoshiro256PlusPlus) -> [u64; 4] {
    #[derive(serde::Deserialize)]
    struct State {
        s: [u64; 4],
    }
    let value = serde_json::to_value(rng).expect("a xoshiro state serialises");
    serde_json::from_value::<State>(value)
        .expect("rand_xoshiro serialises its state as {s: [u64; 4]}")
        .s
}

/// The generator whose state is `state` (`from_seed` takes the state words little-endian).
pub fn rng_from_state(state: [u64; 4]) -> Xoshiro256PlusPlus {
    let mut seed = [0u8; 32];
    for (chunk, word) in seed.chunks_exact_mut(8).zip(state) {
        chunk.copy_from_slice(&word.to_le_bytes());
    }
    Xoshiro256PlusPlus::from_seed(seed)
}

/// Something whose mutable state goes into a checkpoint. `load_state` is called on an object
/// built from the same configuration, so only what changes while training is written.
pub trait Persist {
    fn save_state(&self, w: &mut StateWriter);
    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), CheckpointError>;
}

/// Header, payload and checksum of a checkpoint file.
pub fn encode(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + TRAILER_LEN);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Checks magic, version, length and checksum of a checkpoint file's bytes; returns the payload.
pub fn decode<'a>(path: &Path, bytes: &'a [u8]) -> Result<&'a [u8], CheckpointError> {
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return Err(CheckpointError::NotACheckpoint(path.to_path_buf()));
    }
    let truncated = |expected: u64| CheckpointError::Truncated {
        path: path.to_path_buf(),
        got: bytes.len() as u64,
        expected,
    };
    if bytes.len() < HEADER_LEN {
        return Err(truncated((HEADER_LEN + TRAILER_LEN) as u64));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            path: path.to_path_buf(),
            found: version,
        });
    }
    let n = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
    let total = n.saturating_add((HEADER_LEN + TRAILER_LEN) as u64);
    if (bytes.len() as u64) < total {
        return Err(truncated(total));
    }
    if bytes.len() as u64 > total {
        return Err(CheckpointError::Invalid {
            name: path.display().to_string(),
            reason: format!(
                "{} bytes after the checksum: the file is corrupt",
                bytes.len() as u64 - total
            ),
        });
    }
    let body = bytes.len() - TRAILER_LEN;
    let stored = u32::from_le_bytes(bytes[body..].try_into().expect("4 bytes"));
    let computed = crc32fast::hash(&bytes[..body]);
    if stored != computed {
        return Err(CheckpointError::Checksum {
            path: path.to_path_buf(),
            stored,
            computed,
        });
    }
    Ok(&bytes[HEADER_LEN..body])
}

/// `checkpoints/step-<step>.ckpt` (zero-padded, so names sort by step).
pub fn file_name(step: u64) -> String {
    format!("step-{step:012}.ckpt")
}

fn step_of(name: &str) -> Option<u64> {
    name.strip_prefix("step-")?
        .strip_suffix(".ckpt")?
        .parse()
        .ok()
}

/// The checkpoints in `dir`, oldest first.
pub fn list(dir: &Path) -> Result<Vec<(u64, PathBuf)>, CheckpointError> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(io("cannot read", dir))? {
        let entry = entry.map_err(io("cannot read", dir))?;
        if let Some(step) = entry.file_name().to_str().and_then(step_of) {
            out.push((step, entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// Writes `payload` as the checkpoint of `step` into `dir` atomically, then deletes all but the
/// [`KEEP`] newest. Returns the file written.
pub fn write(dir: &Path, step: u64, payload: &[u8]) -> Result<PathBuf, CheckpointError> {
    fs::create_dir_all(dir).map_err(io("cannot create", dir))?;
    let path = dir.join(file_name(step));
    crate::files::write_atomic(&path, &encode(payload)).map_err(io("cannot write", &path))?;
    let all = list(dir)?;
    for (_, old) in all.iter().rev().skip(KEEP) {
        fs::remove_file(old).map_err(io("cannot remove", old))?;
    }
    Ok(path)
}

/// Reads and verifies a checkpoint file; returns its payload.
pub fn read(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    let bytes = fs::read(path).map_err(io("cannot read checkpoint", path))?;
    decode(path, &bytes)?;
    let end = bytes.len() - TRAILER_LEN;
    Ok(bytes[HEADER_LEN..end].to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    fn payload() -> Vec<u8> {
        let mut w = StateWriter::new();
        w.u64("step", 42);
        w.scope("sac", |w| {
            w.f32s("actor", &[1.0, -2.5, f32::MIN_POSITIVE]);
            w.f64("alpha", 0.125);
        });
        w.bool("done", true);
        w.bytes("text", b"hello");
        w.rng("rng", &Xoshiro256PlusPlus::seed_from_u64(7));
        w.into_payload()
    }

    #[test]
    fn a_skipped_scope_leaves_the_reader_at_the_next_record() {
        let p = payload();
        let mut r = StateReader::new(&p);
        assert_eq!(r.u64("step").unwrap(), 42);
        r.skip_scope("sac").unwrap();
        assert!(r.bool("done").unwrap());
        // A scope that is not next skips nothing.
        r.skip_scope("sac").unwrap();
        assert_eq!(r.bytes("text").unwrap(), b"hello");
        r.rng("rng").unwrap();
        r.finish().unwrap();
        // A record cut short is an error, not a silent stop.
        let mut r = StateReader::new(&p[..p.len() - 40]);
        r.u64("step").unwrap();
        assert!(r.skip_scope("sac").is_ok());
        let mut cut = StateReader::new(&p[..30]);
        cut.u64("step").unwrap();
        assert!(matches!(
            cut.skip_scope("sac"),
            Err(CheckpointError::Layout { .. })
        ));
    }

    #[test]
    fn records_round_trip_in_order() {
        let p = payload();
        let mut r = StateReader::new(&p);
        assert_eq!(r.u64("step").unwrap(), 42);
        let mut actor = [0.0f32; 3];
        r.scope("sac", |r| {
            r.f32s_into("actor", &mut actor)?;
            assert_eq!(r.f64("alpha")?, 0.125);
            Ok(())
        })
        .unwrap();
        assert_eq!(actor, [1.0, -2.5, f32::MIN_POSITIVE]);
        assert!(r.bool("done").unwrap());
        assert_eq!(r.bytes("text").unwrap(), b"hello");
        let mut a = r.rng("rng").unwrap();
        let mut b = Xoshiro256PlusPlus::seed_from_u64(7);
        assert_eq!(a.next_u64(), b.next_u64());
        r.finish().unwrap();
    }

    #[test]
    fn rng_state_round_trips_mid_stream() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        for _ in 0..17 {
            rng.next_u64();
        }
        let mut copy = rng_from_state(rng_state(&rng));
        for _ in 0..5 {
            assert_eq!(copy.next_u64(), rng.next_u64());
        }
    }

    #[test]
    fn a_different_layout_names_the_record() {
        let p = payload();
        let mut r = StateReader::new(&p);
        let err = r.f64("step").unwrap_err().to_string();
        assert!(err.contains("expected record 'step (f64)'"), "{err}");
        assert!(err.contains("found 'step (u64)'"), "{err}");
        let mut r = StateReader::new(&p);
        r.u64("step").unwrap();
        let mut short = [0.0f32; 2];
        let err = r
            .scope("sac", |r| r.f32s_into("actor", &mut short))
            .unwrap_err();
        assert!(
            matches!(err, CheckpointError::Length { ref name, expected: 2, got: 3 } if name == "sac/actor"),
            "{err}"
        );
        let mut r = StateReader::new(&p);
        r.u64("step").unwrap();
        assert!(r.finish().is_err());
    }

    #[test]
    fn corruption_truncation_and_versions_are_detected() {
        let path = Path::new("x.ckpt");
        let file = encode(&payload());
        assert_eq!(decode(path, &file).unwrap(), payload().as_slice());
        for i in [0, 9, 13, 25, file.len() / 2, file.len() - 1] {
            let mut bad = file.clone();
            bad[i] ^= 0x10;
            assert!(
                decode(path, &bad).is_err(),
                "flipping byte {i} went unnoticed"
            );
        }
        let mut bad = file.clone();
        bad[30] ^= 1;
        assert!(matches!(
            decode(path, &bad),
            Err(CheckpointError::Checksum { .. })
        ));
        for len in [3, 15, 40, file.len() - 1] {
            assert!(matches!(
                decode(path, &file[..len]),
                Err(CheckpointError::Truncated { .. } | CheckpointError::NotACheckpoint(_))
            ));
        }
        let mut old = file.clone();
        old[8..12].copy_from_slice(&(FORMAT_VERSION - 1).to_le_bytes());
        let err = decode(path, &old).unwrap_err();
        assert!(
            matches!(err, CheckpointError::Version { found, .. } if found == FORMAT_VERSION - 1),
            "{err}"
        );
        assert!(
            err.to_string()
                .contains(&format!("reads version {FORMAT_VERSION}"))
        );
        assert!(matches!(
            decode(path, b"PK\x03\x04 not a checkpoint"),
            Err(CheckpointError::NotACheckpoint(_))
        ));
    }

    /// Reads `payload()`'s records; any error is fine, a panic is not.
    fn read_all(p: &[u8]) -> Result<(), CheckpointError> {
        let mut r = StateReader::new(p);
        r.u64("step")?;
        let mut actor = [0.0f32; 3];
        r.scope("sac", |r| {
            r.f32s_into("actor", &mut actor)?;
            r.f64("alpha").map(|_| ())
        })?;
        r.bool("done")?;
        r.bytes("text")?;
        r.rng("rng")?;
        r.finish()
    }

    /// Damage inside a payload whose checksum was recomputed (what the CRC cannot catch): every
    /// single-byte change and every truncation is an error or a clean read, never a panic or
    /// an allocation sized by a corrupt count.
    #[test]
    fn damaged_payloads_fail_cleanly() {
        let p = payload();
        for i in 0..p.len() {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut bad = p.clone();
                bad[i] ^= flip;
                let _ = read_all(&bad);
            }
            let _ = read_all(&p[..i]);
        }
        let mut huge = p.clone();
        // the first record's count field: claim 2^60 values
        huge[2 + 4 + 1..2 + 4 + 1 + 8].copy_from_slice(&(1u64 << 60).to_le_bytes());
        assert!(read_all(&huge).is_err());
        read_all(&p).unwrap();
    }

    #[test]
    fn only_the_newest_two_are_kept() {
        let dir = std::env::temp_dir().join(format!("dembpo-ckpt-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        for step in [100, 300, 200, 400] {
            write(&dir, step, &payload()).unwrap();
        }
        let steps: Vec<u64> = list(&dir).unwrap().into_iter().map(|(s, _)| s).collect();
        assert_eq!(steps, vec![300, 400]);
        assert_eq!(read(&dir.join(file_name(400))).unwrap(), payload());
        let leftovers = fs::read_dir(&dir).unwrap().count();
        assert_eq!(leftovers, 2, "no temporary files remain");
        let _ = fs::remove_dir_all(&dir);
    }
}
