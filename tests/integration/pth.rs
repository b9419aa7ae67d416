//! The official `.pth` checkpoint read directly: both fixture checkpoints convert to exactly
//! the tensors of `weights.safetensors` and load as a weight source; truncated, bit-flipped
//! and hostile files give named errors, never a panic.

use std::path::PathBuf;

use unicorrn_model::{
    ModelConfig, PthCheckpoint, PthError, SafetensorsFile, UniCorrn, convert_pth_to_safetensors,
};
use unicorrn_nn::{LoadKind, WeightSource};
use unicorrn_tests::crc32;
use unicorrn_tests::parity::FixtureDir;

/// Whether the fixture set has the official `.pth` checkpoints. The default set must; a set
/// named by `UNICORRN_FIXTURE_DIR` made without them (the stage-1 set) skips these tests,
/// saying so.
fn has_pth() -> bool {
    let dir = FixtureDir::from_env();
    let present = dir.path().join("checkpoint.pth").is_file();
    if !present && std::env::var_os(unicorrn_tests::parity::FIXTURE_ENV).is_some() {
        eprintln!(
            "skipped: {} has no checkpoint.pth (a set made without the .pth checkpoints)",
            dir.path().display()
        );
        return false;
    }
    true
}

fn fixture(name: &str) -> (PathBuf, Vec<u8>) {
    let path = FixtureDir::from_env().path().join(name);
    let bytes = std::fs::read(&path).expect("fixture checkpoint");
    (path, bytes)
}

fn temp(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("unicorrn-pth-{}-{tag}", std::process::id()))
}

fn find(hay: &[u8], needle: &[u8]) -> usize {
    hay.windows(needle.len())
        .position(|w| w == needle)
        .expect("pattern in the fixture")
}

/// Asserts `a` and `b` hold the same keys with bitwise-equal tensors.
fn assert_same_tensors(a: &SafetensorsFile, b: &SafetensorsFile) {
    assert_eq!(a.keys(), b.keys());
    for key in a.keys() {
        let (x, y) = (
            a.raw(&key).expect("key in a"),
            b.raw(&key).expect("key in b"),
        );
        assert_eq!((x.dtype, x.shape), (y.dtype, y.shape), "{key}");
        assert!(x.bytes == y.bytes, "{key}: bytes differ");
    }
}

#[test]
fn fixture_checkpoints_convert_to_the_reference_weights() {
    if !has_pth() {
        return;
    }
    let reference = FixtureDir::from_env().weights();
    for (name, prefixed) in [
        ("checkpoint.pth", false),
        ("checkpoint_module_prefix.pth", true),
    ] {
        let (path, _) = fixture(name);
        let out = temp(&format!("{name}.safetensors"));
        let report = convert_pth_to_safetensors(&path, &out).unwrap();
        let written = SafetensorsFile::open(&out).unwrap();
        let _ = std::fs::remove_file(&out);
        assert_same_tensors(&reference, &written);
        assert_eq!(report.tensors, reference.len());
        assert_eq!(report.stripped_module_prefix, prefixed);
        assert!(report.converted.is_empty() && report.kept_type.is_empty());
        if prefixed {
            assert!(report.dropped.is_empty());
        } else {
            for dropped in [
                "optimizer",
                "scaler_state",
                "step",
                "epoch",
                "current_lr",
                "best_val_epe",
            ] {
                assert!(report.dropped.iter().any(|d| d == dropped), "{dropped}");
            }
        }
        let params: usize = reference
            .keys()
            .iter()
            .map(|k| reference.raw(k).unwrap().shape.iter().product::<usize>())
            .sum();
        assert_eq!(report.parameters, params);
    }
}

#[test]
fn pth_loads_as_a_weight_source() {
    if !has_pth() {
        return;
    }
    let reference = FixtureDir::from_env().weights();
    for name in ["checkpoint.pth", "checkpoint_module_prefix.pth"] {
        let ckpt = PthCheckpoint::open(fixture(name).0).unwrap();
        let mut keys = ckpt.keys();
        keys.sort();
        assert_eq!(keys, reference.keys(), "{name}");
        for key in &keys {
            let ours = ckpt.load(key).unwrap();
            let theirs = reference.load(key).unwrap();
            assert_eq!(ours.param.shape(), theirs.param.shape(), "{key}");
            let same = ours
                .param
                .data()
                .iter()
                .zip(theirs.param.data())
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{name}: {key} differs");
        }
    }
    // The column-major tensor is gathered, not borrowed.
    let ckpt = PthCheckpoint::open(fixture("checkpoint_module_prefix.pth").0).unwrap();
    let strided = ckpt.load("decoder.descriptor_2d.weight").unwrap();
    assert_eq!(strided.kind, LoadKind::Copied);
}

