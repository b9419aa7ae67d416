//! End-to-end tests of the `unicorrn` binary: every command run as a user runs it, its
//! output parsed and checked against the fixtures, the library, or a known ground truth.
//!
//! Inputs: the tiny fixture directory (`UNICORRN_FIXTURE_DIR`, default
//! `shared/fixtures/tiny` next to the repository) and the sample assets
//! (`UNICORRN_ASSETS_DIR`, default the repository's `tests/assets`). A missing input fails the test with
//! its path; nothing is skipped.

#![allow(
    clippy::unwrap_used,
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a test binary: a panic is a failed test, and files are what it checks"
)]

use std::collections::BTreeSet;
use std::io::{Read as _, Write as _};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use unicorrn_model::OrderSchedule;
use unicorrn_model::Par;
use unicorrn_model::WeightSource as _;
use unicorrn_model::{
    ForwardOptions, LoadOptions, Precision, Preset, RgbImage, SafetensorsFile, UniCorrn,
    decode_image, read_cloud_file, read_ply,
};
use unicorrn_pipeline::{
    CloudRole, InputName, MatchSet, Mode, Queries, Queries2d, Refinement, Request, Selection,
    Settings, Side, VOXEL_SIZE, grid_queries, match_coarse, prepare_cloud, prepare_image, register,
    run as run_request,
};

mod support;
use support::{TempDir, s};

/// The tiny model's parameter count (fixtures README).
const TINY_PARAMETERS: u64 = 509_642;

// ---------------------------------------------------------------------------------------
// Inputs, temporary directories, running the binary.

fn input_dir(env: &str, default: &str, must_hold: &[&str]) -> PathBuf {
    let dir = std::env::var_os(env).map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join(default),
        PathBuf::from,
    );
    for file in must_hold {
        assert!(
            dir.join(file).is_file(),
            "`{file}` not found in `{}` (set {env} to the directory)",
            dir.display()
        );
    }
    dir
}

fn fixture_dir() -> PathBuf {
    input_dir(
        "UNICORRN_FIXTURE_DIR",
        "../../../shared/fixtures/tiny",
        &[
            "weights.safetensors",
            "config.json",
            "checkpoint.pth",
            "checkpoint_module_prefix.pth",
            "img2img.safetensors",
        ],
    )
}

fn assets_dir() -> PathBuf {
    input_dir(
        "UNICORRN_ASSETS_DIR",
        "../../tests/assets",
        &[
            "image_a.jpg",
            "image_b.jpg",
            "modelnet_pair/src.ply",
            "modelnet_pair/tgt.ply",
            "modelnet_pair/queries.npy",
            "modelnet_pair/targets.npy",
            "modelnet_pair/meta.json",
        ],
    )
}

fn weights() -> PathBuf {
    fixture_dir().join("weights.safetensors")
}

