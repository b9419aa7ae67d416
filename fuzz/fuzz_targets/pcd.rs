//! The PCD reader (ASCII and binary) on arbitrary bytes: `read_pcd`.
//!
//! The steps are `unicorrn_tests::fuzz_entry::pcd`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::pcd(data));
