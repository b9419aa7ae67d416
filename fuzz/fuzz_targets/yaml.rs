//! The YAML subset of the official configs on arbitrary text: `yaml::to_json`, and what
//! `--config FILE.yml` does next (the JSON text to `ModelConfig`, its bounds, its sections,
//! the check against the tiny weights and the load).
//!
//! The steps are `unicorrn_tests::fuzz_entry::yaml`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::yaml(data));
