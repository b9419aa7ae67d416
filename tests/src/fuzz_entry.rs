//! What each byte-input fuzz target does with one input, in one place: the targets in
//! `fuzz/fuzz_targets/` call these, and `integration/fuzz_regressions.rs` replays every seed
//! and every promoted finding through the same functions, so the two can never drift apart.
//!
//! The property: each entry returns, never panics (fuzz builds turn on overflow checks and
//! debug assertions). The `assert!`s below are the invariants a successful parse promises.

use std::path::PathBuf;
use std::sync::OnceLock;

use unicorrn_cli::inputs::{QueryFile, read_queries};
use unicorrn_model::{
    MAX_IMAGE_PIXELS, ModelConfig, PthCheckpoint, SafetensorsFile, UniCorrn, decode_image,
    normalize_resize_rgb8, parse_csv_rows, parse_npy, read_npy, read_pcd, read_ply, read_xyz,
};
use unicorrn_nn::WeightSource;
use unicorrn_protocol::{Limits, RequestHeader, ValidRequest, validate_request};

/// What a byte-input target does with one input.
pub type Entry = fn(&[u8]);

/// The byte-input targets, by name, with their entry: the fuzz targets of the same name call
/// the same function. (`serialize` and `attention` take structured inputs and stay in
/// `fuzz/fuzz_targets/`.)
pub const ENTRIES: &[(&str, Entry)] = &[
    ("pth", pth),
    ("safetensors", safetensors),
    ("ply", ply),
    ("pcd", pcd),
    ("npy", npy),
    ("xyz", xyz),
    ("queries", queries),
    ("csv", csv),
    ("yaml", yaml),
    ("config", config),
    ("protocol", protocol_entry),
    ("image", image),
];

/// A PyTorch zip checkpoint: every key listed is loaded.
pub fn pth(bytes: &[u8]) {
    let Ok(checkpoint) = PthCheckpoint::from_bytes(bytes.to_vec()) else {
        return;
    };
    let _ = (checkpoint.dropped(), checkpoint.stripped_module_prefix());
    let keys = checkpoint.keys();
    assert_eq!(keys.len(), checkpoint.len());
    for key in keys {
        let _ = checkpoint.load(&key);
    }
}

/// A safetensors file: every key is read raw and loaded.
pub fn safetensors(bytes: &[u8]) {
    let Ok(file) = SafetensorsFile::from_bytes(bytes.to_vec()) else {
        return;
    };
    let _ = file.metadata();
    let keys = file.keys();
    assert_eq!(keys.len(), file.len());
    for key in keys {
        if let Some(raw) = file.raw(&key) {
            let _ = (raw.dtype, raw.shape, raw.bytes.len());
        }
        let _ = file.load(&key);
    }
}

/// A PLY cloud.
pub fn ply(bytes: &[u8]) {
    let _ = read_ply(bytes);
}

/// A PCD cloud.
pub fn pcd(bytes: &[u8]) {
    let _ = read_pcd(bytes);
}

/// An NPY array (its element count agrees with its shape), and the same bytes as a cloud.
pub fn npy(bytes: &[u8]) {
    if let Ok(array) = parse_npy(bytes) {
        let count = array
            .shape
            .iter()
            .try_fold(1usize, |n, &d| n.checked_mul(d));
        let values = array.values_f64();
        assert_eq!(
            Some(values.len()),
            count,
            "values of shape {:?}",
            array.shape
        );
    }
    let _ = read_npy(bytes);
}

/// An XYZ text cloud (bytes read lossily as UTF-8, as the CLI reads the file).
pub fn xyz(bytes: &[u8]) {
    let _ = read_xyz(&String::from_utf8_lossy(bytes));
}

/// A query file, read from a per-process scratch file (in `/dev/shm` where there is one:
/// no disk traffic per execution) that is removed afterwards, since the reader takes a
/// path and picks the format by its contents.
pub fn queries(bytes: &[u8]) {
    static SCRATCH: OnceLock<PathBuf> = OnceLock::new();
    let path = SCRATCH.get_or_init(|| {
        let shm = PathBuf::from("/dev/shm");
        let dir = if shm.is_dir() {
            shm
        } else {
            std::env::temp_dir()
        };
        dir.join(format!("unicorrn-fuzz-queries-{}", std::process::id()))
    });
    if std::fs::write(path, bytes).is_err() {
        return;
    }
    match read_queries(path) {
        Ok(QueryFile::Pixels(q)) => drop(q),
        Ok(QueryFile::Points(p)) => drop(p),
        Err(_) => {}
    }
    // Nothing is left behind in /dev/shm (a test run calls this for every seed).
    let _ = std::fs::remove_file(path);
}

/// A correspondence CSV with 4, 5 or 6 columns: a parse has rows, each as wide as asked
/// and finite.
pub fn csv(bytes: &[u8]) {
    let text = String::from_utf8_lossy(bytes);
    for cols in [4, 5, 6] {
        if let Ok(rows) = parse_csv_rows(&text, cols) {
            assert!(!rows.is_empty());
            assert!(
                rows.iter()
                    .all(|r| r.len() == cols && r.iter().all(|v| v.is_finite()))
            );
        }
    }
}

