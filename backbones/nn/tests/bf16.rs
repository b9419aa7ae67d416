//! bf16 Linear layers: within the bf16 bound of the f32 layer on every backend this CPU has,
//! f32 unchanged by the precision machinery, the f32 weight and the checkpoint's buffer
//! released by a bf16 load, and the lazy random weights equal to the eager ones.

#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    clippy::unwrap_used,
    reason = "tests"
)]

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use proptest::prelude::*;
use unicorrn_nn::{
    Bf16Backend, LayerNorm, Linear, LoadKind, Loaded, Loader, MemoryWeights, Mlp, Param, Precision,
    RandomWeights, SourceError, Storage, WeightSource,
};
use unicorrn_tensor::{Mat, Par};

/// Every backend this CPU runs (portable at least).
fn backends() -> Vec<Bf16Backend> {
    Bf16Backend::ALL
        .into_iter()
        .filter(|b| b.is_supported())
        .collect()
}

fn values(n: usize, seed: u32, scale: f32) -> Vec<f32> {
    (0..n)
        .map(|i| {
            let h = (i as u32 ^ seed)
                .wrapping_mul(2_654_435_761)
                .rotate_left(13);
            scale * ((h >> 8) as f32 / (1 << 24) as f32 * 2.0 - 1.0)
        })
        .collect()
}

/// `x Wᵀ + b` in f64 from the f32 inputs, and `Σ |x w|` per output (the bound's scale).
fn exact(x: &Mat, w: &[f32], b: &[f32], out: usize) -> (Vec<f64>, Vec<f64>) {
    let k = x.cols();
    let mut y = Vec::new();
    let mut mag = Vec::new();
    for i in 0..x.rows() {
        for o in 0..out {
            let (mut s, mut m) = (f64::from(b[o]), f64::from(b[o].abs()));
            for p in 0..k {
                let t = f64::from(x.row(i)[p]) * f64::from(w[o * k + p]);
                s += t;
                m += t.abs();
            }
            y.push(s);
            mag.push(m);
        }
    }
    (y, mag)
}

/// The bf16 Linear's bound against the unrounded f32 inputs (the kernel crate's docs): each
/// input moves by at most 2⁻⁸ relative, so a product by at most `2⁻⁷ + 2⁻¹⁶`; plus the f32
/// summation, `(K + 2)·2⁻²⁴` of the magnitudes.
fn bf16_bound(k: usize, magnitude: f64) -> f64 {
    let rounding = 2f64.powi(-7) + 2f64.powi(-16);
    let summation = (k as f64 + 2.0) * 2f64.powi(-24);
    (rounding + summation * (1.0 + rounding)) * magnitude * 1.01 + 1e-30
}

fn layer(out: usize, k: usize, seed: u32) -> (Vec<f32>, Vec<f32>, Linear) {
    let w = values(out * k, seed, 1.0 / (k as f32).sqrt());
    let b = values(out, seed ^ 0x55, 0.1);
    let lin = Linear::from_params(
        Param::owned(vec![out, k], w.clone()).unwrap(),
        Some(Param::owned(vec![out], b.clone()).unwrap()),
    );
    (w, b, lin)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Against the f64 result of the f32 inputs, the bf16 layer stays within the bf16 bound
    /// on every backend and for both forward forms, and backends agree within twice the
    /// summation bound.
    #[test]
    fn bf16_linear_is_within_the_bf16_bound_of_exact(
        rows in 1usize..70,
        k in 1usize..150,
        out in 1usize..80,
        seed in any::<u32>(),
        threads in 1usize..3,
    ) {
        let (w, b, f32_layer) = layer(out, k, seed);
        let x = Mat::from_vec(values(rows * k, seed ^ 0xabc, 2.0), rows, k).unwrap();
        let (y, mag) = exact(&x, &w, &b, out);
        let par = Par::threads(threads);
        let mut first: Option<Mat> = None;
        for backend in backends() {
            let lin = f32_layer.clone().into_bf16(backend).unwrap();
            prop_assert_eq!(lin.precision(), Precision::Bf16);
            prop_assert!(lin.weight().is_none());
            let got = lin.apply(x.as_ref(), par).unwrap();
            for (i, (&g, (&e, &m))) in got.data().iter().zip(y.iter().zip(&mag)).enumerate() {
                let err = (f64::from(g) - e).abs();
                prop_assert!(err <= bf16_bound(k, m), "{backend}: element {i}: {g} vs {e} (bound {})", bf16_bound(k, m));
            }
            // forward_add adds onto what is there.
            let mut acc = Mat::from_vec(vec![1.5; rows * out], rows, out).unwrap();
            lin.forward_add(x.as_ref(), acc.as_mut(), par).unwrap();
            for (a, g) in acc.data().iter().zip(got.data()) {
                prop_assert!((a - 1.5 - g).abs() <= 1e-5 * (1.0 + g.abs()));
            }
            if let Some(f) = &first {
                for (i, (g, e)) in got.data().iter().zip(f.data()).enumerate() {
                    let m = mag[i];
                    let both = 2.0 * (k as f64 + 2.0) * 2f64.powi(-24) * m * 1.02 + 1e-30;
                    prop_assert!((f64::from(*g) - f64::from(*e)).abs() <= both, "{backend} vs the first backend at {i}");
                }
            } else {
                first = Some(got);
            }
        }
    }
}

