//! `config.json` on arbitrary text: `ModelConfig::from_json`, its bounds (`check`), every
//! section's accessor, and, for a config that agrees with the tiny fixture weights, the
//! model's load (which must not allocate from an unchecked value).
#![no_main]

use libfuzzer_sys::fuzz_target;
use unicorrn_model::ModelConfig;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(config) = ModelConfig::from_json(&text) {
        unicorrn_fuzz::exercise_config(&config);
    }
});
