//! Loading weights by their official names: the strict load report, and the safetensors
//! reader's errors on malformed files.

use std::collections::HashMap;

use safetensors::tensor::TensorView;
use safetensors::{Dtype, serialize};
use unicorrn_model::{CheckpointError, SafetensorsFile};
use unicorrn_nn::{DType, LayerNorm, Linear, Loader, Problem};

/// A safetensors file holding `tensors` (name, dtype, shape, raw little-endian bytes).
fn file(tensors: &[(&str, Dtype, Vec<usize>, Vec<u8>)]) -> Vec<u8> {
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, d, s, b)| {
            (
                (*n).to_owned(),
                TensorView::new(*d, s.clone(), b).expect("consistent view"),
            )
        })
        .collect();
    serialize(views, None::<HashMap<String, String>>).expect("serialize")
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn linear_file() -> Vec<u8> {
    file(&[
        (
            "fc.weight",
            Dtype::F32,
            vec![2, 3],
            f32_bytes(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        ),
        ("fc.bias", Dtype::F32, vec![2], f32_bytes(&[0.5, -0.5])),
        ("norm.weight", Dtype::F32, vec![3], f32_bytes(&[1.0; 3])),
        ("norm.bias", Dtype::F32, vec![3], f32_bytes(&[0.0; 3])),
    ])
}

#[test]
fn a_complete_load_reports_no_problem_and_borrows() {
    let st = SafetensorsFile::from_bytes(linear_file()).unwrap();
    let loader = Loader::new(&st);
    let root = loader.root();
    let fc = Linear::load(&root.at("fc"), 3, 2, true);
    let _norm = LayerNorm::load(&root.at("norm"), 3, 1e-6);
    let report = loader.finish(&[]).unwrap();
    assert_eq!(report.loaded(), 4);
    assert!(report.problems.is_empty());
    assert_eq!(fc.weight().expect("an f32 load").row(1), &[4.0, 5.0, 6.0]);
    assert_eq!(fc.bias(), Some(&[0.5, -0.5][..]));
}

#[test]
fn missing_unused_and_misshaped_keys_are_all_reported() {
    let st = SafetensorsFile::from_bytes(linear_file()).unwrap();
    let loader = Loader::new(&st);
    let root = loader.root();
    let _fc = Linear::load(&root.at("fc"), 2, 2, true); // wrong in-features
    let _gone = Linear::load(&root.at("proj"), 3, 3, false); // not in the file
    let err = loader.finish(&[]).unwrap_err();
    let p = &err.report.problems;
    assert!(
        p.contains(&Problem::Shape {
            key: "fc.weight".into(),
            expected: vec![2, 2],
            actual: vec![2, 3]
        }),
        "{p:?}"
    );
    assert!(
        p.contains(&Problem::Missing {
            key: "proj.weight".into(),
            expected: vec![3, 3]
        }),
        "{p:?}"
    );
    assert!(
        p.contains(&Problem::Unused {
            key: "norm.weight".into()
        }),
        "{p:?}"
    );
    assert!(
        p.contains(&Problem::Unused {
            key: "norm.bias".into()
        }),
        "{p:?}"
    );
    assert_eq!(p.len(), 4, "{p:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("fc.weight") && msg.contains("proj.weight"),
        "{msg}"
    );
}

#[test]
fn unused_keys_outside_the_scope_are_ignored() {
    let st = SafetensorsFile::from_bytes(linear_file()).unwrap();
    let loader = Loader::new(&st);
    let _fc = Linear::load(&loader.root().at("fc"), 3, 2, true);
    assert!(loader.finish(&["fc"]).is_ok());
}

#[test]
fn integer_dtypes_are_rejected_and_half_types_converted() {
    let bytes = file(&[
        (
            "a.weight",
            Dtype::I64,
            vec![2],
            [1i64, 2].iter().flat_map(|v| v.to_le_bytes()).collect(),
        ),
        (
            "b.weight",
            Dtype::F16,
            vec![2],
            [half::f16::from_f32(1.5), half::f16::from_f32(-2.0)]
                .iter()
                .flat_map(|v| v.to_bits().to_le_bytes())
                .collect(),
        ),
        (
            "c.weight",
            Dtype::BF16,
            vec![1],
            half::bf16::from_f32(0.25).to_bits().to_le_bytes().to_vec(),
        ),
    ]);
    let st = SafetensorsFile::from_bytes(bytes).unwrap();
    let loader = Loader::new(&st);
    let root = loader.root();
    let _a = root.at("a").param("weight", &[2]);
    let b = root.at("b").param("weight", &[2]);
    let c = root.at("c").param("weight", &[1]);
    assert_eq!(b.data(), &[1.5, -2.0]);
    assert_eq!(c.data(), &[0.25]);
    let err = loader.finish(&[]).unwrap_err();
    assert_eq!(
        err.report.problems,
        vec![Problem::DType {
            key: "a.weight".into(),
            dtype: DType::Other("I64".into())
        }]
    );
    assert_eq!(err.report.converted.len(), 2);
}

#[test]
fn truncated_or_garbage_files_give_header_errors() {
    let good = linear_file();
    for cut in [0, 4, 8, 20, good.len() - 1] {
        let err = SafetensorsFile::from_bytes(good[..cut].to_vec())
            .err()
            .expect("truncated file must fail");
        assert!(
            matches!(err, CheckpointError::Header { .. }),
            "cut at {cut}: {err}"
        );
    }
    let mut garbage = good.clone();
    garbage[10] = b'{';
    garbage[11] = 0xff;
    assert!(matches!(
        SafetensorsFile::from_bytes(garbage),
        Err(CheckpointError::Header { .. })
    ));
    let missing = SafetensorsFile::open("/nonexistent/weights.safetensors")
        .err()
        .expect("missing file");
    assert!(matches!(missing, CheckpointError::Io { .. }));
    assert!(
        missing
            .to_string()
            .contains("/nonexistent/weights.safetensors")
    );
}

#[test]
fn memory_mapped_files_are_zero_copy() {
    let path = std::env::temp_dir().join(format!(
        "unicorrn-load-test-{}.safetensors",
        std::process::id()
    ));
    std::fs::write(&path, linear_file()).unwrap();
    let st = SafetensorsFile::open(&path).unwrap();
    let loader = Loader::new(&st);
    let w = loader.root().at("fc").param("weight", &[2, 3]);
    let _ = std::fs::remove_file(&path);
    assert!(w.is_borrowed());
    assert_eq!(w.data()[5], 6.0);
}

/// One loaded model serves many requests at once: every module is `Send + Sync` (weights are
/// immutable; per-call state lives in caller-owned scratch).
#[test]
fn loaded_modules_are_shareable_across_threads() {
    fn shareable<T: Send + Sync>() {}
    shareable::<unicorrn_vit::ImageEncoder>();
    shareable::<unicorrn_ptv3::PtEncoder>();
    shareable::<unicorrn_nn::SelfAttention>();
    shareable::<unicorrn_nn::CrossAttention>();
    shareable::<unicorrn_nn::Param>();
    shareable::<SafetensorsFile>();
}
