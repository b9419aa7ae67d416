//! The official `.pth` checkpoint reader (zip + pickle subset) on arbitrary bytes:
//! `PthCheckpoint::from_bytes`, then every tensor loaded as a weight source. Never a panic,
//! never an absurd allocation.
//!
//! The steps are `unicorrn_tests::fuzz_entry::pth`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::pth(data));
