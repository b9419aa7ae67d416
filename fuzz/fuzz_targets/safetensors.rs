//! Safetensors checkpoints on arbitrary bytes: `SafetensorsFile::from_bytes` (the same
//! parser `open` runs on a memory map), then every tensor's raw view and its f32 load.
//! Never a panic, never an absurd allocation.
//!
//! The steps are `unicorrn_tests::fuzz_entry::safetensors`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::safetensors(data));
