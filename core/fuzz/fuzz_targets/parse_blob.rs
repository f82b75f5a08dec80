//! Fuzzes the weight-blob parser and, for blobs it accepts, every engine built from them.
//! Input = one control byte + the blob. Control bit 0 set: the blob's trailing CRC-32 is
//! rewritten so the fuzzer reaches the structure checks behind the checksum.
#![no_main]

use dembpo_core_fuzz::exercise_with_control;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| exercise_with_control(data));
