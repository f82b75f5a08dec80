//! The TensorBoard event-file format, written by hand: TFRecord framing around `Event` protocol
//! buffers that carry scalar summaries.
//!
//! A TFRecord is `u64 length (LE) · u32 masked CRC-32C of those 8 bytes · data · u32 masked
//! CRC-32C of the data`, where the mask is `((crc >> 15) | (crc << 17)) + 0xa282ead8`
//! (TensorFlow's `tensorflow/core/lib/hash/crc32c.h`). Each record's data is one `Event`
//! (`tensorboard/compat/proto/event.proto`):
//!
//! | field | number | wire type | used for |
//! |---|---|---|---|
//! | `wall_time` | 1 | fixed64 (double) | seconds since the Unix epoch |
//! | `step` | 2 | varint (int64) | the run's env step |
//! | `file_version` | 3 | length-delimited | `"brain.Event:2"`, the file's first event |
//! | `summary` | 5 | length-delimited | a `Summary` of `Value { tag = 1, simple_value = 2 (float) }` |
//!
//! Why by hand and not a crate: the encoding above is about a hundred lines and needs none of
//! protobuf's generality (no decoding, four fields), whereas `prost` brings a code generator or
//! derive macros and the TensorBoard writer crates pull in a protobuf runtime and are
//! unmaintained. What this module writes is checked by TensorBoard's own reader
//! (`shell/tests/cli_monitor.rs` loads it with `EventAccumulator` from the pinned `tensorboard`
//! package). CRC-32C (Castagnoli) is not the CRC-32 (IEEE) that checkpoints use through
//! `crc32fast`: the two polynomials differ, and the format prescribes this one.

/// The Castagnoli polynomial, bit-reversed.
const CASTAGNOLI: u32 = 0x82F6_3B78;

/// The byte-at-a-time lookup table of CRC-32C, built at compile time.
const TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u32;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ CASTAGNOLI
            } else {
                crc >> 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// CRC-32C (Castagnoli) of `data`.
pub fn crc32c(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc = TABLE[((crc ^ u32::from(b)) & 0xff) as usize] ^ (crc >> 8);
    }
    !crc
}

/// The masked CRC-32C TFRecord stores (masking keeps a CRC of data that holds CRCs robust).
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Appends one TFRecord holding `data` to `out`.
pub fn append_record(out: &mut Vec<u8>, data: &[u8]) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
}

/// The version string TensorBoard expects in a file's first event.
pub const FILE_VERSION: &str = "brain.Event:2";

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7f) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A protobuf key: field number and wire type (0 varint, 1 fixed64, 2 length-delimited,
/// 5 fixed32).
fn key(out: &mut Vec<u8>, field: u32, wire: u32) {
    varint(out, u64::from((field << 3) | wire));
}

fn length_delimited(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    key(out, field, 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn event_head(out: &mut Vec<u8>, wall_time: f64, step: i64) {
    key(out, 1, 1);
    out.extend_from_slice(&wall_time.to_le_bytes());
    if step != 0 {
        key(out, 2, 0);
        // int64 is encoded as its two's-complement u64
        varint(out, step as u64);
    }
}

/// The encoded `Event { wall_time, file_version: "brain.Event:2" }` that opens a file.
pub fn file_version_event(wall_time: f64) -> Vec<u8> {
    let mut out = Vec::new();
    event_head(&mut out, wall_time, 0);
    length_delimited(&mut out, 3, FILE_VERSION.as_bytes());
    out
}

/// The encoded `Event { wall_time, step, summary: { value: [{ tag, simple_value }, …] } }`,
/// written into `out` (cleared first); `scratch` is reused between calls.
pub fn scalars_event_into(
    out: &mut Vec<u8>,
    scratch: &mut Vec<u8>,
    wall_time: f64,
    step: i64,
    values: impl IntoIterator<Item = (impl AsRef<str>, f32)>,
) {
    out.clear();
    event_head(out, wall_time, step);
    // the Summary message, built in `scratch` so its length is known
    let mut summary = Vec::new();
    for (tag, value) in values {
        scratch.clear();
        length_delimited(scratch, 1, tag.as_ref().as_bytes());
        key(scratch, 2, 5);
        scratch.extend_from_slice(&value.to_le_bytes());
        length_delimited(&mut summary, 1, scratch);
    }
    length_delimited(out, 5, &summary);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_published_check_values() {
        // RFC 3720 §B.4 and the CRC catalogue's check value for "123456789"
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(crc32c(&[0xffu8; 32]), 0x62A8_AB43);
        let ascending: Vec<u8> = (0..32).collect();
        assert_eq!(crc32c(&ascending), 0x46DD_794E);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn records_frame_their_data() {
        let mut out = Vec::new();
        append_record(&mut out, b"abc");
        assert_eq!(out.len(), 8 + 4 + 3 + 4);
        assert_eq!(&out[..8], &3u64.to_le_bytes());
        assert_eq!(
            &out[8..12],
            &masked_crc32c(&3u64.to_le_bytes()).to_le_bytes()
        );
        assert_eq!(&out[12..15], b"abc");
        assert_eq!(&out[15..], &masked_crc32c(b"abc").to_le_bytes());
    }

    #[test]
    fn events_encode_as_protobuf() {
        let v = file_version_event(1.5);
        let mut want = vec![0x09];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&[0x1a, 13]);
        want.extend_from_slice(b"brain.Event:2");
        assert_eq!(v, want);

        let (mut out, mut scratch) = (Vec::new(), Vec::new());
        scalars_event_into(&mut out, &mut scratch, 2.0, 300, [("a/b", 0.25f32)]);
        let mut want = vec![0x09];
        want.extend_from_slice(&2.0f64.to_le_bytes());
        // step 300 = 0b10_0101100 → varint ac 02
        want.extend_from_slice(&[0x10, 0xac, 0x02]);
        // summary (field 5) of one value (field 1) of tag "a/b" and simple_value 0.25
        let mut value = vec![0x0a, 3];
        value.extend_from_slice(b"a/b");
        value.push(0x15);
        value.extend_from_slice(&0.25f32.to_le_bytes());
        let mut summary = vec![0x0a, value.len() as u8];
        summary.extend_from_slice(&value);
        want.extend_from_slice(&[0x2a, summary.len() as u8]);
        want.extend_from_slice(&summary);
        assert_eq!(out, want);
    }
}
