//! Helpers shared by the fuzz targets (`fuzz_targets/`): the config walk used by both the
//! `config` and the `yaml` targets, and the request header read from raw bytes.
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
use unicorrn_protocol::{RequestHeader, Section};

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
pub const HEADER_BYTES: usize = 184;

/// The request header in `bytes`: `PROTOCOL.md`'s layout, little-endian, no padding.
pub fn request_header(bytes: &[u8; HEADER_BYTES]) -> RequestHeader {
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
    let section = |at: usize| Section {
        offset: u64_at(at),
        len: u64_at(at + 8),
    };
    RequestHeader {
        magic: u32_at(0),
        version: u32_at(4),
        request_id: u64_at(8),
        direction: u32_at(16),
        query_mode: u32_at(20),
        flags: u32_at(24),
        grid_step: u32_at(28),
        source_width: u32_at(32),
        source_height: u32_at(36),
        source_format: u32_at(40),
        target_width: u32_at(44),
        target_height: u32_at(48),
        target_format: u32_at(52),
        source_point_count: u32_at(56),
        target_point_count: u32_at(60),
        query_count: u32_at(64),
        deadline_ms: u32_at(68),
        cycle_radius: f32::from_bits(u32_at(72)),
        voxel_size: f32::from_bits(u32_at(76)),
        seed: u64_at(80),
        client_listener_lo: u64_at(88),
        client_listener_hi: u64_at(96),
        source_image: section(104),
        target_image: section(120),
        source_points: section(136),
        target_points: section(152),
        queries: section(168),
    }
}