/// Runs the binary with `args` (and extra environment variables).
fn unicorrn_env(args: &[&str], env: &[(&str, &Path)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_unicorrn"));
    cmd.args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("spawn the unicorrn binary")
}

fn unicorrn(args: &[&str]) -> Output {
    unicorrn_env(args, &[])
}

fn describe(args: &[&str], out: &Output) -> String {
    format!(
        "`unicorrn {}` exited with {:?}\nstderr:\n{}",
        args.join(" "),
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Runs and asserts success; returns stdout.
fn ok(args: &[&str]) -> String {
    let out = unicorrn(args);
    assert!(out.status.success(), "{}", describe(args, &out));
    String::from_utf8(out.stdout).expect("stdout is UTF-8")
}

fn ok_json(args: &[&str]) -> Value {
    let text = ok(args);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("stdout is not JSON ({e}):\n{text}"))
}

/// Asserts exit `code`, an `error:` message containing every `needle`, and no panic.
fn assert_fails(args: &[&str], out: &Output, code: i32, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{}", describe(args, out));
    assert!(!stderr.contains("panicked"), "{}", describe(args, out));
    if code == 1 {
        assert!(stderr.starts_with("error:"), "{}", describe(args, out));
    }
    for n in needles {
        assert!(
            stderr.contains(n),
            "stderr lacks `{n}`\n{}",
            describe(args, out)
        );
    }
}

fn fails(args: &[&str], code: i32, needles: &[&str]) {
    let out = unicorrn(args);
    assert_fails(args, &out, code, needles);
}

/// The flags of the tiny model with the fixture weights.
fn tiny(w: &Path) -> [&str; 4] {
    ["--preset", "tiny", "--weights", s(w)]
}

fn with<'a>(base: &[&'a str], more: &[&'a str]) -> Vec<&'a str> {
    base.iter().chain(more).copied().collect()
}

// ---------------------------------------------------------------------------------------
// Small readers and writers.

/// An NPY file's shape and values, by the workspace's one NPY reader.
fn read_npy(bytes: &[u8]) -> (Vec<usize>, Vec<f64>) {
    let array = unicorrn_model::parse_npy(bytes).unwrap_or_else(|e| panic!("not NPY: {e}"));
    (array.shape.clone(), array.values_f64())
}

fn f32_tensor(file: &SafetensorsFile, key: &str) -> (Vec<usize>, Vec<f32>) {
    let raw = file
        .raw(key)
        .unwrap_or_else(|| panic!("the fixture has no `{key}`"));
    assert_eq!(raw.dtype, "F32", "{key}");
    let data = raw
        .bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (raw.shape.to_vec(), data)
}

/// A deterministic generator (SplitMix64) for synthetic data.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

type M3 = [[f64; 3]; 3];

/// Rodrigues: the rotation by `angle_deg` about `axis`.
fn rotation(axis: [f64; 3], angle_deg: f64) -> M3 {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let [x, y, z] = axis.map(|v| v / n);
    let (s, c) = angle_deg.to_radians().sin_cos();
    let k = 1.0 - c;
    [
        [c + x * x * k, x * y * k - z * s, x * z * k + y * s],
        [y * x * k + z * s, c + y * y * k, y * z * k - x * s],
        [z * x * k - y * s, z * y * k + x * s, c + z * z * k],
    ]
}

fn apply(r: &M3, t: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    core::array::from_fn(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + t[i])
}

/// `R^T (p - t)`.
fn apply_inverse(r: &M3, t: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let d = [p[0] - t[0], p[1] - t[1], p[2] - t[2]];
    core::array::from_fn(|i| r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2])
}

/// The angle of `a^T b`, in degrees.
fn rotation_error_deg(a: &M3, b: &M3) -> f64 {
    let trace: f64 = (0..3)
        .map(|i| (0..3).map(|k| a[k][i] * b[k][i]).sum::<f64>())
        .sum();
    ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

fn json_m3(v: &Value) -> M3 {
    let rows = v.as_array().expect("rotation is an array of rows");
    assert_eq!(rows.len(), 3, "{v}");
    core::array::from_fn(|i| {
        let r = rows[i].as_array().unwrap();
        assert_eq!(r.len(), 3, "{v}");
        core::array::from_fn(|k| r[k].as_f64().unwrap())
    })
}

fn json_v3(v: &Value) -> [f64; 3] {
    let a = v.as_array().expect("an array of 3 numbers");
    assert_eq!(a.len(), 3, "{v}");
    core::array::from_fn(|k| a[k].as_f64().unwrap())
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn write_png(path: &Path, width: usize, height: usize, rgb: &[u8]) {
    image::save_buffer(
        path,
        rgb,
        u32::try_from(width).unwrap(),
        u32::try_from(height).unwrap(),
        image::ColorType::Rgb8,
    )
    .unwrap();
}

/// The fixture's raw uint8 images as PNG files `a.png`, `b.png` (400 × 295) in `dir`.
fn fixture_pngs(dir: &TempDir) -> (PathBuf, PathBuf) {
    let fx = SafetensorsFile::open(fixture_dir().join("img2img.safetensors")).unwrap();
    let mut paths = Vec::new();
    for (key, name) in [
        ("input.src_img_raw_u8", "a.png"),
        ("input.tgt_img_raw_u8", "b.png"),
    ] {
        let raw = fx.raw(key).unwrap_or_else(|| panic!("no `{key}`"));
        assert_eq!((raw.dtype, raw.shape), ("U8", &[295, 400, 3][..]), "{key}");
        let path = dir.path(name);
        write_png(&path, 400, 295, raw.bytes);
        paths.push(path);
    }
    (paths[0].clone(), paths[1].clone())
}

// ---------------------------------------------------------------------------------------
// The JSON result document.

fn as_coords(v: &Value, dim: usize, what: &str) -> Vec<f64> {
    let a = v
        .as_array()
        .unwrap_or_else(|| panic!("{what} is not an array: {v}"));
    assert_eq!(a.len(), dim, "{what}: {v}");
    a.iter()
        .map(|x| {
            let x = x
                .as_f64()
                .unwrap_or_else(|| panic!("{what} holds a non-number (NaN?): {v}"));
            assert!(x.is_finite(), "{what}: {v}");
            x
        })
        .collect()
}

/// One match of the JSON document.
struct Row {
    index: usize,
    query: Vec<f64>,
    matched: Vec<f64>,
    confidence: f64,
}

/// Checks the document's shape: `num_matches` = the array's length, coordinates finite
/// and of dimension `qdim` / `mdim`, indices below `num_queries` and increasing, finite
/// confidences.
fn check_doc(doc: &Value, qdim: usize, mdim: usize, num_queries: usize) -> Vec<Row> {
    let matches = doc["matches"].as_array().expect("`matches` is an array");
    assert_eq!(
        doc["num_matches"].as_u64(),
        Some(matches.len() as u64),
        "num_matches"
    );
    let rows: Vec<Row> = matches
        .iter()
        .map(|m| {
            let index = usize::try_from(m["index"].as_u64().expect("index")).unwrap();
            assert!(
                index < num_queries,
                "index {index} of {num_queries} queries"
            );
            let confidence = m["confidence"].as_f64().expect("confidence is a number");
            assert!(confidence.is_finite());
            Row {
                index,
                query: as_coords(&m["query"], qdim, "query"),
                matched: as_coords(&m["match"], mdim, "match"),
                confidence,
            }
        })
        .collect();
    let indices: BTreeSet<usize> = rows.iter().map(|r| r.index).collect();
    assert_eq!(indices.len(), rows.len(), "each query matched at most once");
    rows
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}

/// The document's rows equal the library's set (coordinates to 1e-9 relative, the f32
/// confidence exactly).
fn assert_same_as_library(rows: &[Row], set: &MatchSet) {
    assert_eq!(rows.len(), set.len(), "match count");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.index, set.index[i], "row {i}");
        let (q, m) = (set.queries.get(i).unwrap(), set.matches.get(i).unwrap());
        for (a, b) in r.query.iter().zip(q).chain(r.matched.iter().zip(m)) {
            assert!(close(*a, *b, 1e-9), "row {i}: {a} vs the library's {b}");
        }
        assert_eq!(r.confidence as f32, set.confidence[i], "row {i} confidence");
    }
}

/// The tiny model and the forward options `--threads 1 --seed 0` give.
fn library_model() -> (UniCorrn, (usize, usize), ForwardOptions) {
    library_model_in(Precision::F32)
}

/// [`library_model`] loaded with `--precision` (bf16 on the backend the binary picks too:
/// the fastest here, or `UNICORRN_BF16_BACKEND`).
fn library_model_in(precision: Precision) -> (UniCorrn, (usize, usize), ForwardOptions) {
    let config = Preset::Tiny.config().unwrap();
    let file = SafetensorsFile::open(weights()).unwrap();
    let load = LoadOptions::with_precision(precision);
    let (model, _) = UniCorrn::load_with(&config, &file, &load).unwrap();
    let options = ForwardOptions {
        par: Par::Seq,
        query_chunk: 1024,
        src_schedule: OrderSchedule::Seeded(0),
        tgt_schedule: OrderSchedule::Seeded(1),
        ..ForwardOptions::default()
    };
    (model, config.image_size().unwrap(), options)
}

fn decode(path: &Path) -> RgbImage {
    decode_image(&std::fs::read(path).unwrap()).unwrap()
}

fn cloud(path: &Path) -> Vec<[f32; 3]> {
    read_cloud_file(path)
        .unwrap()
        .iter()
        .map(|p| p.map(|v| v as f32))
        .collect()
}

// ---------------------------------------------------------------------------------------
// 1. convert

fn assert_same_safetensors(ours: &Path, reference: &Path) {
    let (a, b) = (
        SafetensorsFile::open(ours).unwrap(),
        SafetensorsFile::open(reference).unwrap(),
    );
    let (mut ka, mut kb) = (a.keys(), b.keys());
    ka.sort();
    kb.sort();
    assert_eq!(ka, kb, "keys of {}", ours.display());
    for key in &ka {
        let (ra, rb) = (a.raw(key).unwrap(), b.raw(key).unwrap());
        assert_eq!(ra.dtype, rb.dtype, "{key}");
        assert_eq!(ra.shape, rb.shape, "{key}");
        assert!(ra.bytes == rb.bytes, "{key}: the bytes differ");
    }
}

#[test]
fn convert_writes_exactly_the_fixture_weights() {
    let fx = fixture_dir();
    let tmp = TempDir::new("convert");
    for name in ["checkpoint.pth", "checkpoint_module_prefix.pth"] {
        let out = tmp.path(&format!("{name}.safetensors"));
        ok(&["--quiet", "convert", s(&fx.join(name)), s(&out)]);
        assert_same_safetensors(&out, &fx.join("weights.safetensors"));
    }
}

/// `convert --dtype bf16` stores exactly the weights a bf16 model packs in bf16 (norms,
/// biases and position encodings stay f32), at about half the size; a bf16 run of it
/// matches a bf16 run of the f32 file byte for byte, and an f32 run of it says that it
/// computes with rounded weights.
#[test]
fn convert_to_bf16_halves_the_file_and_gives_the_same_bf16_model() {
    let fx = fixture_dir();
    let config = fx.join("config.json");
    let tmp = TempDir::new("convert-bf16");
    let (exact, half) = (tmp.path("f32.safetensors"), tmp.path("bf16.safetensors"));
    let pth = fx.join("checkpoint.pth");
    ok(&["--quiet", "convert", s(&pth), s(&exact)]);
    ok(&[
        "--quiet",
        "convert",
        "--dtype",
        "bf16",
        "--config",
        s(&config),
        s(&pth),
        s(&half),
    ]);
    let size = |p: &Path| std::fs::metadata(p).unwrap().len() as f64;
    assert!(
        size(&half) < 0.6 * size(&exact),
        "{} vs {}",
        size(&half),
        size(&exact)
    );
    let file = SafetensorsFile::open(&half).unwrap();
    let mut bf16 = 0;
    for key in file.keys() {
        let dtype = file.raw(&key).unwrap().dtype;
        if dtype == "BF16" {
            bf16 += 1;
            assert!(key.ends_with(".weight"), "{key} in bf16");
        }
        if key.ends_with(".bias") || key.contains("norm") || key.contains("abspe") {
            assert_eq!(dtype, "F32", "{key} must stay f32");
        }
    }
    assert!(bf16 > 0, "no tensor was written in bf16");
    let (a, b) = fixture_pngs(&tmp);
    let run = |weights: &Path, precision: &str| {
        let args = [
            "--threads",
            "1",
            "match",
            s(&a),
            s(&b),
            "--config",
            s(&config),
            "--weights",
            s(weights),
            "--precision",
            precision,
            "--format",
            "csv",
        ];
        let out = unicorrn(&args);
        assert!(out.status.success(), "{}", describe(&args, &out));
        (
            out.stdout,
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let ((from_exact, _), (from_half, _)) = (run(&exact, "bf16"), run(&half, "bf16"));
    assert!(
        from_exact == from_half,
        "the bf16 file changed the bf16 model's matches"
    );
    let (_, note) = run(&half, "f32");
    assert!(
        note.contains("stored in bf16"),
        "no note on an f32 run of a bf16 file:\n{note}"
    );
    let (_, quiet) = run(&exact, "f32");
    assert!(!quiet.contains("stored in bf16"), "{quiet}");
}

#[test]
fn convert_refuses_truncated_and_corrupt_checkpoints() {
    let bytes = std::fs::read(fixture_dir().join("checkpoint.pth")).unwrap();
    let tmp = TempDir::new("convert-bad");
    // The first local entry is the pickle: flip its first byte (the PROTO opcode).
    assert_eq!(&bytes[..4], b"PK\x03\x04");
    let name_len = usize::from(u16::from_le_bytes([bytes[26], bytes[27]]));
    let extra_len = usize::from(u16::from_le_bytes([bytes[28], bytes[29]]));
    assert!(
        std::str::from_utf8(&bytes[30..30 + name_len])
            .unwrap()
            .ends_with("data.pkl")
    );
    let mut bad_pickle = bytes.clone();
    bad_pickle[30 + name_len + extra_len] ^= 0x01;
    // The central directory's first record signature.
    let central = bytes
        .windows(4)
        .rposition(|w| w == b"PK\x01\x02")
        .expect("a central directory");
    let mut bad_directory = bytes.clone();
    bad_directory[central + 1] ^= 0x10;
    let cases: [(&str, Vec<u8>, &[&str]); 3] = [
        (
            "truncated.pth",
            bytes[..bytes.len() / 2].to_vec(),
            &["truncated.pth"],
        ),
        (
            "flipped_pickle.pth",
            bad_pickle,
            &["flipped_pickle.pth", "pickle"],
        ),
        (
            "flipped_directory.pth",
            bad_directory,
            &["flipped_directory.pth"],
        ),
    ];
    for (name, data, needles) in cases {
        let input = tmp.path(name);
        std::fs::write(&input, data).unwrap();
        let output = tmp.path(&format!("{name}.safetensors"));
        let args = ["--quiet", "convert", s(&input), s(&output)];
        fails(&args, 1, needles);
        assert_no_checkpoint_left(&output, &format!("{name}: "));
    }
}

/// A refused `convert` left no valid checkpoint at `output` (`what` begins the message).
fn assert_no_checkpoint_left(output: &Path, what: &str) {
    assert!(
        !output.exists() || SafetensorsFile::open(output).is_err(),
        "{what}a valid {} was left behind",
        output.display()
    );
}

/// A flipped bit inside a tensor's storage keeps the zip and the pickle intact; only the
/// entry's CRC-32 (which `torch.save` writes) shows it. The converter must refuse the file
/// rather than write a checkpoint with one wrong weight.
#[test]
fn convert_refuses_a_bit_flip_inside_a_tensor_storage() {
    let mut bytes = std::fs::read(fixture_dir().join("checkpoint.pth")).unwrap();
    let tmp = TempDir::new("convert-crc");
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x10;
    let input = tmp.path("flipped_storage.pth");
    std::fs::write(&input, bytes).unwrap();
    let output = tmp.path("flipped_storage.safetensors");
    let args = ["--quiet", "convert", s(&input), s(&output)];
    let out = unicorrn(&args);
    if out.status.success() {
        // Say which tensor came out wrong, to make the failure concrete.
        let (ours, reference) = (
            SafetensorsFile::open(&output).unwrap(),
            SafetensorsFile::open(weights()).unwrap(),
        );
        let changed: Vec<String> = reference
            .keys()
            .into_iter()
            .filter(|k| ours.raw(k).map(|r| r.bytes) != reference.raw(k).map(|r| r.bytes))
            .collect();
        panic!(
            "a checkpoint with a flipped bit at byte {mid} converted without error; changed \
             tensors: {changed:?}"
        );
    }
    assert_fails(&args, &out, 1, &["flipped_storage.pth"]);
    assert_no_checkpoint_left(&output, "");
}

// ---------------------------------------------------------------------------------------
// 2. parity

#[test]
fn parity_passes_on_the_fixture_directory() {
    let out = ok(&["--quiet", "--threads", "1", "parity", s(&fixture_dir())]);
    let last = out.lines().last().expect("a table");
    assert!(last.ends_with("0 outside 1e-4"), "{last}");
    assert!(out.lines().count() > 100, "{out}");
    assert!(!out.contains(" NO"), "{out}");
}

/// A copy of the fixture directory whose weights have 4 floats of `key` moved by +1.
fn perturbed_fixture(tmp: &TempDir, key: &str) {
    let fx = fixture_dir();
    for entry in std::fs::read_dir(&fx).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_str().unwrap().to_owned();
        if name.ends_with(".json") || name.ends_with(".safetensors") {
            std::fs::copy(&path, tmp.path(&name)).unwrap();
        }
    }
    let mut bytes = std::fs::read(fx.join("weights.safetensors")).unwrap();
    let header_len = usize::try_from(u64::from_le_bytes(bytes[..8].try_into().unwrap())).unwrap();
    let header: Value = serde_json::from_slice(&bytes[8..8 + header_len]).unwrap();
    let entry = &header[key];
    assert_eq!(entry["dtype"], "F32", "{key}");
    let range = entry["data_offsets"].as_array().unwrap();
    let (begin, end) = (
        usize::try_from(range[0].as_u64().unwrap()).unwrap(),
        usize::try_from(range[1].as_u64().unwrap()).unwrap(),
    );
    let mid = 8 + header_len + begin + (end - begin) / 8 * 4;
    for i in 0..4 {
        let at = mid + 4 * i;
        let v = f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) + 1.0;
        bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
    }
    std::fs::write(tmp.path("weights.safetensors"), bytes).unwrap();
}

#[test]
fn parity_fails_and_names_the_tensors_when_a_weight_is_perturbed() {
    let tmp = TempDir::new("parity");
    perturbed_fixture(&tmp, "img_encoder.enc_blocks.0.mlp.fc1.weight");
    let args = ["--quiet", "--threads", "1", "parity", s(&tmp.0)];
    let out = unicorrn(&args);
    assert_fails(
        &args,
        &out,
        1,
        &["parity failed for", "img2img/img_src.enc.block0"],
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let failing: Vec<&str> = stdout.lines().filter(|l| l.ends_with(" NO")).collect();
    assert!(
        failing
            .iter()
            .any(|l| l.starts_with("img2img/img_src.enc.block0 ")),
        "{stdout}"
    );
    // The image encoder's first block fails; the point-cloud-only direction does not.
    assert!(
        stdout
            .lines()
            .filter(|l| l.starts_with("pcd2pcd/"))
            .all(|l| l.ends_with(" yes")),
        "{stdout}"
    );
    let last = stdout.lines().last().unwrap();
    assert!(
        last.contains(&format!("{} outside", failing.len())) && !failing.is_empty(),
        "{last}"
    );
}

// ---------------------------------------------------------------------------------------
// 3. match, locate, register

fn photos() -> (PathBuf, PathBuf) {
    let a = assets_dir();
    (a.join("image_a.jpg"), a.join("image_b.jpg"))
}

fn modelnet(name: &str) -> PathBuf {
    assets_dir().join("modelnet_pair").join(name)
}

#[test]
fn match_modes_write_well_formed_results() {
    let (a, b) = photos();
    let w = weights();
    let (wa, ha) = (640, 472);
    let base = with(
        &["--quiet", "--threads", "1", "match", s(&a), s(&b)],
        &tiny(&w),
    );
    let coarse = ok_json(&with(&base, &["--mode", "coarse", "--grid", "128"]));
    assert_eq!(coarse["source"]["width"], wa);
    assert_eq!(coarse["source"]["height"], ha);
    let n = (wa / 128) * (ha / 128);
    let rows = check_doc(&coarse, 2, 2, n);
    assert_eq!(rows.len(), n, "coarse keeps every query");
    // With the tiny (random) weights the coarse matches of the photos fall outside B, so
    // coarse-to-fine may find no crop pair: then it must say so, not panic.
    let fine_args = with(&base, &["--mode", "coarse-to-fine", "--grid", "128"]);
    let out = unicorrn(&fine_args);
    if out.status.success() {
        check_doc(&serde_json::from_slice(&out.stdout).unwrap(), 2, 2, n);
    } else {
        assert_fails(&fine_args, &out, 1, &["coarse-to-fine"]);
    }
    // The fixture images (400 × 295), whose coarse matches land inside B, refine.
    let tmp = TempDir::new("modes");
    let (pa, pb) = fixture_pngs(&tmp);
    let fine = ok_json(&with(
        &["--quiet", "--threads", "1", "match", s(&pa), s(&pb)],
        &with(&tiny(&w), &["--mode", "coarse-to-fine", "--grid", "16"]),
    ));
    let rows = check_doc(&fine, 2, 2, (400 / 16) * (295 / 16));
    assert!(!rows.is_empty(), "coarse-to-fine kept no match");
    let cycle = ok_json(&with(&base, &["--mode", "cycle"]));
    // The official grid at the network size, step 8.
    check_doc(&cycle, 2, 2, (128 / 8) * (96 / 8));
}

/// The official coarse-to-fine variants from the command line: `--mode
/// conf-coarse-to-fine` with its knobs, `--subpixel-scale` and `--keypoints` give what the
/// library's request gives for the same settings; `request` refuses them (the served
/// protocol carries the official defaults only).
#[test]
fn the_official_refinement_variants_match_the_library() {
    let w = weights();
    let tmp = TempDir::new("variants");
    let (pa, pb) = fixture_pngs(&tmp);
    let (model, _, options) = library_model();
    let (ia, ib) = (decode(&pa), decode(&pb));
    fn side(i: &RgbImage) -> Side<'_> {
        Side::Image {
            width: i.width,
            height: i.height,
            rgb: &i.data,
        }
    }
    let settings = Settings {
        threads: 1,
        query_chunk: options.query_chunk,
        ..Settings::default()
    };
    let library = |queries: Queries, mode: Mode| {
        run_request(
            &model,
            &Request {
                source: side(&ia),
                target: side(&ib),
                queries,
                mode,
                settings,
            },
        )
        .unwrap()
        .matches
    };
    let base = with(
        &["--quiet", "--threads", "1", "match", s(&pa), s(&pb)],
        &tiny(&w),
    );
    let grid = Queries::PixelGrid { step: 8 };

    let conf = Selection::Confidence {
        threshold: 3.0,
        top_k: 60,
    };
    let doc = ok_json(&with(
        &base,
        &[
            "--mode",
            "conf-coarse-to-fine",
            "--grid",
            "8",
            "--conf-threshold",
            "3",
            "--conf-top-k",
            "60",
        ],
    ));
    let set = library(
        grid.clone(),
        Mode::CoarseToFine(Refinement {
            selection: conf,
            ..Refinement::default()
        }),
    );
    assert!(!set.is_empty());
    assert_same_as_library(&check_doc(&doc, 2, 2, (400 / 8) * (295 / 8)), &set);

    let doc = ok_json(&with(
        &base,
        &[
            "--mode",
            "coarse-to-fine",
            "--grid",
            "4",
            "--subpixel-scale",
            "2",
        ],
    ));
    let set = library(
        Queries::PixelGrid { step: 4 },
        Mode::CoarseToFine(Refinement {
            subpixel_scale: 2,
            ..Refinement::default()
        }),
    );
    assert_same_as_library(&check_doc(&doc, 2, 2, (400 / 4) * (295 / 4)), &set);

    let doc = ok_json(&with(
        &base,
        &["--keypoints", "50", "--keypoint-cell", "8", "--seed", "3"],
    ));
    let set = library(
        Queries::Keypoints {
            cell: 8,
            count: 50,
            seed: 3,
        },
        Mode::Coarse,
    );
    assert_same_as_library(&check_doc(&doc, 2, 2, 50), &set);

    fails(
        &with(
            &base,
            &["--subpixel-scale", "5", "--mode", "coarse-to-fine"],
        ),
        1,
        &["sub-pixel scale of 5"],
    );
    fails(
        &with(&base, &["--keypoints", "10", "--grid", "8"]),
        2,
        &["--keypoints"],
    );
}

#[test]
fn locate_and_register_write_well_formed_results() {
    let (a, _) = photos();
    let w = weights();
    let (src, tgt) = (modelnet("src.ply"), modelnet("tgt.ply"));
    let run = ["--quiet", "--threads", "1"];
    let fwd = ok_json(&with(
        &run,
        &with(&["locate", s(&a), s(&src), "--grid", "128"], &tiny(&w)),
    ));
    assert_eq!(fwd["direction"], "img2pcd");
    let n = (640 / 128) * (472 / 128);
    assert_eq!(check_doc(&fwd, 2, 3, n).len(), n);
    let rev = ok_json(&with(
        &run,
        &with(
            &[
                "locate",
                "--reverse",
                s(&a),
                s(&src),
                "--max-queries",
                "300",
            ],
            &tiny(&w),
        ),
    ));
    assert_eq!(rev["direction"], "pcd2img");
    assert_eq!(check_doc(&rev, 3, 2, 300).len(), 300);
    let reg = ok_json(&with(
        &run,
        &with(
            &["register", s(&src), s(&tgt), "--max-queries", "300"],
            &tiny(&w),
        ),
    ));
    assert_eq!(reg["direction"], "pcd2pcd");
    check_doc(&reg, 3, 3, 300);
    assert!(reg["pose"].is_object(), "{}", reg["pose"]);
}

/// `--ransac official`: `register` runs Open3D's correspondence RANSAC (all 50 000
/// hypotheses, no refit) and `locate` OpenCV's `solvePnPRansac` (with `--reverse`, on the
/// predicted pixels clamped to the image), each giving what the library's function gives on
/// the document's own matches with the run's seed.
#[test]
fn the_official_ransacs_pose_the_matches_as_the_library_does() {
    use unicorrn_geometry::{
        Intrinsics, Open3dRansacOptions, OpencvPnpOptions, pnp_ransac_opencv, rigid_ransac_open3d,
    };
    let (a, _) = photos();
    let w = weights();
    let (src, tgt) = (modelnet("src.ply"), modelnet("tgt.ply"));
    let run = ["--quiet", "--threads", "1"];
    let reg = ok_json(&with(
        &run,
        &with(
            &[
                "register",
                s(&src),
                s(&tgt),
                "--max-queries",
                "200",
                "--no-cycle",
            ],
            &with(&tiny(&w), &["--ransac", "official", "--seed", "5"]),
        ),
    ));
    let rows = check_doc(&reg, 3, 3, 200);
    let pose = &reg["pose"];
    assert!(
        pose["ransac"].as_str().unwrap().starts_with("official"),
        "{pose}"
    );
    assert_eq!(pose["iterations"], 50_000, "no early stop");
    let src_pts: Vec<[f64; 3]> = rows
        .iter()
        .map(|r| [r.query[0], r.query[1], r.query[2]])
        .collect();
    let tgt_pts: Vec<[f64; 3]> = rows
        .iter()
        .map(|r| [r.matched[0], r.matched[1], r.matched[2]])
        .collect();
    let options = Open3dRansacOptions::new(0.05)
        .with_ransac_n(3)
        .with_max_iteration(50_000)
        .with_confidence(1.0)
        .with_seed(5);
    // The document's coordinates went through JSON text: equal to a few ulps.
    let same_rotation = |got: &Value, want: [[f64; 3]; 3]| {
        let got = json_m3(got);
        for (g, w) in got.iter().flatten().zip(want.iter().flatten()) {
            assert!(close(*g, *w, 1e-9), "rotation {got:?} vs {want:?}");
        }
    };
    let want = rigid_ransac_open3d(&src_pts, &tgt_pts, &options).unwrap();
    same_rotation(&pose["rotation"], want.transform.rotation_rows());
    assert!(close(
        pose["fitness"].as_f64().unwrap(),
        want.score.fitness,
        1e-12
    ));
    assert_eq!(pose["num_inliers"], want.inliers.len());

    let k = Intrinsics::new(500.0, 500.0, 320.0, 236.0).unwrap();
    let rev = ok_json(&with(
        &run,
        &with(
            &[
                "locate",
                "--reverse",
                s(&a),
                s(&src),
                "--max-queries",
                "200",
            ],
            &with(
                &tiny(&w),
                &[
                    "--intrinsics",
                    "500,500,320,236",
                    "--ransac",
                    "official",
                    "--seed",
                    "5",
                ],
            ),
        ),
    ));
    let rows = check_doc(&rev, 3, 2, 200);
    let pose = &rev["pose"];
    let world: Vec<[f64; 3]> = rows
        .iter()
        .map(|r| [r.query[0], r.query[1], r.query[2]])
        .collect();
    let pixels: Vec<[f64; 2]> = rows
        .iter()
        .map(|r| {
            [
                r.matched[0].clamp(0.0, 639.0),
                r.matched[1].clamp(0.0, 471.0),
            ]
        })
        .collect();
    let options = OpencvPnpOptions::OFFICIAL
        .with_reprojection_error(8.0)
        .with_seed(5);
    match pnp_ransac_opencv(&pixels, &world, &k, &options) {
        Ok(want) => {
            assert!(
                pose["ransac"].as_str().unwrap().starts_with("official"),
                "{pose}"
            );
            same_rotation(&pose["rotation"], want.pose.rotation_rows());
            assert_eq!(pose["iterations"], want.iterations);
        }
        // The tiny model's random matches may admit no pose: then the document says why.
        Err(e) => assert_eq!(pose["error"], e.to_string(), "{pose}"),
    }
}

/// `doc`, a coarse `match` of the images `a` and `b` on the 64-pixel grid, holds what
/// `match_coarse` of the library's `model` gives.
fn assert_grid_match_as_library(
    doc: &Value,
    [a, b]: [&Path; 2],
    model: &UniCorrn,
    net: (usize, usize),
    options: &ForwardOptions,
) {
    let (ia, ib) = (decode(a), decode(b));
    let pa = prepare_image(ia.width, ia.height, &ia.data, net).unwrap();
    let pb = prepare_image(ib.width, ib.height, &ib.data, net).unwrap();
    let queries = Queries2d::Integer(grid_queries(ia.width, ia.height, 64).unwrap());
    let set = match_coarse(model, &pa, &pb, &queries, options).unwrap();
    let rows = check_doc(doc, 2, 2, queries.len());
    assert_same_as_library(&rows, &set);
}

#[test]
fn match_coarse_equals_the_library_call() {
    let (a, b) = photos();
    let w = weights();
    let doc = ok_json(&with(
        &["--quiet", "--threads", "1", "match", s(&a), s(&b)],
        &with(&tiny(&w), &["--mode", "coarse", "--grid", "64"]),
    ));
    let (model, net, options) = library_model();
    assert_grid_match_as_library(&doc, [&a, &b], &model, net, &options);
}

#[test]
fn precision_bf16_runs_every_model_command_as_the_library_does() {
    let (a, b) = photos();
    let w = weights();
    let (model, net, options) = library_model_in(Precision::Bf16);
    assert_eq!(model.precision(), Precision::Bf16);
    let doc = ok_json(&with(
        &["--quiet", "--threads", "1", "match", s(&a), s(&b)],
        &with(&tiny(&w), &["--grid", "64", "--precision", "bf16"]),
    ));
    assert_eq!(doc["model"]["precision"], "bf16", "{}", doc["model"]);
    let backend = model.bf16_backend().unwrap().name();
    assert_eq!(doc["model"]["bf16_backend"], backend);
    assert_grid_match_as_library(&doc, [&a, &b], &model, net, &options);
    // The f32 default is untouched, and differs from bf16.
    let f32_doc = ok_json(&with(
        &["--quiet", "--threads", "1", "match", s(&a), s(&b)],
        &with(&tiny(&w), &["--grid", "64"]),
    ));
    assert_eq!(f32_doc["model"]["precision"], "f32");
    assert!(f32_doc["model"]["bf16_backend"].is_null());
    assert_ne!(
        f32_doc["matches"], doc["matches"],
        "bf16 must change the arithmetic"
    );

    let (src, tgt) = (modelnet("src.ply"), modelnet("tgt.ply"));
    let loc = ok_json(&with(
        &["--quiet", "locate", s(&a), s(&tgt)],
        &with(&tiny(&w), &["--grid", "128", "--precision", "bf16"]),
    ));
    assert_eq!(loc["model"]["precision"], "bf16");
    let reg = ok_json(&with(
        &["--quiet", "register", s(&src), s(&tgt)],
        &with(&tiny(&w), &["--max-queries", "50", "--precision", "bf16"]),
    ));
    assert_eq!(reg["model"]["precision"], "bf16");
    let info = ok_json(&with(
        &["--quiet", "info"],
        &with(&tiny(&w), &["--precision", "bf16"]),
    ));
    assert_eq!(info["precision"], "bf16");

    fails(
        &with(
            &["match", s(&a), s(&b)],
            &with(&tiny(&w), &["--precision", "f16"]),
        ),
        2,
        &["f16"],
    );
    fails(&["bench", "--compare-f32"], 2, &["--precision bf16"]);
    // A backend the override names but this CPU lacks (or an unknown one) is an error
    // naming it, not a silent fallback.
    let args = with(
        &["--quiet", "match", s(&a), s(&b)],
        &with(&tiny(&w), &["--precision", "bf16"]),
    );
    let out = unicorrn_env(&args, &[("UNICORRN_BF16_BACKEND", Path::new("tpu"))]);
    assert_fails(&args, &out, 1, &["tpu"]);
}

/// 20 source points, evenly spaced in file order, as a CSV of their exact f32 values.
fn twenty_src_points(tmp: &TempDir) -> (PathBuf, Vec<[f32; 3]>) {
    let points = cloud(&modelnet("src.ply"));
    let picked: Vec<[f32; 3]> = (0..20).map(|i| points[i * points.len() / 20]).collect();
    let mut text = String::from("x,y,z\n");
    for p in &picked {
        let [x, y, z] = p.map(f64::from);
        text.push_str(&format!("{x:?},{y:?},{z:?}\n"));
    }
    let path = tmp.path("queries.csv");
    std::fs::write(&path, text).unwrap();
    (path, picked)
}

/// A georeferenced scan in an f64 NPY (500 km out, where f32 spacing is 3 cm): `register`
/// prepares it in f64 (the library's `Side::CloudF64`), and the queries it reports are the
/// file's own coordinates, not their f32 roundings.
#[test]
fn register_keeps_f64_clouds_in_f64() {
    let tmp = TempDir::new("register-f64");
    let shift = [500_000.123_456_f64, 4_000_000.5, 0.25];
    let far = |name: &str| -> Vec<[f64; 3]> {
        read_cloud_file(&modelnet(name))
            .unwrap()
            .iter()
            .map(|p| [p[0] + shift[0], p[1] + shift[1], p[2] + shift[2]])
            .collect()
    };
    let (src, tgt) = (far("src.ply"), far("tgt.ply"));
    let write = |name: &str, p: &[[f64; 3]]| {
        let flat: Vec<f64> = p.iter().flatten().copied().collect();
        let path = tmp.path(name);
        std::fs::write(
            &path,
            unicorrn_model::write_npy_f64(p.len(), 3, &flat).unwrap(),
        )
        .unwrap();
        path
    };
    let (src_path, tgt_path) = (write("src.npy", &src), write("tgt.npy", &tgt));
    let w = weights();
    let args = with(
        &[
            "--quiet",
            "--threads",
            "1",
            "register",
            s(&src_path),
            s(&tgt_path),
        ],
        &with(&tiny(&w), &["--no-cycle", "--max-queries", "25"]),
    );
    let rows = check_doc(&ok_json(&args), 3, 3, 25);
    assert_eq!(rows.len(), 25);
    let picked = unicorrn_pipeline::evenly_spaced(&src, 25).unwrap();
    // To a few f64 ulps (serde_json's parse may miss the last bit); f32 would be 3 cm off.
    for (r, p) in rows.iter().zip(&picked) {
        for (a, b) in r.query.iter().zip(p) {
            assert!((a - b).abs() < 1e-8, "{a} vs the file's {b}");
        }
    }
    let (model, _, options) = library_model();
    let response = run_request(
        &model,
        &Request {
            source: Side::CloudF64(&src),
            target: Side::CloudF64(&tgt),
            queries: Queries::SourcePoints { max: 25 },
            mode: Mode::Coarse,
            settings: Settings {
                threads: 1,
                query_chunk: options.query_chunk,
                ..Settings::default()
            },
        },
    )
    .unwrap();
    assert_same_as_library(&rows, &response.matches);
}

#[test]
fn register_equals_the_library_call() {
    let tmp = TempDir::new("register");
    let (queries_file, queries) = twenty_src_points(&tmp);
    let (src_path, tgt_path) = (modelnet("src.ply"), modelnet("tgt.ply"));
    let w = weights();
    let (model, _, options) = library_model();
    let src = prepare_cloud(
        InputName::SourceCloud,
        &cloud(&src_path),
        CloudRole::Registration,
        VOXEL_SIZE,
    )
    .unwrap();
    let tgt = prepare_cloud(
        InputName::TargetCloud,
        &cloud(&tgt_path),
        CloudRole::Registration,
        VOXEL_SIZE,
    )
    .unwrap();
    for (flags, cycle) in [(&["--no-cycle"][..], None), (&[][..], Some(0.02))] {
        let args = with(
            &[
                "--quiet",
                "--threads",
                "1",
                "register",
                s(&src_path),
                s(&tgt_path),
            ],
            &with(&with(&tiny(&w), &["--queries", s(&queries_file)]), flags),
        );
        let doc = ok_json(&args);
        let wide: Vec<[f64; 3]> = queries.iter().map(|p| p.map(f64::from)).collect();
        let set = register(&model, &src, &tgt, &wide, cycle, &options).unwrap();
        let rows = check_doc(&doc, 3, 3, 20);
        if cycle.is_none() {
            assert_eq!(rows.len(), 20);
        }
        assert_same_as_library(&rows, &set);
    }
}

/// The rows of a CSV match table (its header checked), as f64 rows.
fn table_rows_csv(text: &str, header: &str) -> Vec<Vec<f64>> {
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(header));
    lines
        .map(|l| l.split(',').map(|c| c.parse::<f64>().unwrap()).collect())
        .collect()
}