/// An official YAML config, through the YAML subset and then as [`config`].
pub fn yaml(bytes: &[u8]) {
    if let Ok(json) = unicorrn_model::yaml::to_json(&String::from_utf8_lossy(bytes))
        && let Ok(config) = ModelConfig::from_json(&json.to_string())
    {
        exercise_config(&config);
    }
}

/// A `config.json`.
pub fn config(bytes: &[u8]) {
    if let Ok(config) = ModelConfig::from_json(&String::from_utf8_lossy(bytes)) {
        exercise_config(&config);
    }
}

/// The tiny fixture weights (`UNICORRN_FIXTURE_DIR`, else `../shared/fixtures/tiny` beside
/// the repository), read once; `None` when they are absent, and the config entries then
/// check a config against its own bounds only.
fn tiny_weights() -> Option<&'static SafetensorsFile> {
    static WEIGHTS: OnceLock<Option<SafetensorsFile>> = OnceLock::new();
    WEIGHTS
        .get_or_init(|| {
            let dir = std::env::var_os("UNICORRN_FIXTURE_DIR").map_or_else(
                || crate::repo_root().join("../shared/fixtures/tiny"),
                PathBuf::from,
            );
            SafetensorsFile::open(dir.join("weights.safetensors")).ok()
        })
        .as_ref()
}

/// Everything a command does with a config before and while building the model: the bounds
/// check, every section's accessor, the check against the tiny weights and, when the config
/// agrees with them, the load itself (its allocations follow the config, so the fuzzer's
/// memory limit is the property there).
fn exercise_config(config: &ModelConfig) {
    let checked = config.check();
    let _ = config.image_size();
    let _ = config.ptv3();
    let _ = config.vit();
    let _ = config.decoder();
    let _ = config.fusion();
    let _ = config.upsamplers();
    if let (Ok(()), Some(weights)) = (checked, tiny_weights())
        && config.check_weights(weights).is_ok()
    {
        let _ = UniCorrn::load(config, weights);
    }
}

/// What [`protocol`] made of one input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RequestOutcome {
    /// Shorter than the control byte and a header.
    Short,
    /// Refused by `validate_request`.
    Refused,
    /// Validated; `values_ok` is the value rules' verdict (finite points, queries inside).
    Valid {
        /// The payload was copied to an address off its 8-byte alignment.
        misaligned: bool,
        /// `ValidRequest::check_values` passed.
        values_ok: bool,
    },
}

/// A request as the server reads it: byte 0 is a control byte (bit 0: the payload one byte
/// off its 8-byte alignment), the next [`RequestHeader::BYTES`] the header as `PROTOCOL.md`
/// lays it out, the rest the payload. A request that validates is read through every
/// accessor the server uses: queries (explicit and grid, on the network grid too), the value
/// rules and the response size.
pub fn protocol(bytes: &[u8]) -> RequestOutcome {
    let Some((&control, rest)) = bytes.split_first() else {
        return RequestOutcome::Short;
    };
    let Some((head, body)) = rest.split_first_chunk::<{ RequestHeader::BYTES }>() else {
        return RequestOutcome::Short;
    };
    let header = RequestHeader::from_le_bytes(head);
    // An 8-byte aligned buffer, as iceoryx2's payloads are (64-aligned), or one byte off.
    let misaligned = control & 1 == 1;
    let shift = usize::from(misaligned);
    let mut words = vec![0u64; (body.len() + shift).div_ceil(8)];
    let buffer: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
    buffer[shift..shift + body.len()].copy_from_slice(body);
    let payload = &buffer[shift..shift + body.len()];
    let limits = Limits::default();
    let Ok(valid) = validate_request(&header, payload, &limits) else {
        return RequestOutcome::Refused;
    };
    exercise_request(&valid, &limits);
    if let Ok(grid) = valid.on_network_grid((512, 384), &limits) {
        exercise_request(&grid, &limits);
    }
    RequestOutcome::Valid {
        misaligned,
        values_ok: valid.check_values().is_ok(),
    }
}

fn protocol_entry(bytes: &[u8]) {
    let _ = protocol(bytes);
}

fn exercise_request(valid: &ValidRequest<'_>, limits: &Limits) {
    assert!(valid.row_count <= limits.max_queries as usize);
    assert!(valid.response_floats() <= limits.max_response_floats());
    let mut q = [0f32; 3];
    let last = valid.row_count.saturating_sub(1);
    for i in [0, 1, valid.row_count / 2, last] {
        if i < valid.row_count {
            assert!(
                valid.query(i, &mut q).is_some(),
                "query {i} of {}",
                valid.row_count
            );
        }
    }
    assert!(valid.query(valid.row_count, &mut q).is_none());
    let _ = valid.check_queries();
    let _ = valid.check_values();
}

/// An encoded image: a decode stays within the pixel limit, has three bytes a pixel and
/// resizes to a small network grid.
pub fn image(bytes: &[u8]) {
    let Ok(image) = decode_image(bytes) else {
        return;
    };
    let pixels = image.width * image.height;
    assert!(pixels > 0 && pixels as u64 <= MAX_IMAGE_PIXELS);
    assert_eq!(image.data.len(), 3 * pixels);
    assert!(
        normalize_resize_rgb8(image.width, image.height, &image.data, 12, 16).is_ok(),
        "a decoded {}×{} image resizes",
        image.width,
        image.height
    );
}
