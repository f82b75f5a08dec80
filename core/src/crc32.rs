//! CRC-32 (IEEE 802.3 polynomial, reflected, as used by zlib, PNG and gzip).
//!
//! Parameters (the "CRC-32/ISO-HDLC" entry of Greg Cook's CRC catalogue): width 32, polynomial
//! 0x04C11DB7 (reflected form 0xEDB88320), initial value 0xFFFFFFFF, input and output reflected,
//! final XOR 0xFFFFFFFF, check value for `b"123456789"` = 0xCBF43926.

/// Reflected IEEE polynomial (0x04C11DB7 bit-reversed).
const POLY_REFLECTED: u32 = 0xEDB8_8320;

/// Byte-at-a-time lookup table, built at compile time.
const TABLE: [u32; 256] = build_table();

const fn build_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                POLY_REFLECTED ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

/// Incremental CRC-32 state: `Crc32::new().update(a).update(b).finish() == crc32(a ++ b)`.
#[derive(Clone, Copy, Debug)]
pub struct Crc32 {
    state: u32,
}

impl Default for Crc32 {
    fn default() -> Self {
        Self::new()
    }
}

impl Crc32 {
    /// Fresh state (initial value 0xFFFFFFFF).
    pub const fn new() -> Self {
        Self { state: 0xFFFF_FFFF }
    }

    /// Feeds `bytes` into the checksum.
    #[must_use]
    pub fn update(mut self, bytes: &[u8]) -> Self {
        let mut c = self.state;
        for &b in bytes {
            c = TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
        }
        self.state = c;
        self
    }

    /// The checksum of everything fed so far (final XOR applied).
    pub const fn finish(self) -> u32 {
        self.state ^ 0xFFFF_FFFF
    }
}

/// CRC-32 (IEEE) of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    Crc32::new().update(bytes).finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catalogue_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn empty_and_known_strings() {
        assert_eq!(crc32(b""), 0);
        // zlib.crc32(b"The quick brown fox jumps over the lazy dog") == 0x414FA339
        assert_eq!(
            crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
    }

    #[test]
    fn incremental_equals_one_shot() {
        let data = b"dembpo weight blob";
        let (a, b) = data.split_at(7);
        assert_eq!(Crc32::new().update(a).update(b).finish(), crc32(data));
    }
}