fn doc_table(rows: &[Row]) -> Vec<Vec<f64>> {
    rows.iter()
        .map(|r| {
            let mut v = vec![r.index as f64];
            v.extend(&r.query);
            v.extend(&r.matched);
            v.push(r.confidence);
            v
        })
        .collect()
}

fn assert_tables_equal(a: &[Vec<f64>], b: &[Vec<f64>], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: row count");
    for (i, (ra, rb)) in a.iter().zip(b).enumerate() {
        assert_eq!(ra.len(), rb.len(), "{what}: row {i}");
        let last = ra.len() - 1;
        for (k, (x, y)) in ra.iter().zip(rb).enumerate() {
            // The confidence is an f32: compare it as one.
            let same = if k == last {
                *x as f32 == *y as f32
            } else {
                close(*x, *y, 1e-12)
            };
            assert!(same, "{what}: row {i} column {k}: {x} vs {y}");
        }
    }
}

#[test]
fn csv_and_npy_hold_the_json_numbers() {
    let tmp = TempDir::new("formats");
    let (a, b) = photos();
    let w = weights();
    let (queries_file, _) = twenty_src_points(&tmp);
    let (src, tgt) = (modelnet("src.ply"), modelnet("tgt.ply"));
    type Case<'a> = (Vec<&'a str>, &'a str, usize);
    let cases: [Case<'_>; 2] = [
        (
            with(&["match", s(&a), s(&b), "--grid", "200"], &tiny(&w)),
            "index,query_x,query_y,match_x,match_y,confidence",
            (640 / 200) * (472 / 200),
        ),
        (
            with(
                &[
                    "register",
                    s(&src),
                    s(&tgt),
                    "--no-cycle",
                    "--queries",
                    s(&queries_file),
                ],
                &tiny(&w),
            ),
            "index,query_x,query_y,query_z,match_x,match_y,match_z,confidence",
            20,
        ),
    ];
    for (i, (args, header, n)) in cases.iter().enumerate() {
        let base = with(&["--quiet", "--threads", "1"], args);
        let dims = if i == 0 { (2, 2) } else { (3, 3) };
        let doc = ok_json(&base);
        let json = doc_table(&check_doc(&doc, dims.0, dims.1, *n));
        let csv = table_rows_csv(&ok(&with(&base, &["--format", "csv"])), header);
        assert_tables_equal(&csv, &json, "csv");
        let npy_path = tmp.path(&format!("{i}.npy"));
        let out = ok(&with(&base, &["--format", "npy", "-o", s(&npy_path)]));
        assert!(out.is_empty(), "npy went to the file, not stdout: {out}");
        let (shape, values) = read_npy(&std::fs::read(&npy_path).unwrap());
        let cols = header.split(',').count();
        assert_eq!(shape, vec![json.len(), cols]);
        let npy: Vec<Vec<f64>> = values.chunks_exact(cols).map(<[f64]>::to_vec).collect();
        assert_tables_equal(&npy, &json, "npy");
    }
}

