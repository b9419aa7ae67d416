//! Replays every fuzz finding and every fuzz seed through the entry point its fuzz target
//! calls (`fuzz/fuzz_targets/<target>.rs`, same steps): `tests/fuzz-regressions/<target>/*`
//! and `fuzz/seeds/<target>/*`. Each must come back `Ok` or `Err`, never panic. A crash
//! found by `fuzz/run-all` is promoted by dropping its input into
//! `tests/fuzz-regressions/<target>/` (and fixing the parser); this test then keeps it
//! fixed. (The memory half of the fuzz property, libFuzzer's limits, is not re-checked here.)
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a failed test")]

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use unicorrn_cli::inputs::read_queries;
use unicorrn_model::{
    MAX_IMAGE_PIXELS, ModelConfig, PthCheckpoint, SafetensorsFile, UniCorrn, decode_image,
    normalize_resize_rgb8, parse_npy, read_npy, read_pcd, read_ply, read_xyz,
};
use unicorrn_nn::WeightSource;
use unicorrn_protocol::{Limits, RequestHeader, ValidRequest, validate_request};

/// The byte-input targets this test replays; `tests/fuzz-regressions/` may hold no other.
const TARGETS: &[&str] = &[
    "pth",
    "safetensors",
    "ply",
    "pcd",
    "npy",
    "xyz",
    "queries",
    "csv",
    "yaml",
    "config",
    "protocol",
    "image",
];

