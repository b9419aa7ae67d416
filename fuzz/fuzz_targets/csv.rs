//! The correspondence CSV of `unicorrn solve` on arbitrary text: `parse_csv_rows` with the
//! column count of each estimator (essential 4, pnp 5, rigid 6). Accepted rows have exactly
//! that many values, all finite.
//!
//! The steps are `unicorrn_tests::fuzz_entry::csv`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::csv(data));