#[test]
fn an_f32_layer_is_untouched_by_the_precision_machinery() {
    let (_, _, lin) = layer(40, 33, 9);
    let x = Mat::from_vec(values(7 * 33, 4, 1.0), 7, 33).unwrap();
    let direct = {
        let mut out = Mat::zeros(7, 40);
        unicorrn_tensor::linear(
            x.as_ref(),
            lin.weight().unwrap(),
            lin.bias(),
            out.as_mut(),
            Par::threads(2),
        )
        .unwrap();
        out
    };
    assert_eq!(lin.precision(), Precision::F32);
    assert!(lin.bf16_weight().is_none());
    assert_eq!(lin.apply(x.as_ref(), Par::threads(2)).unwrap(), direct);
    // An f32 load through the loader is the same layer, bit for bit.
    let mut weights = MemoryWeights::new();
    weights.insert(
        "fc.weight",
        Param::owned(vec![40, 33], lin.weight().unwrap().to_mat().into_vec()).unwrap(),
    );
    weights.insert(
        "fc.bias",
        Param::owned(vec![40], lin.bias().unwrap().to_vec()).unwrap(),
    );
    let loader = Loader::new(&weights);
    assert_eq!(loader.precision(), Precision::F32);
    let loaded = Linear::load(&loader.root().at("fc"), 33, 40, true);
    loader.finish(&[]).unwrap();
    assert_eq!(loaded.precision(), Precision::F32);
    assert_eq!(loaded.apply(x.as_ref(), Par::Seq).unwrap(), direct);
}

#[test]
fn a_bf16_layer_is_exact_on_small_integers() {
    // Integers below 2⁸ are bf16 values, and their products sum exactly in f32.
    let w: Vec<f32> = (0..6 * 5).map(|i| (i % 7) as f32 - 3.0).collect();
    let x: Vec<f32> = (0..3 * 5).map(|i| (i % 5) as f32).collect();
    let lin = Linear::from_params(Param::owned(vec![6, 5], w.clone()).unwrap(), None);
    let x = Mat::from_vec(x, 3, 5).unwrap();
    let want = lin.apply(x.as_ref(), Par::Seq).unwrap();
    for backend in backends() {
        let got = lin
            .clone()
            .into_bf16(backend)
            .unwrap()
            .apply(x.as_ref(), Par::Seq)
            .unwrap();
        assert_eq!(got, want, "{backend}");
    }
}

#[test]
fn shape_errors_name_the_tensor() {
    let (_, _, lin) = layer(8, 4, 1);
    let lin = lin.into_bf16(Bf16Backend::Portable).unwrap();
    let x = Mat::zeros(2, 5);
    let err = lin.apply(x.as_ref(), Par::Seq).unwrap_err();
    assert!(err.to_string().contains("`x`"), "{err}");
    let x = Mat::zeros(2, 4);
    let mut out = Mat::zeros(3, 8);
    let err = lin.forward(x.as_ref(), out.as_mut(), Par::Seq).unwrap_err();
    assert!(err.to_string().contains("`output`"), "{err}");
}

/// A checkpoint buffer that says when it is dropped and which ranges were released.
struct Flagged {
    bytes: Vec<u8>,
    dropped: Arc<AtomicBool>,
    released: Arc<Mutex<Vec<Range<usize>>>>,
}

impl Storage for Flagged {
    fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    fn release(&self, range: Range<usize>) {
        self.released.lock().unwrap().push(range);
    }
}

impl Drop for Flagged {
    fn drop(&mut self) {
        self.dropped.store(true, Ordering::SeqCst);
    }
}