#[test]
fn viz_writes_a_png_and_a_ply() {
    let tmp = TempDir::new("viz");
    // Images of different sizes: the 400 × 295 fixture image left of the 640 × 427 photo.
    let (pa, _) = fixture_pngs(&tmp);
    let (_, pb) = photos();
    let w = weights();
    let png = tmp.path("viz.png");
    let run = ["--quiet", "--threads", "1"];
    ok(&with(
        &run,
        &with(
            &["match", s(&pa), s(&pb), "--grid", "50", "--viz", s(&png)],
            &tiny(&w),
        ),
    ));
    let picture = decode(&png);
    assert_eq!((picture.width, picture.height), (400 + 640, 427));
    let ply = tmp.path("viz.ply");
    let (src, tgt) = (modelnet("src.ply"), modelnet("tgt.ply"));
    let doc = ok_json(&with(
        &run,
        &with(
            &[
                "register",
                s(&src),
                s(&tgt),
                "--no-cycle",
                "--max-queries",
                "50",
            ],
            &with(&tiny(&w), &["--viz", s(&ply)]),
        ),
    ));
    let m = check_doc(&doc, 3, 3, 50).len();
    let vertices = read_ply(&std::fs::read(&ply).unwrap())
        .unwrap_or_else(|e| panic!("read_ply of the --viz output: {e}"));
    let (ns, nt) = (cloud(&src).len(), cloud(&tgt).len());
    assert_eq!(vertices.len(), ns + nt + 2 * m);
}

