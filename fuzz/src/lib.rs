//! Helpers shared by the fuzz targets (`fuzz_targets/`): the config walk used by both the
//! `config` and the `yaml` targets, and the request header read from raw bytes (the protocol crate's reader).
//!
//! The property every target checks: the entry point returns `Ok` or `Err`, never panics
//! (overflow checks and debug assertions are on in fuzz builds), and never allocates
//! absurdly (libFuzzer's `-rss_limit_mb` / `-malloc_limit_mb`, set by `run-all`).
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "fuzz support code, std only"
)]

use std::path::PathBuf;
use std::sync::OnceLock;

use unicorrn_model::{ModelConfig, SafetensorsFile, UniCorrn};
use unicorrn_protocol::RequestHeader;

/// The tiny fixture weights (`UNICORRN_FIXTURE_DIR`, else `../shared/fixtures/tiny` beside
/// the repository), loaded once; `None` when they are absent (the config target then only
/// checks the config against its own bounds).
fn tiny_weights() -> Option<&'static SafetensorsFile> {
    static WEIGHTS: OnceLock<Option<SafetensorsFile>> = OnceLock::new();
    WEIGHTS
        .get_or_init(|| {
            let dir = std::env::var_os("UNICORRN_FIXTURE_DIR").map_or_else(
                || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/fixtures/tiny"),
                PathBuf::from,
            );
            SafetensorsFile::open(dir.join("weights.safetensors")).ok()
        })
        .as_ref()
}

/// Everything a command does with a config before and while building the model: the
/// bounds check, every section's accessor, the check against the tiny weights and, when
/// the config agrees with them, the model's load itself (whose allocations follow the
/// config: the fuzzer's memory limit is the property).
pub fn exercise_config(config: &ModelConfig) {
    let checked = config.check();
    let _ = config.image_size();
    let _ = config.ptv3();
    let _ = config.vit();
    let _ = config.decoder();
    let _ = config.fusion();
    let _ = config.upsamplers();
    if checked.is_err() {
        return;
    }
    let Some(weights) = tiny_weights() else {
        return;
    };
    if config.check_weights(weights).is_ok() {
        let _ = UniCorrn::load(config, weights);
    }
}

/// Bytes of a request header (`PROTOCOL.md`).
pub const HEADER_BYTES: usize = RequestHeader::BYTES;

/// The request header in `bytes` ([`RequestHeader::from_le_bytes`]).
pub fn request_header(bytes: &[u8; HEADER_BYTES]) -> RequestHeader {
    RequestHeader::from_le_bytes(bytes)
}
