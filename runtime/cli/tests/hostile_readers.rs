//! Hostile input to the `unicorrn` binary's readers of outside bytes (issue 13): images that
//! are bombs, truncated or not images at all, devices and directories where files belong,
//! NPY / PCD / PLY headers whose arithmetic overflows, configs with absurd sizes, unknown
//! names or deep nesting. Each case checks the exit code, that stderr names the file or
//! field and the value, and the child's peak memory (its `ru_maxrss` from `wait4`; no
//! timing).
//!
//! The small inputs are `tests/hostile/read-*` at the repository root; large ones are
//! written here into a temporary directory.

#![allow(
    clippy::unwrap_used,
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a test binary: a panic is a failed test, and files are what it checks"
)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde_json::{Value, json};
use unicorrn_model::crc32;

mod support;
use support::{TempDir, asset, fixture, hostile, s};

const MIB: u64 = 1 << 20;

fn weights() -> PathBuf {
    fixture("weights.safetensors")
}

/// What a run of the binary left: exit code, stderr, peak resident memory in bytes.
struct Run {
    args: Vec<String>,
    code: Option<i32>,
    stderr: String,
    peak_rss: u64,
}

impl Run {
    fn describe(&self) -> String {
        format!(
            "`unicorrn {}` exited with {:?}, peak RSS {} MiB\nstderr:\n{}",
            self.args.join(" "),
            self.code,
            self.peak_rss / MIB,
            self.stderr
        )
    }

    /// Exit `code`, no panic, every needle in stderr, and peak memory under `max_rss`.
    fn expect(&self, code: i32, needles: &[&str], max_rss: u64) {
        assert_eq!(self.code, Some(code), "{}", self.describe());
        assert!(!self.stderr.contains("panicked"), "{}", self.describe());
        for n in needles {
            assert!(
                self.stderr.contains(n),
                "stderr lacks `{n}`\n{}",
                self.describe()
            );
        }
        assert!(
            self.peak_rss <= max_rss,
            "peak RSS {} MiB is over {} MiB\n{}",
            self.peak_rss / MIB,
            max_rss / MIB,
            self.describe()
        );
    }
}

/// Runs the binary and reaps it with `wait4`, which returns the child's own resource usage.
#[allow(
    unsafe_code,
    reason = "wait4 is the one call that gives one child's peak memory"
)]
fn run(args: &[&str]) -> Run {
    let dir = TempDir::new("stderr");
    let err_path = dir.path("stderr");
    let child = Command::new(env!("CARGO_BIN_EXE_unicorrn"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .expect("spawn the unicorrn binary");
    let pid = libc::pid_t::try_from(child.id()).unwrap();
    let mut status: libc::c_int = 0;
    // SAFETY: an all-zero `rusage` is a valid value of this plain C struct.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `pid` is our own child, not yet reaped (std never waits on its own); both
    // out-pointers are valid for writes for the duration of the call.
    let reaped = unsafe { libc::wait4(pid, &raw mut status, 0, &raw mut usage) };
    assert_eq!(reaped, pid, "wait4: {}", std::io::Error::last_os_error());
    // `std::process::Child` does not wait on drop: it forgets the reaped pid.
    drop(child);
    let code = libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status));
    Run {
        args: args.iter().map(|a| (*a).to_owned()).collect(),
        code,
        stderr: std::fs::read_to_string(&err_path).unwrap_or_default(),
        // Linux reports kilobytes.
        peak_rss: u64::try_from(usage.ru_maxrss).unwrap_or(0) * 1024,
    }
}

/// What a failing run of the tiny model may use: the binary, the model and its threads.
const SMALL: u64 = 200 * MIB;

/// `match A B` with the tiny model and `more` options.
fn match_tiny(a: &Path, b: &Path, more: &[&str]) -> Run {
    let w = weights();
    let mut args = vec!["match", s(a), s(b), "--preset", "tiny", "--weights", s(&w)];
    args.extend(more);
    args.push("--quiet");
    run(&args)
}