#[test]
fn the_model_loads_cleanly_from_a_pth() {
    if !has_pth() {
        return;
    }
    let dir = FixtureDir::from_env();
    let text = std::fs::read_to_string(dir.path().join("config.json")).unwrap();
    let cfg = ModelConfig::from_json(&text).unwrap();
    let ckpt = PthCheckpoint::open(dir.path().join("checkpoint_module_prefix.pth")).unwrap();
    let (_, report) = UniCorrn::load(&cfg, &ckpt).expect("a clean load of every key");
    assert!(report.problems.is_empty(), "{report}");
    assert_eq!(report.loaded(), ckpt.len());
}

/// Rewrites the CRC-32 of entry `name` (central directory and local header) after an edit,
/// so the edited bytes reach the pickle and tensor checks instead of the checksum.
fn fix_crc(bytes: &mut [u8], name: &[u8]) {
    let u16_at = |b: &[u8], at: usize| usize::from(u16::from_le_bytes([b[at], b[at + 1]]));
    let u32_at =
        |b: &[u8], at: usize| u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as usize;
    let mut at = 0;
    while let Some(i) = bytes[at..].windows(4).position(|w| w == b"PK\x01\x02") {
        let dir = at + i;
        let n = u16_at(bytes, dir + 28);
        if &bytes[dir + 46..dir + 46 + n] == name {
            let (size, local) = (u32_at(bytes, dir + 24), u32_at(bytes, dir + 42));
            let start = local + 30 + u16_at(bytes, local + 26) + u16_at(bytes, local + 28);
            let crc = crc32(&bytes[start..start + size]).to_le_bytes();
            bytes[dir + 16..dir + 20].copy_from_slice(&crc);
            bytes[local + 14..local + 18].copy_from_slice(&crc);
            return;
        }
        at = dir + 4;
    }
    panic!("no entry {}", String::from_utf8_lossy(name));
}

/// The fixture with its `data.pkl` edited in place (same length, CRC rewritten, so the zip
/// stays valid).
fn edited(edit: impl FnOnce(&mut [u8])) -> Result<PthCheckpoint, PthError> {
    let (_, mut bytes) = fixture("checkpoint.pth");
    let start = find(&bytes, b"\x80\x02}");
    let end = find(&bytes, b"checkpoint/.format_version");
    edit(&mut bytes[start..end]);
    fix_crc(&mut bytes, b"checkpoint/data.pkl");
    PthCheckpoint::from_bytes(bytes)
}

fn pickle_problem(r: Result<PthCheckpoint, PthError>) -> String {
    match r {
        Err(PthError::Pickle { problem, .. }) => problem,
        other => panic!("expected a pickle error, got {other:?}"),
    }
}

fn tensor_problem(r: Result<PthCheckpoint, PthError>) -> (String, String) {
    match r {
        Err(PthError::Tensor { key, problem }) => (key, problem),
        other => panic!("expected a tensor error, got {other:?}"),
    }
}

#[test]
fn a_flipped_bit_inside_a_tensor_is_a_named_error() {
    if !has_pth() {
        return;
    }
    let (_, mut bytes) = fixture("checkpoint.pth");
    let at = bytes.len() / 2;
    bytes[at] ^= 0x10;
    match PthCheckpoint::from_bytes(bytes) {
        Err(PthError::Zip { problem }) => assert!(problem.contains("CRC-32"), "{problem}"),
        other => panic!("expected a CRC error, got {other:?}"),
    }
}

#[test]
fn truncated_files_are_named_errors() {
    if !has_pth() {
        return;
    }
    let (_, bytes) = fixture("checkpoint.pth");
    for cut in [
        0,
        10,
        1000,
        bytes.len() / 2,
        bytes.len() - 30,
        bytes.len() - 1,
    ] {
        let err = PthCheckpoint::from_bytes(bytes[..cut].to_vec()).unwrap_err();
        assert!(matches!(err, PthError::Zip { .. }), "cut at {cut}: {err}");
    }
    let missing = PthCheckpoint::open("/nonexistent/checkpoint.pth").unwrap_err();
    assert!(matches!(missing, PthError::Io { .. }));
}

