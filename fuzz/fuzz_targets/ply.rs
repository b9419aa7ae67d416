//! The PLY reader (ASCII, binary little- and big-endian) on arbitrary bytes: `read_ply`.
//!
//! The steps are `unicorrn_tests::fuzz_entry::ply`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::ply(data));