fn inputs(target: &str) -> Vec<PathBuf> {
    let root = unicorrn_tests::repo_root();
    let mut files = Vec::new();
    for dir in [
        root.join("tests/fuzz-regressions").join(target),
        root.join("fuzz/seeds").join(target),
    ] {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            if path.is_file() {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

/// Runs `entry` on every input of `target`; fails naming every input that panicked.
fn replay(target: &str, entry: impl Fn(&Path, &[u8])) {
    let files = inputs(target);
    assert!(
        !files.is_empty(),
        "no seeds for fuzz target {target} (fuzz/make-seeds writes them)"
    );
    let panicked: Vec<String> = files
        .iter()
        .filter(|path| {
            let bytes = std::fs::read(path).unwrap();
            catch_unwind(AssertUnwindSafe(|| entry(path, &bytes))).is_err()
        })
        .map(|path| path.display().to_string())
        .collect();
    assert!(
        panicked.is_empty(),
        "{target}: {} of {} inputs panicked: {panicked:#?}",
        panicked.len(),
        files.len()
    );
}

#[test]
fn only_known_targets_have_regressions() {
    let dir = unicorrn_tests::repo_root().join("tests/fuzz-regressions");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    for entry in entries {
        let entry = entry.unwrap();
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.path().is_dir() {
            assert!(
                TARGETS.contains(&name.as_str()),
                "tests/fuzz-regressions/{name}/: no replay for that target (known: {TARGETS:?})"
            );
        }
    }
}

#[test]
fn pth() {
    replay("pth", |_, bytes| {
        if let Ok(checkpoint) = PthCheckpoint::from_bytes(bytes.to_vec()) {
            let _ = (checkpoint.dropped(), checkpoint.stripped_module_prefix());
            for key in checkpoint.keys() {
                let _ = checkpoint.load(&key);
            }
        }
    });
}

#[test]
fn safetensors() {
    replay("safetensors", |_, bytes| {
        if let Ok(file) = SafetensorsFile::from_bytes(bytes.to_vec()) {
            let _ = file.metadata();
            for key in file.keys() {
                let _ = file.raw(&key).map(|r| r.bytes.len());
                let _ = file.load(&key);
            }
        }
    });
}

#[test]
fn ply() {
    replay("ply", |_, bytes| drop(read_ply(bytes)));
}

#[test]
fn pcd() {
    replay("pcd", |_, bytes| drop(read_pcd(bytes)));
}

#[test]
fn npy() {
    replay("npy", |_, bytes| {
        if let Ok(array) = parse_npy(bytes) {
            let count = array
                .shape
                .iter()
                .try_fold(1usize, |n, &d| n.checked_mul(d));
            assert_eq!(Some(array.values_f64().len()), count);
        }
        let _ = read_npy(bytes);
    });
}

#[test]
fn xyz() {
    replay("xyz", |_, bytes| {
        drop(read_xyz(&String::from_utf8_lossy(bytes)))
    });
}

#[test]
fn queries() {
    let dir = std::env::temp_dir().join(format!("unicorrn-fuzz-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    replay("queries", |path, bytes| {
        let copy = dir.join(path.file_name().unwrap());
        std::fs::write(&copy, bytes).unwrap();
        let _ = read_queries(&copy);
    });
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn csv() {
    replay("csv", |_, bytes| {
        let text = String::from_utf8_lossy(bytes);
        for cols in [4, 5, 6] {
            if let Ok(rows) = unicorrn_model::parse_csv_rows(&text, cols) {
                assert!(
                    rows.iter()
                        .all(|r| r.len() == cols && r.iter().all(|v| v.is_finite()))
                );
            }
        }
    });
}

/// The tiny fixture weights, when present (as the fuzz targets use them).
fn tiny_weights() -> Option<SafetensorsFile> {
    let dir = std::env::var_os("UNICORRN_FIXTURE_DIR").map_or_else(
        || unicorrn_tests::repo_root().join("../shared/fixtures/tiny"),
        PathBuf::from,
    );
    SafetensorsFile::open(dir.join("weights.safetensors")).ok()
}

/// `fuzz/src/lib.rs`'s `exercise_config`.
fn exercise_config(config: &ModelConfig, weights: Option<&SafetensorsFile>) {
    let checked = config.check();
    let _ = config.image_size();
    let _ = config.ptv3();
    let _ = config.vit();
    let _ = config.decoder();
    let _ = config.fusion();
    let _ = config.upsamplers();
    if let (Ok(()), Some(weights)) = (checked, weights)
        && config.check_weights(weights).is_ok()
    {
        let _ = UniCorrn::load(config, weights);
    }
}

#[test]
fn yaml() {
    let weights = tiny_weights();
    replay("yaml", |_, bytes| {
        if let Ok(json) = unicorrn_model::yaml::to_json(&String::from_utf8_lossy(bytes))
            && let Ok(config) = ModelConfig::from_json(&json.to_string())
        {
            exercise_config(&config, weights.as_ref());
        }
    });
}

#[test]
fn config() {
    let weights = tiny_weights();
    replay("config", |_, bytes| {
        if let Ok(config) = ModelConfig::from_json(&String::from_utf8_lossy(bytes)) {
            exercise_config(&config, weights.as_ref());
        }
    });
}

fn exercise_request(valid: &ValidRequest<'_>) {
    let mut q = [0f32; 3];
    for i in [0, 1, valid.row_count / 2, valid.row_count.saturating_sub(1)] {
        if i < valid.row_count {
            assert!(valid.query(i, &mut q).is_some());
        }
    }
    assert!(valid.query(valid.row_count, &mut q).is_none());
    let _ = valid.check_queries();
    let _ = valid.check_values();
    let _ = valid.response_floats();
}

/// The layout of the `protocol` target: a control byte (bit 0: payload one byte off its
/// alignment), the 184-byte header, the payload. Seeds named `valid-*` must validate.
#[test]
fn protocol() {
    replay("protocol", |path, bytes| {
        let Some((&control, rest)) = bytes.split_first() else {
            return;
        };
        let Some((head, body)) = rest.split_first_chunk::<{ RequestHeader::BYTES }>() else {
            return;
        };
        let header = RequestHeader::from_le_bytes(head);
        let misalign = usize::from(control & 1);
        let mut words = vec![0u64; (body.len() + misalign).div_ceil(8)];
        let buffer: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        buffer[misalign..misalign + body.len()].copy_from_slice(body);
        let payload = &buffer[misalign..misalign + body.len()];
        let limits = Limits::default();
        let result = validate_request(&header, payload, &limits);
        let name = path.file_name().unwrap().to_string_lossy();
        if name.starts_with("valid-") && misalign == 0 {
            let valid = result.as_ref().unwrap_or_else(|v| panic!("{name}: {v:?}"));
            assert!(valid.check_values().is_ok(), "{name}");
        }
        if let Ok(valid) = result {
            exercise_request(&valid);
            if let Ok(grid) = valid.on_network_grid((512, 384), &limits) {
                exercise_request(&grid);
            }
        }
    });
}

#[test]
fn image() {
    replay("image", |_, bytes| {
        if let Ok(image) = decode_image(bytes) {
            let pixels = image.width * image.height;
            assert!(pixels > 0 && pixels as u64 <= MAX_IMAGE_PIXELS);
            assert_eq!(image.data.len(), 3 * pixels);
            normalize_resize_rgb8(image.width, image.height, &image.data, 12, 16).unwrap();
        }
    });
}