/// Tensors borrowed from one buffer, like a memory-mapped safetensors file.
struct Borrowing {
    storage: Arc<dyn Storage>,
    tensors: Vec<(&'static str, usize, Vec<usize>)>,
}

impl WeightSource for Borrowing {
    fn keys(&self) -> Vec<String> {
        self.tensors.iter().map(|t| t.0.to_owned()).collect()
    }

    fn load(&self, key: &str) -> Result<Loaded, SourceError> {
        let (_, offset, shape) = self
            .tensors
            .iter()
            .find(|t| t.0 == key)
            .ok_or(SourceError::Missing)?;
        let param = Param::borrowed(Arc::clone(&self.storage), *offset, shape.clone())
            .ok_or(SourceError::Corrupt("misaligned".into()))?;
        Ok(Loaded {
            param,
            kind: LoadKind::Borrowed,
        })
    }
}

fn borrowing_source(dropped: &Arc<AtomicBool>) -> Borrowing {
    borrowing_source_releasing(dropped, &Arc::default())
}

fn borrowing_source_releasing(
    dropped: &Arc<AtomicBool>,
    released: &Arc<Mutex<Vec<Range<usize>>>>,
) -> Borrowing {
    // fc.weight (4, 3), fc.bias (4), norm.weight (3), norm.bias (3).
    let floats: Vec<f32> = (0..12 + 4 + 3 + 3).map(|i| i as f32 * 0.25 - 1.0).collect();
    let bytes = floats.iter().flat_map(|v| v.to_le_bytes()).collect();
    Borrowing {
        storage: Arc::new(Flagged {
            bytes,
            dropped: Arc::clone(dropped),
            released: Arc::clone(released),
        }),
        tensors: vec![
            ("fc.weight", 0, vec![4, 3]),
            ("fc.bias", 48, vec![4]),
            ("norm.weight", 64, vec![3]),
            ("norm.bias", 76, vec![3]),
        ],
    }
}

#[test]
fn a_bf16_load_keeps_no_reference_to_the_checkpoint() {
    let x = Mat::from_vec(values(2 * 3, 3, 1.0), 2, 3).unwrap();
    // f32: the layers borrow the buffer, so it lives as long as they do.
    let dropped = Arc::new(AtomicBool::new(false));
    let source = borrowing_source(&dropped);
    let loader = Loader::new(&source);
    let (fc, norm) = (
        Linear::load(&loader.root().at("fc"), 3, 4, true),
        LayerNorm::load(&loader.root().at("norm"), 3, 1e-6),
    );
    loader.finish(&[]).unwrap();
    drop(source);
    assert!(
        !dropped.load(Ordering::SeqCst),
        "f32 layers borrow the buffer"
    );
    let f32_out = fc
        .apply(norm.apply(x.as_ref()).unwrap().as_ref(), Par::Seq)
        .unwrap();
    drop((fc, norm));
    assert!(dropped.load(Ordering::SeqCst));

    // bf16: the weight is packed, every other tensor copied; dropping the source frees it.
    let dropped = Arc::new(AtomicBool::new(false));
    let source = borrowing_source(&dropped);
    let loader = Loader::bf16(&source, Bf16Backend::Portable);
    assert_eq!(loader.precision(), Precision::Bf16);
    let (fc, norm) = (
        Linear::load(&loader.root().at("fc"), 3, 4, true),
        LayerNorm::load(&loader.root().at("norm"), 3, 1e-6),
    );
    let report = loader.finish(&[]).unwrap();
    assert_eq!(report.loaded(), 4);
    drop(source);
    assert!(
        dropped.load(Ordering::SeqCst),
        "a bf16 model must not hold the checkpoint"
    );
    assert_eq!(fc.precision(), Precision::Bf16);
    let (packed, backend) = fc.bf16_weight().unwrap();
    assert_eq!(
        (packed.out_features(), packed.in_features(), backend),
        (4, 3, Bf16Backend::Portable)
    );
    let bf16_out = fc
        .apply(norm.apply(x.as_ref()).unwrap().as_ref(), Par::Seq)
        .unwrap();
    for (a, b) in bf16_out.data().iter().zip(f32_out.data()) {
        assert!((a - b).abs() <= 0.02 * (1.0 + b.abs()), "{a} vs {b}");
    }
}

#[test]
fn a_bf16_load_releases_each_packed_weights_bytes_and_nothing_else() {
    for bf16 in [false, true] {
        let released = Arc::default();
        let source = borrowing_source_releasing(&Arc::new(AtomicBool::new(false)), &released);
        let loader = if bf16 {
            Loader::bf16(&source, Bf16Backend::Portable)
        } else {
            Loader::new(&source)
        };
        let _fc = Linear::load(&loader.root().at("fc"), 3, 4, true);
        let _norm = LayerNorm::load(&loader.root().at("norm"), 3, 1e-6);
        loader.finish(&[]).unwrap();
        // fc.weight is bytes 0..48; f32 layers read the buffer as they go.
        let got: Vec<(usize, usize)> = released
            .lock()
            .unwrap()
            .iter()
            .map(|r| (r.start, r.end))
            .collect();
        let want: &[(usize, usize)] = if bf16 { &[(0, 48)] } else { &[] };
        assert_eq!(got, want, "bf16 = {bf16}");
    }
}

#[test]
fn linear_load_f32_stays_f32_in_a_bf16_load() {
    let dropped = Arc::new(AtomicBool::new(false));
    let source = borrowing_source(&dropped);
    let loader = Loader::bf16(&source, Bf16Backend::Portable);
    let fc = Linear::load_f32(&loader.root().at("fc"), 3, 4, true);
    let _norm = LayerNorm::load(&loader.root().at("norm"), 3, 1e-6);
    loader.finish(&[]).unwrap();
    drop(source);
    assert_eq!(fc.precision(), Precision::F32);
    assert_eq!(fc.weight().unwrap().row(0), &[-1.0, -0.75, -0.5]);
    // Copied out of the buffer too.
    assert!(dropped.load(Ordering::SeqCst));
}

#[test]
fn an_mlp_loads_in_the_loaders_precision() {
    let shapes = vec![
        ("m.fc1.weight".to_owned(), vec![16, 8]),
        ("m.fc1.bias".to_owned(), vec![16]),
        ("m.fc2.weight".to_owned(), vec![8, 16]),
        ("m.fc2.bias".to_owned(), vec![8]),
    ];
    let weights = RandomWeights::new(&shapes, 3);
    let x = Mat::from_vec(values(5 * 8, 1, 1.0), 5, 8).unwrap();
    let run = |loader: Loader<'_>| {
        let mlp = Mlp::load(&loader.root().at("m"), 8, 16, 8);
        loader.finish(&[]).unwrap();
        let mut out = Mat::zeros(5, 8);
        mlp.forward(x.as_ref(), out.as_mut(), &mut Vec::new(), Par::Seq)
            .unwrap();
        out
    };
    let f32_out = run(Loader::new(&weights));
    for backend in backends() {
        let bf16_out = run(Loader::bf16(&weights, backend));
        assert_ne!(bf16_out, f32_out, "{backend}: the bf16 path must have run");
        for (a, b) in bf16_out.data().iter().zip(f32_out.data()) {
            assert!(
                (a - b).abs() <= 0.03 * (1.0 + b.abs()),
                "{backend}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn lazy_random_weights_equal_the_eager_ones() {
    let shapes: Vec<(String, Vec<usize>)> = vec![
        ("a.weight".into(), vec![5, 7]),
        ("a.norm.weight".into(), vec![7]),
        ("a.bias".into(), vec![5]),
        ("b.weight".into(), vec![3, 2, 2]),
        ("s".into(), vec![]),
        ("c.norm.weight".into(), vec![4]),
        ("c.weight".into(), vec![9, 4]),
    ];
    let eager = MemoryWeights::random(&shapes, 11);
    let lazy = RandomWeights::new(&shapes, 11);
    let mut keys = lazy.keys();
    keys.sort();
    let mut eager_keys = eager.keys();
    eager_keys.sort();
    assert_eq!(keys, eager_keys);
    for (key, shape) in &shapes {
        let (a, b) = (eager.get(key).unwrap(), lazy.load(key).unwrap().param);
        assert_eq!(a.shape(), b.shape(), "{key}");
        assert_eq!(a.shape(), shape.as_slice());
        assert_eq!(a.data(), b.data(), "{key}");
    }
    assert!(matches!(lazy.load("nope"), Err(SourceError::Missing)));
}

#[test]
fn precision_names_round_trip() {
    for p in [Precision::F32, Precision::Bf16] {
        assert_eq!(p.name().parse::<Precision>().unwrap(), p);
        assert_eq!(p.to_string(), p.name());
    }
    assert_eq!(Precision::default(), Precision::F32);
    assert!(
        "f16"
            .parse::<Precision>()
            .unwrap_err()
            .to_string()
            .contains("f16")
    );
}