// ---------------------------------------------------------------------------------------
// Images.

/// A PNG whose header claims `width × height` (colour 0 grey, 2 RGB) over a few bytes of
/// pixel data: the decoder's own limits let a 22 000² grey image through.
fn png_claiming(width: u32, height: u32, colour: u8) -> Vec<u8> {
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8; 4], data: &[u8]| {
        png.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend(data);
        png.extend(&body);
        png.extend(crc32(&body).to_be_bytes());
    };
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend(height.to_be_bytes());
    ihdr.extend([8, colour, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(
        b"IDAT",
        &[0x78, 0x01, 0x01, 0x00, 0x00, 0xFF, 0xFF, 0, 0, 0, 1],
    );
    chunk(b"IEND", &[]);
    png
}

#[test]
fn a_22000_square_grey_png_is_refused_by_name_in_bounded_memory() {
    let dir = TempDir::new("bomb");
    let bomb = dir.write("bomb.png", &png_claiming(22_000, 22_000, 0));
    match_tiny(&bomb, &asset("image_b.jpg"), &[]).expect(
        1,
        &["bomb.png", "22000×22000", "100000000 pixels"],
        SMALL,
    );
}

#[test]
fn a_13000_square_rgb_png_is_refused_by_name_in_bounded_memory() {
    let dir = TempDir::new("bomb-rgb");
    let bomb = dir.write("rgb.png", &png_claiming(13_000, 13_000, 2));
    match_tiny(&asset("image_a.jpg"), &bomb, &[]).expect(1, &["rgb.png", "13000×13000"], SMALL);
}

#[test]
fn a_large_allowed_image_costs_a_small_multiple_of_its_pixels() {
    // 6000 × 6000 grey: 108 MB as RGB8, 432 MB as the f32 copy the old path made.
    let (w, h) = (6000u32, 6000u32);
    let dir = TempDir::new("large");
    let pixels: Vec<u8> = (0..w * h).map(|i| ((i % w) ^ (i / w)) as u8).collect();
    let grey = image::GrayImage::from_raw(w, h, pixels).unwrap();
    let path = dir.path("large.png");
    grey.save(&path).unwrap();
    drop(grey);
    let run = match_tiny(&path, &asset("image_b.jpg"), &["--grid", "64"]);
    let rgb = u64::from(w) * u64::from(h) * 3;
    // Decoded grey + RGB8 + the prepared copy, plus the tiny model's run.
    run.expect(0, &[], 3 * rgb + SMALL);
}

#[test]
fn a_truncated_jpeg_is_refused_by_name() {
    let dir = TempDir::new("truncated");
    let jpeg = std::fs::read(asset("image_a.jpg")).unwrap();
    let cut = dir.write("cut.jpg", &jpeg[..jpeg.len() * 7 / 10]);
    match_tiny(&cut, &asset("image_b.jpg"), &[]).expect(1, &["cut.jpg", "truncated JPEG"], SMALL);
}

#[test]
fn a_truncated_png_is_refused_by_name() {
    let dir = TempDir::new("truncated-png");
    let mut png = Vec::new();
    let img = image::RgbImage::from_fn(200, 150, |x, y| image::Rgb([x as u8, y as u8, 7]));
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let cut = dir.write("cut.png", &png[..png.len() / 2]);
    match_tiny(&cut, &asset("image_b.jpg"), &[]).expect(1, &["cut.png"], SMALL);
}

#[test]
fn dev_zero_as_an_image_fails_fast_naming_the_file() {
    match_tiny(Path::new("/dev/zero"), &asset("image_b.jpg"), &[]).expect(
        1,
        &["/dev/zero", "not a PNG or JPEG"],
        SMALL,
    );
}

#[test]
fn a_directory_as_an_image_is_refused_as_a_directory() {
    let dir = TempDir::new("image-dir");
    let d = dir.path("photo.jpg");
    std::fs::create_dir_all(&d).unwrap();
    match_tiny(&d, &asset("image_b.jpg"), &[]).expect(1, &["photo.jpg", "is a directory"], SMALL);
}

// ---------------------------------------------------------------------------------------
// Weights and configs.

#[test]
fn a_directory_as_weights_is_refused_as_a_directory() {
    let tmp = std::env::temp_dir();
    let a = asset("image_a.jpg");
    let b = asset("image_b.jpg");
    run(&[
        "match",
        s(&a),
        s(&b),
        "--preset",
        "tiny",
        "--weights",
        s(&tmp),
    ])
    .expect(1, &[s(&tmp), "is a directory"], SMALL);
}

#[test]
fn a_device_as_weights_is_refused_by_kind() {
    run(&["info", "--preset", "tiny", "--weights", "/dev/zero"]).expect(
        1,
        &["/dev/zero", "not a regular file"],
        SMALL,
    );
}

fn tiny_config() -> Value {
    serde_json::from_str(include_str!("../../model/presets/tiny.json")).unwrap()
}

/// `info` with the tiny config where `path` is set to `value`.
fn info_with(path: &str, value: Value) -> Run {
    let mut root = tiny_config();
    let keys: Vec<&str> = path.split('.').collect();
    let mut at = &mut root;
    for k in &keys[..keys.len() - 1] {
        at = &mut at[*k];
    }
    at[keys[keys.len() - 1]] = value;
    let dir = TempDir::new("config");
    let config = dir.write("config.json", root.to_string().as_bytes());
    let w = weights();
    run(&["info", "--config", s(&config), "--weights", s(&w)])
}

#[test]
fn an_embed_dim_of_a_billion_is_refused_before_allocating() {
    info_with("BACKBONE.IMAGE.EMBED_DIM", json!(1_000_000_000u64)).expect(
        1,
        &["BACKBONE.IMAGE.EMBED_DIM", "1000000000"],
        SMALL,
    );
}

#[test]
fn a_depth_of_a_billion_is_refused_before_allocating() {
    info_with("BACKBONE.IMAGE.DEPTH", json!(1_000_000_000u64)).expect(
        1,
        &["BACKBONE.IMAGE.DEPTH", "1000000000"],
        SMALL,
    );
}

#[test]
fn an_mlp_ratio_of_1e300_is_refused() {
    info_with("BACKBONE.IMAGE.MLP_RATIO", json!(1e300)).expect(
        1,
        &["BACKBONE.IMAGE.MLP_RATIO", "1e300"],
        SMALL,
    );
}

#[test]
fn info_refuses_an_image_size_of_a_billion() {
    info_with("IMG_SIZE", json!([1_000_000_000u64, 1_000_000_000u64])).expect(
        1,
        &["IMG_SIZE", "1000000000"],
        SMALL,
    );
}

#[test]
fn an_unknown_activation_is_refused_listing_gelu() {
    info_with("DECODER.ACTIVATION", json!("swish")).expect(
        1,
        &["DECODER.ACTIVATION", "swish", "gelu"],
        SMALL,
    );
}

#[test]
fn an_unknown_or_empty_point_order_is_refused() {
    info_with("FEAT_ENCODER.POINT_ORDER", json!(["foo"])).expect(
        1,
        &["FEAT_ENCODER.POINT_ORDER", "foo", "z-trans"],
        SMALL,
    );
    info_with("FEAT_ENCODER.POINT_ORDER", json!([])).expect(
        1,
        &["FEAT_ENCODER.POINT_ORDER", "0 orders"],
        SMALL,
    );
}

#[test]
fn a_deeply_nested_yaml_config_is_a_clean_error() {
    let dir = TempDir::new("deep-yaml");
    let mut text = String::new();
    for level in 0..200 {
        text.push_str(&" ".repeat(level));
        text.push_str("A:\n");
    }
    let config = dir.write("deep.yaml", text.as_bytes());
    let w = weights();
    run(&["info", "--config", s(&config), "--weights", s(&w)]).expect(
        1,
        &["deep.yaml", "nested more than 32 levels"],
        SMALL,
    );
}

#[test]
fn a_config_that_is_a_device_or_a_directory_is_refused() {
    let w = weights();
    run(&["info", "--config", "/dev/zero", "--weights", s(&w)]).expect(
        1,
        &["/dev/zero", "1048576 bytes"],
        SMALL,
    );
    let tmp = std::env::temp_dir();
    run(&["info", "--config", s(&tmp), "--weights", s(&w)]).expect(1, &["is a directory"], SMALL);
}

// ---------------------------------------------------------------------------------------
// Query files and clouds.

#[test]
fn a_seven_byte_npy_query_file_is_truncated_not_a_panic() {
    let q = hostile("read-npy-7-bytes.npy");
    match_tiny(
        &asset("image_a.jpg"),
        &asset("image_b.jpg"),
        &["--queries", s(&q)],
    )
    .expect(1, &["read-npy-7-bytes.npy", "truncated at byte 7"], SMALL);
}

#[test]
fn a_big_endian_npy_query_file_names_the_fix() {
    let q = hostile("read-queries-big-endian.npy");
    match_tiny(
        &asset("image_a.jpg"),
        &asset("image_b.jpg"),
        &["--queries", s(&q)],
    )
    .expect(
        1,
        &["read-queries-big-endian.npy", "big-endian", "<f4"],
        SMALL,
    );
}

#[test]
fn an_npy_query_header_that_is_not_a_dict_says_so() {
    let q = hostile("read-npy-not-a-dict.npy");
    match_tiny(
        &asset("image_a.jpg"),
        &asset("image_b.jpg"),
        &["--queries", s(&q)],
    )
    .expect(1, &["read-npy-not-a-dict.npy", "not a Python dict"], SMALL);
}

#[test]
fn a_semicolon_separated_query_file_names_the_line_and_the_separator() {
    let q = hostile("read-queries-semicolon.txt");
    match_tiny(
        &asset("image_a.jpg"),
        &asset("image_b.jpg"),
        &["--queries", s(&q)],
    )
    .expect(1, &["read-queries-semicolon.txt", "line 2", "`;`"], SMALL);
}

#[test]
fn dev_zero_as_a_query_file_fails_fast() {
    match_tiny(
        &asset("image_a.jpg"),
        &asset("image_b.jpg"),
        &["--queries", "/dev/zero"],
    )
    .expect(1, &["/dev/zero", "neither NPY nor text"], SMALL);
}

/// `register SRC TGT` with the tiny model, the target the sample cloud.
fn register_tiny(src: &Path) -> Run {
    let w = weights();
    let tgt = asset("modelnet_pair/tgt.ply");
    run(&[
        "register",
        s(src),
        s(&tgt),
        "--preset",
        "tiny",
        "--weights",
        s(&w),
        "--quiet",
    ])
}

#[test]
fn a_pcd_whose_size_times_count_overflows_is_refused_by_name() {
    let src = hostile("read-pcd-size-count-overflow.pcd");
    register_tiny(&src).expect(
        1,
        &[
            "read-pcd-size-count-overflow.pcd",
            "SIZE × COUNT",
            "overflows",
        ],
        SMALL,
    );
}

#[test]
fn a_ply_whose_skipped_elements_overflow_is_refused_by_name() {
    for name in [
        "read-ply-skip-overflow.ply",
        "read-ply-ascii-skip-overflow.ply",
    ] {
        register_tiny(&hostile(name)).expect(1, &[name, "overflow"], SMALL);
    }
}

#[test]
fn an_npy_cloud_whose_shape_overflows_is_refused_by_name() {
    let src = hostile("read-npy-shape-overflow.npy");
    register_tiny(&src).expect(1, &["read-npy-shape-overflow.npy", "overflows"], SMALL);
}

#[test]
fn a_directory_as_a_cloud_is_refused_as_a_directory() {
    let dir = TempDir::new("cloud-dir");
    let d = dir.path("scan.pcd");
    std::fs::create_dir_all(&d).unwrap();
    register_tiny(&d).expect(1, &["scan.pcd", "is a directory"], SMALL);
}