// ---------------------------------------------------------------------------------------
// 4. The acceptance test: the fixture's coarse matches, end to end from PNG files.

#[test]
fn coarse_match_reproduces_the_fixture_corr_px() {
    let tmp = TempDir::new("acceptance");
    let (pa, pb) = fixture_pngs(&tmp);
    let fx = SafetensorsFile::open(fixture_dir().join("img2img.safetensors")).unwrap();
    let (qshape, q) = f32_tensor(&fx, "input.query_pos");
    let (cshape, corr_px) = f32_tensor(&fx, "derived.corr_px");
    let (_, confidence) = f32_tensor(&fx, "derived.confidence");
    let nq = qshape[1];
    assert_eq!(
        (qshape.as_slice(), cshape.as_slice()),
        (&[1, nq, 2][..], &[1, nq, 2][..])
    );
    assert_eq!(confidence.len(), nq);
    // Network pixels (128 × 96) to pixels of the 400 × 295 images, written as decimals.
    let scale = [400.0 / 128.0, 295.0 / 96.0];
    let mut text = String::new();
    for p in q.chunks_exact(2) {
        let (x, y) = (f64::from(p[0]) * scale[0], f64::from(p[1]) * scale[1]);
        text.push_str(&format!("{x:?},{y:?}\n"));
    }
    let queries = tmp.path("queries.csv");
    std::fs::write(&queries, text).unwrap();
    let w = weights();
    let doc = ok_json(&with(
        &["--quiet", "--threads", "1", "match", s(&pa), s(&pb)],
        &with(&tiny(&w), &["--queries", s(&queries), "--mode", "coarse"]),
    ));
    let rows = check_doc(&doc, 2, 2, nq);
    assert_eq!(rows.len(), nq, "coarse keeps every query");
    let corr_scale = corr_px
        .iter()
        .fold(1.0f64, |m, v| m.max(f64::from(v.abs())));
    let conf_scale = confidence
        .iter()
        .fold(1.0f64, |m, v| m.max(f64::from(v.abs())));
    let (mut max_err, mut max_conf_err) = (0.0f64, 0.0f64);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.index, i);
        for k in 0..2 {
            let ours = r.matched[k] / scale[k];
            max_err = max_err.max((ours - f64::from(corr_px[2 * i + k])).abs());
        }
        max_conf_err = max_conf_err.max((r.confidence - f64::from(confidence[i])).abs());
    }
    println!(
        "acceptance: {nq} queries, max |corr_px error| {max_err:.3e} (scale {corr_scale:.3}), \
         max |confidence error| {max_conf_err:.3e}"
    );
    assert!(max_err <= 1e-4 * corr_scale, "corr_px error {max_err:e}");
    assert!(
        max_conf_err <= 1e-4 * conf_scale,
        "confidence error {max_conf_err:e}"
    );
}

