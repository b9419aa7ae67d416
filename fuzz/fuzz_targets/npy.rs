//! The one NPY parser on arbitrary bytes: `parse_npy` (header, dtype, shape arithmetic)
//! with every value read back, and the point-cloud reader on top of it, `read_npy`.
//!
//! The steps are `unicorrn_tests::fuzz_entry::npy`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::npy(data));
