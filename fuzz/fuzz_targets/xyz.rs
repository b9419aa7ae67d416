//! The XYZ text reader on arbitrary text: `read_xyz`.
//!
//! The steps are `unicorrn_tests::fuzz_entry::xyz`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::xyz(data));