// ---------------------------------------------------------------------------------------
// 5. Bad inputs and usage errors.

#[test]
fn bad_inputs_fail_with_a_named_problem() {
    let tmp = TempDir::new("bad");
    let (pa, pb) = fixture_pngs(&tmp);
    let w = weights();
    let fx = fixture_dir();
    let src = modelnet("src.ply");
    let run = ["--quiet", "--threads", "1"];

    let missing = tmp.path("missing.png");
    fails(
        &with(&run, &with(&["match", s(&missing), s(&pb)], &tiny(&w))),
        1,
        &["missing.png"],
    );

    let corrupt = tmp.path("corrupt.png");
    let mut rng = Rng(7);
    let noise: Vec<u8> = (0..4096).map(|_| rng.next_u64() as u8).collect();
    std::fs::write(&corrupt, noise).unwrap();
    fails(
        &with(&run, &with(&["match", s(&pa), s(&corrupt)], &tiny(&w))),
        1,
        &["corrupt.png", "decode"],
    );

    let small = tmp.path("small.png");
    let pixels: Vec<u8> = (0..100 * 80 * 3).map(|i| (i % 251) as u8).collect();
    write_png(&small, 100, 80, &pixels);
    fails(
        &with(
            &run,
            &with(
                &["match", s(&small), s(&pb), "--mode", "coarse-to-fine"],
                &tiny(&w),
            ),
        ),
        1,
        &["coarse-to-fine", "100", "80"],
    );

    let empty_ply = tmp.path("empty.ply");
    std::fs::write(
        &empty_ply,
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
         property float z\nend_header\n",
    )
    .unwrap();
    let empty_xyz = tmp.path("empty.xyz");
    std::fs::write(&empty_xyz, "").unwrap();
    let one = tmp.path("one.xyz");
    std::fs::write(&one, "1 2 3\n").unwrap();
    let nan = tmp.path("nan.xyz");
    std::fs::write(&nan, "0 1 0\nnan 0 0\n1 0 0\n0 0 1\n").unwrap();
    for (cloud_file, needles) in [
        (&empty_ply, &["empty.ply", "no points"][..]),
        (&empty_xyz, &["empty.xyz", "no points"][..]),
        (&one, &["one.xyz", "one point"][..]),
        (&nan, &["nan.xyz", "point 1"][..]),
    ] {
        fails(
            &with(
                &run,
                &with(&["register", s(&src), s(cloud_file)], &tiny(&w)),
            ),
            1,
            needles,
        );
        fails(
            &with(&run, &with(&["locate", s(&pa), s(cloud_file)], &tiny(&w))),
            1,
            needles,
        );
    }

    let outside = tmp.path("outside.csv");
    std::fs::write(&outside, "10.5,20.5\n401.5,20.5\n").unwrap();
    fails(
        &with(
            &run,
            &with(
                &["match", s(&pa), s(&pb), "--queries", s(&outside)],
                &tiny(&w),
            ),
        ),
        1,
        &["401.5", "outside"],
    );

    let mut config: Value =
        serde_json::from_str(&std::fs::read_to_string(fx.join("config.json")).unwrap()).unwrap();
    let ratio = config["BACKBONE"]["IMAGE"]["MLP_RATIO"].as_f64().unwrap();
    config["BACKBONE"]["IMAGE"]["MLP_RATIO"] = (2.0 * ratio).into();
    let bad_config = tmp.path("bad_config.json");
    std::fs::write(&bad_config, config.to_string()).unwrap();
    fails(
        &[
            "--quiet",
            "info",
            "--config",
            s(&bad_config),
            "--weights",
            s(&w),
        ],
        1,
        &["do not fit", "img_encoder.enc_blocks.0.mlp.fc1"],
    );

    let pth = std::fs::read(fx.join("checkpoint.pth")).unwrap();
    let truncated = tmp.path("truncated.pth");
    std::fs::write(&truncated, &pth[..pth.len() / 2]).unwrap();
    fails(
        &with(
            &run,
            &[
                "match",
                s(&pa),
                s(&pb),
                "--preset",
                "tiny",
                "--weights",
                s(&truncated),
            ],
        ),
        1,
        &["truncated.pth"],
    );
}

