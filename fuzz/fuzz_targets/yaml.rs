//! The YAML subset of the official configs on arbitrary text: `yaml::to_json`, and what
//! `--config FILE.yml` does next (the JSON text to `ModelConfig`, its bounds, its sections,
//! the check against the tiny weights and the load).
#![no_main]

use libfuzzer_sys::fuzz_target;
use unicorrn_model::ModelConfig;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(json) = unicorrn_model::yaml::to_json(&text) else {
        return;
    };
    if let Ok(config) = ModelConfig::from_json(&json.to_string()) {
        unicorrn_fuzz::exercise_config(&config);
    }
});
