//! Hostile input to the model crate's readers of outside bytes (issue 13): images (bombs,
//! truncation), NPY / PCD / PLY headers whose arithmetic overflows, files that are
//! directories or devices, configs with absurd or unknown values, checkpoints with
//! non-finite weights. Every case checks that the error names the file or field and the
//! value, and that nothing panics. The small inputs are `tests/hostile/read-*`; large ones
//! are made here.
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a failed test")]

use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use unicorrn_model::{
    FileProblem, MAX_IMAGE_PIXELS, ModelConfig, PreprocessError, Preset, PthCheckpoint,
    SafetensorsFile, UniCorrn, decode_image, normalize_imagenet_rgb8, normalize_resize_rgb8,
    parse_npy, read_cloud_file, read_file_bounded, read_npy, read_pcd, read_ply, resize_bilinear,
};
use unicorrn_tests::crc32;

fn hostile(name: &str) -> PathBuf {
    let p = unicorrn_tests::repo_root().join("tests/hostile").join(name);
    assert!(p.is_file(), "{} is missing", p.display());
    p
}

fn bytes(name: &str) -> Vec<u8> {
    std::fs::read(hostile(name)).unwrap()
}

fn asset(name: &str) -> Vec<u8> {
    let p = unicorrn_tests::repo_root().join("tests/assets").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The problem text of a cloud reader's error.
fn cloud_problem(r: Result<Vec<[f64; 3]>, PreprocessError>) -> String {
    match r {
        Err(PreprocessError::Cloud { problem, .. }) => problem,
        other => panic!("expected a cloud error, got {other:?}"),
    }
}

fn temp_dir(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "unicorrn-hostile-readers-{}-{label}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

// ---------------------------------------------------------------------------------------
// Images.

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend((data.len() as u32).to_be_bytes());
    let mut body = kind.to_vec();
    body.extend(data);
    out.extend(&body);
    out.extend(crc32(&body).to_be_bytes());
}

/// A PNG whose header claims `width × height` (colour type 0 grey or 2 RGB, 8 bits) and
/// whose pixel data is a few bytes: only a reader that trusts the header allocates.
fn png_claiming(width: u32, height: u32, colour: u8) -> Vec<u8> {
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend(width.to_be_bytes());
    ihdr.extend(height.to_be_bytes());
    ihdr.extend([8, colour, 0, 0, 0]);
    chunk(&mut png, b"IHDR", &ihdr);
    // A zlib stream of one stored, empty block: valid, and far too short.
    chunk(
        &mut png,
        b"IDAT",
        &[0x78, 0x01, 0x01, 0x00, 0x00, 0xFF, 0xFF, 0, 0, 0, 1],
    );
    chunk(&mut png, b"IEND", &[]);
    png
}

#[test]
fn a_22000_square_grey_png_is_refused_from_its_header() {
    match decode_image(&png_claiming(22_000, 22_000, 0)) {
        Err(e @ PreprocessError::ImageTooLarge { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains("22000×22000") && text.contains(&MAX_IMAGE_PIXELS.to_string()),
                "{text}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_13000_square_rgb_png_is_refused_from_its_header() {
    assert!(matches!(
        decode_image(&png_claiming(13_000, 13_000, 2)),
        Err(PreprocessError::ImageTooLarge {
            width: 13_000,
            height: 13_000,
            ..
        })
    ));
}

#[test]
fn an_image_at_the_pixel_limit_passes_the_size_check() {
    // 10 000 × 10 000 is exactly the limit: refused for its missing pixels, not its size.
    match decode_image(&png_claiming(10_000, 10_000, 0)) {
        Err(PreprocessError::ImageDecode { .. }) => {}
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_truncated_jpeg_is_refused() {
    let jpeg = asset("image_a.jpg");
    decode_image(&jpeg).expect("the whole file decodes");
    for cut in [jpeg.len() * 6 / 10, jpeg.len() - 2] {
        match decode_image(&jpeg[..cut]) {
            Err(PreprocessError::ImageDecode { reason }) => {
                assert!(reason.contains("truncated JPEG"), "cut at {cut}: {reason}");
            }
            other => panic!("cut at {cut}: {other:?}"),
        }
    }
}

#[test]
fn a_truncated_png_is_refused() {
    let path = unicorrn_tests::repo_root().join("../shared/assets/image_a.png");
    let png = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    for cut in [png.len() / 3, png.len() - 20] {
        assert!(
            matches!(
                decode_image(&png[..cut]),
                Err(PreprocessError::ImageDecode { .. })
            ),
            "cut at {cut}"
        );
    }
}

#[test]
fn bytes_that_are_no_image_are_named() {
    match decode_image(&[0u8; 64]) {
        Err(PreprocessError::ImageDecode { reason }) => {
            assert!(reason.contains("not a PNG or JPEG"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_fused_resize_matches_normalise_then_resize_bit_for_bit() {
    // A deterministic pseudo-random image, odd sizes, down and up.
    let (w, h) = (37, 23);
    let mut state = 0x1234_5678u32;
    let rgb: Vec<u8> = (0..w * h * 3)
        .map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        })
        .collect();
    for (oh, ow) in [(8, 16), (48, 64), (23, 37), (1, 1)] {
        let two_pass =
            resize_bilinear(&normalize_imagenet_rgb8(w, h, &rgb).unwrap(), oh, ow).unwrap();
        let fused = normalize_resize_rgb8(w, h, &rgb, oh, ow).unwrap();
        assert_eq!((fused.width, fused.height), (ow, oh));
        let same = fused
            .data
            .iter()
            .zip(&two_pass.data)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same && fused.data.len() == two_pass.data.len(), "{oh}×{ow}");
    }
}

// ---------------------------------------------------------------------------------------
// NPY, PCD, PLY.

#[test]
fn a_seven_byte_npy_is_truncated_not_a_panic() {
    let p = cloud_problem(read_npy(&bytes("read-npy-7-bytes.npy")));
    assert!(p.contains("truncated at byte 7"), "{p}");
}

#[test]
fn an_npy_truncated_inside_its_header_says_where() {
    let p = cloud_problem(read_npy(&bytes("read-npy-truncated-header.npy")));
    assert!(p.contains("truncated at byte 30"), "{p}");
}

#[test]
fn an_npy_header_that_is_not_a_dict_says_so() {
    let p = cloud_problem(read_npy(&bytes("read-npy-not-a-dict.npy")));
    assert!(p.contains("not a Python dict"), "{p}");
}

#[test]
fn a_big_endian_npy_names_the_dtype_and_the_fix() {
    let p = cloud_problem(read_npy(&bytes("read-npy-big-endian.npy")));
    assert!(
        p.contains(">f4") && p.contains("big-endian") && p.contains("<f4"),
        "{p}"
    );
}

#[test]
fn an_npy_shape_whose_product_overflows_is_refused() {
    let p = cloud_problem(read_npy(&bytes("read-npy-shape-overflow.npy")));
    assert!(
        p.contains("overflows") && p.contains("4611686018427387904"),
        "{p}"
    );
    // The shared reader says the same to the CLI's query files.
    assert!(parse_npy(&bytes("read-npy-shape-overflow.npy")).is_err());
}

#[test]
fn a_pcd_whose_size_times_count_overflows_is_refused() {
    let p = cloud_problem(read_pcd(&bytes("read-pcd-size-count-overflow.pcd")));
    assert!(p.contains("SIZE × COUNT") && p.contains("overflows"), "{p}");
}

#[test]
fn a_pcd_whose_counts_overflow_is_refused() {
    let p = cloud_problem(read_pcd(&bytes("read-pcd-count-sum-overflow.pcd")));
    assert!(p.contains("COUNT") && p.contains("overflow"), "{p}");
}

#[test]
fn a_binary_ply_whose_skipped_elements_overflow_the_offset_is_refused() {
    let p = cloud_problem(read_ply(&bytes("read-ply-skip-overflow.ply")));
    assert!(p.contains("overflow"), "{p}");
}

#[test]
fn an_ascii_ply_whose_skipped_counts_overflow_is_refused() {
    let p = cloud_problem(read_ply(&bytes("read-ply-ascii-skip-overflow.ply")));
    assert!(p.contains("overflow"), "{p}");
}

// ---------------------------------------------------------------------------------------
// Files: limits, devices, directories.

#[test]
fn dev_zero_is_refused_at_the_limit() {
    let e = read_file_bounded(Path::new("/dev/zero"), "image", 1 << 20).unwrap_err();
    assert_eq!(
        e.problem,
        FileProblem::TooLarge {
            size: None,
            limit: 1 << 20
        }
    );
    let text = e.to_string();
    assert!(
        text.contains("/dev/zero") && text.contains("1048576"),
        "{text}"
    );
}

#[test]
fn a_directory_named_like_a_cloud_is_refused_as_a_directory() {
    let dir = temp_dir("cloud-dir").join("scan.ply");
    std::fs::create_dir_all(&dir).unwrap();
    let e = read_cloud_file(&dir).unwrap_err().to_string();
    assert!(
        e.contains("is a directory") && e.contains("scan.ply"),
        "{e}"
    );
}

#[test]
fn a_directory_as_weights_is_refused_as_a_directory() {
    let dir = std::env::temp_dir();
    let e = SafetensorsFile::open(&dir)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("is a directory"), "{e}");
    let e = PthCheckpoint::open(&dir).unwrap_err().to_string();
    assert!(e.contains("is a directory"), "{e}");
}

#[test]
fn a_device_as_weights_is_refused_by_kind() {
    let e = SafetensorsFile::open("/dev/zero")
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/dev/zero") && e.contains("not a regular file"),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------
// Configs.

fn tiny() -> Value {
    serde_json::from_str(include_str!("../../runtime/model/presets/tiny.json")).unwrap()
}

/// The tiny config with `path` (dotted) set to `value`.
fn tiny_with(path: &str, value: Value) -> ModelConfig {
    let mut root = tiny();
    let mut at = &mut root;
    let keys: Vec<&str> = path.split('.').collect();
    for k in &keys[..keys.len() - 1] {
        at = &mut at[*k];
    }
    at[keys[keys.len() - 1]] = value;
    ModelConfig::from_json(&root.to_string()).unwrap()
}

/// The error of checking `config`, as text.
fn config_error(config: &ModelConfig) -> String {
    config.check().unwrap_err().to_string()
}

#[test]
fn absurd_sizes_are_refused_by_field_and_value() {
    for (field, value) in [
        ("BACKBONE.IMAGE.EMBED_DIM", json!(1_000_000_000u64)),
        ("BACKBONE.IMAGE.DEPTH", json!(1_000_000_000u64)),
        ("DECODER.K", json!(1_000_000_000u64)),
        ("FEAT_ENCODER.DEC_EMBED_DIM", json!(0)),
    ] {
        let e = config_error(&tiny_with(field, value.clone()));
        assert!(
            e.contains(field) && e.contains(&value.to_string()),
            "{field}: {e}"
        );
    }
    let e = config_error(&tiny_with(
        "BACKBONE.POINT_CLOUD.ENC_CHANNELS",
        json!([16, 16, 1_000_000_000u64]),
    ));
    assert!(
        e.contains("ENC_CHANNELS") && e.contains("1000000000"),
        "{e}"
    );
}

#[test]
fn an_absurd_mlp_ratio_is_refused() {
    for ratio in [json!(1e300), json!(-4.0), json!(0.0)] {
        let e = config_error(&tiny_with("BACKBONE.IMAGE.MLP_RATIO", ratio.clone()));
        assert!(e.contains("BACKBONE.IMAGE.MLP_RATIO"), "{ratio}: {e}");
    }
    let e = config_error(&tiny_with("DECODER.MLP_RATIO", json!(1e300)));
    assert!(e.contains("DECODER.MLP_RATIO"), "{e}");
}

#[test]
fn an_absurd_image_size_is_refused() {
    let c = tiny_with("IMG_SIZE", json!([1_000_000_000u64, 1_000_000_000u64]));
    let e = c.image_size().unwrap_err().to_string();
    assert!(e.contains("IMG_SIZE") && e.contains("1000000000"), "{e}");
    let e = tiny_with("IMG_SIZE", json!([100, 96]))
        .image_size()
        .unwrap_err();
    assert!(e.to_string().contains("multiple of PATCH_SIZE"), "{e}");
}

#[test]
fn unknown_names_are_refused_listing_the_accepted_ones() {
    let e = config_error(&tiny_with("BACKBONE.IMAGE.ACTIVATION", json!("swish")));
    assert!(e.contains("swish") && e.contains("gelu"), "{e}");
    let e = config_error(&tiny_with("FEAT_ENCODER.POINT_ORDER", json!(["z", "foo"])));
    assert!(e.contains("foo") && e.contains("hilbert-trans"), "{e}");
    let e = config_error(&tiny_with(
        "FEAT_ENCODER.PCD_UPSAMPLER.POINT_ORDER",
        json!([]),
    ));
    assert!(e.contains("POINT_ORDER") && e.contains("0 orders"), "{e}");
}

#[test]
fn deeply_nested_json_is_a_clean_error() {
    let text = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    let e = ModelConfig::from_json(&text).unwrap_err().to_string();
    assert!(e.contains("recursion limit"), "{e}");
}

fn fixture(name: &str) -> PathBuf {
    let dir = std::env::var_os("UNICORRN_FIXTURE_DIR").map_or_else(
        || unicorrn_tests::repo_root().join("../shared/fixtures/tiny"),
        PathBuf::from,
    );
    let p = dir.join(name);
    assert!(
        p.is_file(),
        "{} is missing (set UNICORRN_FIXTURE_DIR)",
        p.display()
    );
    p
}

#[test]
fn a_config_that_disagrees_with_the_weights_is_refused_before_building() {
    let weights = SafetensorsFile::open(fixture("weights.safetensors")).unwrap();
    let e = UniCorrn::load(&tiny_with("BACKBONE.IMAGE.DEPTH", json!(200)), &weights)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("BACKBONE.IMAGE.DEPTH") && e.contains("200"),
        "{e}"
    );
    let e = UniCorrn::load(
        &tiny_with("BACKBONE.IMAGE.EMBED_DIM", json!(4096)),
        &weights,
    )
    .map(|_| ())
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("EMBED_DIM") && e.contains("patch_embed.proj.weight"),
        "{e}"
    );
}

#[test]
fn a_non_finite_weight_is_named_by_its_tensor() {
    let mut file = std::fs::read(fixture("weights.safetensors")).unwrap();
    let header_len = u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(&file[8..8 + header_len]).unwrap();
    let key = "img_encoder.enc_blocks.0.norm1.weight";
    let start = header[key]["data_offsets"][0].as_u64().unwrap() as usize + 8 + header_len;
    file[start + 4..start + 8].copy_from_slice(&f32::NAN.to_le_bytes());
    let weights = SafetensorsFile::from_bytes(file).unwrap();
    let config = Preset::Tiny.config().unwrap();
    let e = UniCorrn::load(&config, &weights)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(key) && e.contains("element 1") && e.contains("NaN"),
        "{e}"
    );
}
