//! `config.json` on arbitrary text: `ModelConfig::from_json`, its bounds (`check`), every
//! section's accessor, and, for a config that agrees with the tiny fixture weights, the
//! model's load (which must not allocate from an unchecked value).
//!
//! The steps are `unicorrn_tests::fuzz_entry::config`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::config(data));