#[test]
fn usage_errors_exit_with_code_2() {
    let tmp = TempDir::new("usage");
    let w = weights();
    let csv = tmp.path("pnp.csv");
    std::fs::write(&csv, "u,v,X,Y,Z\n1,2,3,4,5\n").unwrap();
    fails(&["info", "--no-such-flag"], 2, &["--no-such-flag"]);
    fails(
        &[
            "--threads",
            "0",
            "info",
            "--preset",
            "tiny",
            "--weights",
            s(&w),
        ],
        2,
        &["--threads"],
    );
    fails(
        &["info", "--preset", "nope", "--weights", s(&w)],
        2,
        &["nope"],
    );
    fails(&["solve", "pnp", s(&csv)], 2, &["--intrinsics"]);
}

// ---------------------------------------------------------------------------------------
// 6. Weights from the cache, and download.

fn info_parameters(cache: &Path) -> u64 {
    let args = ["--quiet", "info", "--preset", "tiny"];
    let out = unicorrn_env(&args, &[("UNICORRN_CACHE_DIR", cache)]);
    assert!(out.status.success(), "{}", describe(&args, &out));
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let loaded = doc["weights"].as_str().expect("weights");
    assert_eq!(
        Path::new(loaded),
        cache.join(unicorrn_cli::download::WEIGHTS_FILE_NAME),
        "the weights come from the cache"
    );
    doc["parameters"].as_u64().expect("parameters")
}

#[test]
fn commands_without_weights_use_the_cache() {
    let cache = TempDir::new("cache");
    let args = ["--quiet", "info", "--preset", "tiny"];
    let out = unicorrn_env(&args, &[("UNICORRN_CACHE_DIR", &cache.0)]);
    assert_fails(&args, &out, 1, &["unicorrn download"]);
    std::fs::copy(
        weights(),
        cache.path(unicorrn_cli::download::WEIGHTS_FILE_NAME),
    )
    .unwrap();
    assert_eq!(info_parameters(&cache.0), TINY_PARAMETERS);
}

/// Serves `body` with a Content-Length to every connection, on 127.0.0.1; returns the port.
fn serve(body: Vec<u8>) -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(mut stream) = stream else { continue };
            let mut request = Vec::new();
            let mut byte = [0u8; 1];
            while !request.ends_with(b"\r\n\r\n") && stream.read(&mut byte).is_ok_and(|n| n == 1) {
                request.push(byte[0]);
            }
            let head = format!(
                "HTTP/1.1 200 OK\r\nContent-Type: application/octet-stream\r\n\
                 Content-Length: {}\r\nConnection: close\r\n\r\n",
                body.len()
            );
            let _ = stream
                .write_all(head.as_bytes())
                .and_then(|()| stream.write_all(&body));
        }
    });
    port
}

#[test]
fn download_fetches_and_converts_into_the_cache() {
    let cache = TempDir::new("download");
    let body = std::fs::read(fixture_dir().join("checkpoint.pth")).unwrap();
    let port = serve(body);
    let url = format!("http://127.0.0.1:{port}/checkpoint.pth");
    ok(&[
        "--quiet",
        "download",
        "--url",
        &url,
        "--cache-dir",
        s(&cache.0),
    ]);
    let converted = cache.path(unicorrn_cli::download::WEIGHTS_FILE_NAME);
    assert_same_safetensors(&converted, &weights());
    assert_eq!(info_parameters(&cache.0), TINY_PARAMETERS);
}

// ---------------------------------------------------------------------------------------
// 7. solve

/// `n` synthetic correspondences for `solve`: first which are outliers ([`outliers`]), then
/// each row from `row(rng, is_outlier)`, in order.
fn correspondences(
    rng: &mut Rng,
    n: usize,
    mut row: impl FnMut(&mut Rng, bool) -> Vec<f64>,
) -> (Vec<Vec<f64>>, Vec<bool>) {
    let out = outliers(rng, n);
    let rows = out.iter().map(|&o| row(rng, o)).collect();
    (rows, out)
}

/// Which of `n` correspondences are outliers (30 % of them, seeded).
fn outliers(rng: &mut Rng, n: usize) -> Vec<bool> {
    let mut out = vec![false; n];
    let mut left = n * 3 / 10;
    while left > 0 {
        let i = (rng.next_u64() % n as u64) as usize;
        if !out[i] {
            out[i] = true;
            left -= 1;
        }
    }
    out
}