#[test]
fn hostile_pickles_are_named_errors() {
    if !has_pth() {
        return;
    }
    // An unknown opcode where the top-level dict should be.
    let p = pickle_problem(edited(|pkl| pkl[2] = 0xff));
    assert!(p.contains("unsupported opcode 0xff"), "{p}");
    // A string claiming four gigabytes.
    let p = pickle_problem(edited(|pkl| {
        let at = find(pkl, b"X\x05\x00\x00\x00model") + 1;
        pkl[at..at + 4].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    }));
    assert!(p.contains("remain"), "{p}");
    // A pickle cut short by an early STOP inside the MARKed items.
    let p = pickle_problem(edited(|pkl| pkl[6] = b'.'));
    assert!(p.contains("left over"), "{p}");
}

#[test]
fn tensors_outside_their_storage_are_named_errors() {
    if !has_pth() {
        return;
    }
    // The bias: storage '0' of 12 floats, viewed at offset 0 with size (12,).
    let bias = |pkl: &mut [u8]| find(pkl, b"K\x00K\x0c\x85");
    let (key, p) = tensor_problem(edited(|pkl| pkl[bias(pkl) + 3] = 13));
    assert_eq!(key, "decoder.descriptor_2d.bias");
    assert!(p.contains("reads element 12"), "{p}");
    let (_, p) = tensor_problem(edited(|pkl| pkl[bias(pkl) + 1] = 1));
    assert!(p.contains("offset 1"), "{p}");
    // The weight (12, 24) with strides (24, 1): a stride of 25 reads past the storage.
    let (key, p) = tensor_problem(edited(|pkl| {
        let at = find(pkl, b"K\x18K\x01\x86");
        pkl[at + 1] = 25;
    }));
    assert_eq!(key, "decoder.descriptor_2d.weight");
    assert!(p.contains("storage"), "{p}");
    // A storage declaring more elements than its entry holds.
    let (_, p) = tensor_problem(edited(|pkl| {
        let at = find(pkl, b"M\x20\x01t");
        pkl[at + 2] = 0xff;
    }));
    assert!(p.contains("declares"), "{p}");
    // A zero-stride view of 288 elements over a storage shrunk to 24: overlapping, refused.
    let (_, p) = tensor_problem(edited(|pkl| {
        let at = find(pkl, b"M\x20\x01t");
        pkl[at + 1..at + 3].copy_from_slice(&[24, 0]);
        let at = find(pkl, b"K\x18K\x01\x86");
        pkl[at + 1] = 0;
    }));
    assert!(p.contains("larger than"), "{p}");
}

#[test]
fn a_checkpoint_without_model_is_refused() {
    if !has_pth() {
        return;
    }
    let err = edited(|pkl| {
        let at = find(pkl, b"X\x05\x00\x00\x00model") + 5;
        pkl[at..at + 5].copy_from_slice(b"modex");
    })
    .unwrap_err();
    let PthError::MissingModel { keys } = err else {
        panic!("expected MissingModel, got {err}");
    };
    assert!(keys.iter().any(|k| k == "modex") && keys.iter().any(|k| k == "optimizer"));
}

/// Every single-byte flip over a stride of `data.pkl`: an error or a checkpoint whose tensors
/// differ from the reference (caught by the strict load report), never a panic.
#[test]
fn bit_flips_never_panic() {
    if !has_pth() {
        return;
    }
    let reference = FixtureDir::from_env().weights();
    let (_, bytes) = fixture("checkpoint.pth");
    let start = find(&bytes, b"\x80\x02}");
    let end = find(&bytes, b"checkpoint/.format_version");
    let (mut errors, mut changed, mut harmless) = (0, 0, 0);
    for at in (start..end).step_by(97) {
        let mut b = bytes.clone();
        b[at] ^= 0x5a;
        fix_crc(&mut b, b"checkpoint/data.pkl");
        match PthCheckpoint::from_bytes(b) {
            Err(_) => errors += 1,
            Ok(ckpt) => {
                let mut keys = ckpt.keys();
                keys.sort();
                let same = keys == reference.keys()
                    && keys.iter().all(|k| {
                        ckpt.load(k).is_ok_and(|l| {
                            l.param.shape() == reference.load(k).unwrap().param.shape()
                        })
                    });
                if same { harmless += 1 } else { changed += 1 }
            }
        }
    }
    assert!(
        errors > 0,
        "no flip was detected ({changed} changed, {harmless} harmless)"
    );
}