/// Runs `solve KIND` on `rows` (written as a CSV) and checks the reported inliers
/// against `outlier`: `num_inliers` is their count and all but 2 true inliers are in.
fn solve(kind: &str, rows: &[Vec<f64>], outlier: &[bool], extra: &[&str]) -> Value {
    let tmp = TempDir::new(kind);
    let mut text = String::from("# synthetic\n");
    for r in rows {
        let cells: Vec<String> = r.iter().map(|v| format!("{v:?}")).collect();
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    let csv = tmp.path("rows.csv");
    std::fs::write(&csv, text).unwrap();
    let doc = ok_json(&with(&["solve", kind, s(&csv)], extra));
    let inliers: BTreeSet<u64> = doc["inliers"]
        .as_array()
        .expect("inliers")
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(doc["num_inliers"].as_u64(), Some(inliers.len() as u64));
    let truth: Vec<u64> = (0..outlier.len() as u64)
        .filter(|&i| !outlier[i as usize])
        .collect();
    let found = truth.iter().filter(|i| inliers.contains(i)).count();
    assert!(
        found + 2 >= truth.len() && inliers.len() + 2 >= truth.len(),
        "{kind}: {found} of {} true inliers among {} reported",
        truth.len(),
        inliers.len()
    );
    doc
}

#[test]
fn solve_rigid_recovers_a_synthetic_transform() {
    let mut rng = Rng(11);
    let (r, t) = (rotation([0.3, -1.0, 0.5], 37.0), [0.4, -1.2, 2.5]);
    let (rows, out) = correspondences(&mut rng, 60, |rng, o| {
        let p: [f64; 3] = core::array::from_fn(|_| rng.uniform(-1.0, 1.0));
        let q = if o {
            core::array::from_fn(|_| rng.uniform(-3.0, 3.0))
        } else {
            apply(&r, t, p)
        };
        p.iter().chain(&q).copied().collect()
    });
    let doc = solve("rigid", &rows, &out, &[]);
    assert!(
        rotation_error_deg(&json_m3(&doc["rotation"]), &r) < 0.5,
        "{doc}"
    );
    assert!(dist(json_v3(&doc["translation"]), t) < 1e-3, "{doc}");
}

const K: [f64; 4] = [500.0, 500.0, 320.0, 240.0];

/// A camera point in front of the camera, seen inside the 640 × 480 image.
fn camera_point(rng: &mut Rng) -> [f64; 3] {
    let (u, v, z) = (
        rng.uniform(20.0, 620.0),
        rng.uniform(20.0, 460.0),
        rng.uniform(4.0, 8.0),
    );
    [(u - K[2]) / K[0] * z, (v - K[3]) / K[1] * z, z]
}

fn project(p: [f64; 3]) -> [f64; 2] {
    [K[0] * p[0] / p[2] + K[2], K[1] * p[1] / p[2] + K[3]]
}

fn random_pixel(rng: &mut Rng) -> [f64; 2] {
    [rng.uniform(0.0, 640.0), rng.uniform(0.0, 480.0)]
}

/// Where camera point `p` is seen: a random pixel for an outlier, else its projection.
fn seen(rng: &mut Rng, outlier: bool, p: [f64; 3]) -> [f64; 2] {
    if outlier {
        random_pixel(rng)
    } else {
        project(p)
    }
}

#[test]
fn solve_pnp_recovers_a_synthetic_camera_pose() {
    let mut rng = Rng(12);
    let (r, t) = (rotation([1.0, 0.4, -0.2], 25.0), [0.3, -0.5, 1.5]);
    let (rows, out) = correspondences(&mut rng, 60, |rng, o| {
        let cam = camera_point(rng);
        let world = apply_inverse(&r, t, cam);
        let px = seen(rng, o, cam);
        px.iter().chain(&world).copied().collect()
    });
    let doc = solve("pnp", &rows, &out, &["--intrinsics", "500,500,320,240"]);
    assert!(
        rotation_error_deg(&json_m3(&doc["rotation"]), &r) < 0.5,
        "{doc}"
    );
    assert!(dist(json_v3(&doc["translation"]), t) < 1e-3, "{doc}");
}

#[test]
fn solve_essential_recovers_a_synthetic_relative_pose() {
    let mut rng = Rng(13);
    let (r, t) = (rotation([0.2, 1.0, 0.1], 8.0), [1.0, 0.2, -0.1]);
    let (rows, out) = correspondences(&mut rng, 60, |rng, o| {
        let x1 = camera_point(rng);
        let x2 = apply(&r, t, x1);
        assert!(x2[2] > 0.5, "the synthetic point is in front of camera 2");
        let p2 = seen(rng, o, x2);
        project(x1).iter().chain(&p2).copied().collect()
    });
    let doc = solve(
        "essential",
        &rows,
        &out,
        &["--intrinsics", "500,500,320,240"],
    );
    assert!(
        rotation_error_deg(&json_m3(&doc["rotation"]), &r) < 0.5,
        "{doc}"
    );
    let est = json_v3(&doc["translation"]);
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let cos = (0..3).map(|i| est[i] * t[i]).sum::<f64>() / (norm(est) * norm(t));
    let angle = cos.clamp(-1.0, 1.0).acos().to_degrees();
    assert!((norm(est) - 1.0).abs() < 1e-6, "unit translation: {doc}");
    assert!(angle < 1.0, "translation direction off by {angle}°: {doc}");
}

#[test]
fn solve_rigid_recovers_the_modelnet_transform() {
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(modelnet("meta.json")).unwrap()).unwrap();
    let denormalise = |file: &str, side: &str| -> Vec<[f64; 3]> {
        let (shape, v) = read_npy(&std::fs::read(modelnet(file)).unwrap());
        assert_eq!(shape, vec![1, 50, 3], "{file}");
        let c = json_v3(&meta[format!("{side}_centroid")]);
        let l = meta[format!("{side}_length")].as_f64().unwrap();
        v.chunks_exact(3)
            .map(|p| core::array::from_fn(|k| p[k] * l + c[k]))
            .collect()
    };
    let (tgt, src) = (
        denormalise("targets.npy", "tgt"),
        denormalise("queries.npy", "src"),
    );
    let rows: Vec<Vec<f64>> = tgt
        .iter()
        .zip(&src)
        .map(|(a, b)| a.iter().chain(b).copied().collect())
        .collect();
    let doc = solve("rigid", &rows, &[false; 50], &[]);
    let m = meta["tgt2src_transform"].as_array().unwrap();
    let r: M3 = core::array::from_fn(|i| core::array::from_fn(|k| m[i][k].as_f64().unwrap()));
    let t: [f64; 3] = core::array::from_fn(|i| m[i][3].as_f64().unwrap());
    let angle = rotation_error_deg(&json_m3(&doc["rotation"]), &r);
    let offset = dist(json_v3(&doc["translation"]), t);
    println!("modelnet: rotation error {angle:.4}°, translation error {offset:.2e}");
    assert!(angle < 0.1 && offset < 1e-3, "{doc}");
}

// ---------------------------------------------------------------------------------------
// 8. serve and request

/// A `unicorrn serve` child on a service name of its own, interrupted (SIGINT) on drop.
struct Server(std::process::Child);

impl Server {
    fn start(service: &str) -> Self {
        let w = weights();
        let child = Command::new(env!("CARGO_BIN_EXE_unicorrn"))
            .args(["--threads", "1", "serve", "--service", service])
            .args(tiny(&w))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawn unicorrn serve");
        Self(child)
    }

    /// SIGINT, then the exit status and stderr (graceful shutdown).
    fn stop(mut self) -> (std::process::ExitStatus, String) {
        let pid = self.0.id().to_string();
        let _ = Command::new("kill").args(["-INT", &pid]).status();
        let status = self.0.wait().expect("wait for the server");
        let mut err = String::new();
        if let Some(mut e) = self.0.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        std::mem::forget(self);
        (status, err)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `request` retried until the server answers (it may still be loading).
fn request_json(args: &[&str]) -> Value {
    for _ in 0..100 {
        let out = unicorrn(args);
        if out.status.success() {
            return serde_json::from_slice(&out.stdout).expect("request prints JSON");
        }
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{}", describe(args, &out));
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    panic!("no answer: {}", describe(args, &unicorrn(args)));
}

fn matches_of(doc: &Value) -> Vec<(u64, Vec<f64>, Vec<f64>, f64)> {
    doc["matches"]
        .as_array()
        .expect("matches")
        .iter()
        .map(|m| {
            let v = |k: &str| -> Vec<f64> {
                m[k].as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            };
            (
                m["index"].as_u64().unwrap(),
                v("query"),
                v("match"),
                m["confidence"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn served_requests_print_what_the_local_commands_print() {
    let service = format!("unicorrn-cli-test-{}", std::process::id());
    let server = Server::start(&service);
    let (a, b) = photos();
    let (src, tgt) = (modelnet("src.ply"), modelnet("tgt.ply"));
    let w = weights();
    let local = ["--quiet", "--threads", "1"];
    let remote = ["--quiet", "request", "--service", service.as_str()];
    // Cycle mode on its default grid (8 px of the network image) and register with its cycle
    // filter: the served pipeline lays out the same queries as the local one. The tiny model's
    // round trips are far off, so the radii are wide enough to keep some queries, not all.
    let matching = ["match", s(&a), s(&b)];
    let registering = ["register", s(&src), s(&tgt), "--max-queries", "100"];
    let cases: [Vec<&str>; 5] = [
        with(&matching, &["--grid", "64"]),
        with(&matching, &["--mode", "cycle", "--cycle-radius", "160"]),
        with(&registering, &["--cycle-radius", "2"]),
        vec!["locate", s(&a), s(&src), "--grid", "64"],
        with(&registering, &["--no-cycle"]),
    ];
    for case in &cases {
        let served = request_json(&with(&remote, case));
        let here = ok_json(&with(&local, &with(case, &tiny(&w))));
        // Equal empty results would prove nothing.
        assert!(
            here["num_matches"].as_u64() > Some(0),
            "{case:?}: no matches"
        );
        for key in [
            "command",
            "direction",
            "num_matches",
            "query_space",
            "match_space",
        ] {
            assert_eq!(served[key], here[key], "{case:?}: `{key}`");
        }
        assert!(
            served["served"].is_object(),
            "{case:?}: no `served` section"
        );
        assert_eq!(
            matches_of(&served),
            matches_of(&here),
            "{case:?}: matches differ"
        );
    }
    let (status, log) = server.stop();
    assert!(
        status.success(),
        "the server did not shut down cleanly: {status:?}\n{log}"
    );
    assert!(
        log.contains("shutting down") && log.contains("5 ok"),
        "{log}"
    );
}

/// `register` queries every source point by default, as the official cycle filter does
/// (`--max-queries` caps them for speed).
#[test]
fn register_queries_every_source_point_by_default() {
    let w = weights();
    let (src, tgt) = (modelnet("src.ply"), modelnet("tgt.ply"));
    let all = ok_json(&with(
        &["--quiet", "register", s(&src), s(&tgt), "--no-cycle"],
        &tiny(&w),
    ));
    // The sample source scan has 1433 points, every one a query (and, without the
    // cycle filter, a match).
    assert_eq!(all["num_matches"], 1433, "{}", all["num_matches"]);
    let capped = ok_json(&with(
        &[
            "--quiet",
            "register",
            s(&src),
            s(&tgt),
            "--no-cycle",
            "--max-queries",
            "100",
        ],
        &tiny(&w),
    ));
    assert_eq!(capped["num_matches"], 100);
}
