//! Every backend this CPU supports against an f64 reference, within the stated bounds:
//!
//! * against the exact product of the **bf16-rounded** inputs `x̃`, `w̃` (f64):
//!   `|y − ref| ≤ (K + 2)·2⁻²⁴·(Σₖ|x̃ₖ w̃ₖ| + |b| + |out₀|) + (K + 2)·2⁻¹²⁶` — products of two
//!   bf16 values are exact in f32, so only the `K + 1` f32 additions (and the bias or the
//!   accumulated output) round, each by at most 2⁻²⁴ relative to the running sum of
//!   magnitudes; the last term covers products the hardware flushes as denormal;
//! * against the exact product of the **unrounded** f32 inputs: the bound above plus
//!   `(2·2⁻⁸ + 2⁻¹⁶)·Σₖ|xₖ wₖ|`, since each input moves by at most 2⁻⁸ relative when it
//!   is rounded to bf16;
//! * between two backends: twice the first bound.
//!
//! Backends the CPU lacks are skipped with a printed reason (and must then refuse to run).

use std::sync::Once;

use proptest::prelude::*;
#[cfg(feature = "std")]
use unicorrn_bf16_gemm::{BACKEND_ENV, linear_bf16_par};
use unicorrn_bf16_gemm::{
    Backend, Bf16Error, F32View, F32ViewMut, PackedBf16, bf16, linear_bf16, round_to_bf16,
};

/// 2⁻²⁴: the f32 unit roundoff.
const U: f64 = 1.0 / (1u64 << 24) as f64;
/// 2⁻⁸: the bf16 unit roundoff.
const UB: f64 = 1.0 / 256.0;
/// Value written to the gaps between strided rows: must survive every call.
const SENTINEL: f32 = -12345.0;

/// The backends this machine supports; the others are reported once.
fn supported() -> Vec<Backend> {
    static REPORT: Once = Once::new();
    REPORT.call_once(|| {
        for b in Backend::ALL {
            match b.check() {
                Ok(()) => println!("backend {b}: testing"),
                Err(e) => println!("backend {b}: skipped ({e})"),
            }
        }
    });
    Backend::ALL
        .into_iter()
        .filter(|b| b.is_supported())
        .collect()
}

/// One product: `out (rows, n) (+)= x (rows, k) · W (n, k)ᵀ + b`, strided.
#[derive(Clone, Debug)]
struct Case {
    rows: usize,
    k: usize,
    n: usize,
    x_stride: usize,
    out_stride: usize,
    x: Vec<f32>,
    w: Vec<f32>,
    bias: Option<Vec<f32>>,
    out0: Vec<f32>,
    accumulate: bool,
}

impl Case {
    fn packed(&self) -> PackedBf16 {
        PackedBf16::from_f32(&self.w, self.n, self.k).expect("weight")
    }

    /// The output buffer after one call (gaps between rows hold [`SENTINEL`]).
    fn run(&self, w: &PackedBf16, backend: Backend, threads: usize) -> Vec<f32> {
        let mut out = self.initial_out();
        let x = F32View::with_row_stride(&self.x, self.rows, self.k, self.x_stride).expect("x");
        let o =
            F32ViewMut::with_row_stride(&mut out, self.rows, self.n, self.out_stride).expect("out");
        let (bias, accumulate) = (self.bias.as_deref(), self.accumulate);
        match threads {
            1 => linear_bf16(x, w, bias, o, accumulate, backend),
            #[cfg(feature = "std")]
            _ => linear_bf16_par(x, w, bias, o, accumulate, backend, threads),
            // Without `std` there is only the one-thread call.
            #[cfg(not(feature = "std"))]
            _ => linear_bf16(x, w, bias, o, accumulate, backend),
        }
        .expect("linear_bf16");
        out
    }

    fn initial_out(&self) -> Vec<f32> {
        let len = if self.rows == 0 {
            0
        } else {
            (self.rows - 1) * self.out_stride + self.n
        };
        let mut out = vec![SENTINEL; len];
        for i in 0..self.rows {
            out[i * self.out_stride..][..self.n]
                .copy_from_slice(&self.out0[i * self.n..][..self.n]);
        }
        out
    }

    /// `(value, Σ|x w| + |b| + |out₀|, Σ|x w|)` in f64 for output `(i, j)`, with `x` and
    /// `w` (row-major `(n, k)`) as given.
    fn reference(&self, x: &[f32], w: &[f32], i: usize, j: usize) -> (f64, f64, f64) {
        let (mut sum, mut mag) = (0.0f64, 0.0f64);
        for t in 0..self.k {
            let p = f64::from(x[i * self.x_stride + t]) * f64::from(w[j * self.k + t]);
            sum += p;
            mag += p.abs();
        }
        let products = mag;
        if let Some(b) = &self.bias {
            sum += f64::from(b[j]);
            mag += f64::from(b[j]).abs();
        }
        if self.accumulate {
            let o = f64::from(self.out0[i * self.n + j]);
            sum += o;
            mag += o.abs();
        }
        (sum, mag, products)
    }

    fn rounded_x(&self) -> Vec<f32> {
        self.x.iter().map(|&v| round_to_bf16(v).to_f32()).collect()
    }

    /// The first-bound slack for a sum of magnitude `mag`.
    fn bound(&self, mag: f64) -> f64 {
        let terms = self.k as f64 + 2.0;
        terms * U * mag + terms * f64::from(f32::MIN_POSITIVE)
    }

    /// Checks `out` against the rounded-input reference and the unrounded one, and that
    /// the row gaps are untouched.
    fn check(&self, out: &[f32], w: &PackedBf16, label: &str) -> Result<(), TestCaseError> {
        let (xr, wr) = (self.rounded_x(), w.to_f32());
        for i in 0..self.rows {
            for j in 0..self.n {
                let got = f64::from(out[i * self.out_stride + j]);
                let (want, mag, _) = self.reference(&xr, &wr, i, j);
                let bound = self.bound(mag);
                prop_assert!(
                    (got - want).abs() <= bound,
                    "{label}: ({i}, {j}) = {got}, rounded-input reference {want}, bound {bound:e}"
                );
                let (exact, _, products) = self.reference(&self.x, &self.w, i, j);
                let bound2 = bound + (2.0 * UB + UB * UB) * products;
                prop_assert!(
                    (got - exact).abs() <= bound2,
                    "{label}: ({i}, {j}) = {got}, f32-input reference {exact}, bound {bound2:e}"
                );
            }
            if i + 1 < self.rows {
                for &gap in &out[i * self.out_stride + self.n..(i + 1) * self.out_stride] {
                    prop_assert!(
                        gap.to_bits() == SENTINEL.to_bits(),
                        "{label}: row gap overwritten"
                    );
                }
            }
        }
        Ok(())
    }
}

/// A case with the given shape; values `v·2^e` with `v ∈ [-1, 1)` and `e ∈ [-8, 8]`.
fn case(
    rows: core::ops::RangeInclusive<usize>,
    k: core::ops::RangeInclusive<usize>,
    n: core::ops::RangeInclusive<usize>,
) -> impl Strategy<Value = Case> {
    (
        rows,
        k,
        n,
        0usize..4,
        0usize..4,
        any::<bool>(),
        any::<bool>(),
        -8i32..=8,
    )
        .prop_flat_map(|(rows, k, n, xs, os, accumulate, has_bias, e)| {
            let scale = 2f32.powi(e);
            let x_stride = k + xs;
            let out_stride = n + os;
            let x_len = if rows == 0 {
                0
            } else {
                (rows - 1) * x_stride + k
            };
            let values = move |len| {
                prop::collection::vec(-1.0f32..1.0, len)
                    .prop_map(move |v| v.into_iter().map(|x| x * scale).collect::<Vec<_>>())
            };
            (
                values(x_len),
                values(n * k),
                values(n).prop_map(move |b| has_bias.then_some(b)),
                values(rows * n),
            )
                .prop_map(move |(x, w, bias, out0)| Case {
                    rows,
                    k,
                    n,
                    x_stride,
                    out_stride,
                    x,
                    w,
                    bias,
                    out0,
                    accumulate,
                })
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Each backend against the f64 product of the rounded inputs and of the f32 inputs.
    #[test]
    fn each_backend_is_within_the_bf16_bound(c in case(0..=70, 0..=100, 0..=70)) {
        let w = c.packed();
        for backend in supported() {
            let out = c.run(&w, backend, 1);
            c.check(&out, &w, backend.name())?;
        }
    }

    /// Any two backends agree within twice the rounded-input bound.
    #[test]
    fn backends_agree(c in case(1..=50, 1..=130, 1..=50)) {
        let w = c.packed();
        let backends = supported();
        let outs: Vec<Vec<f32>> = backends.iter().map(|&b| c.run(&w, b, 1)).collect();
        let (xr, wr) = (c.rounded_x(), w.to_f32());
        for (a, out_a) in backends.iter().zip(&outs) {
            for (b, out_b) in backends.iter().zip(&outs) {
                for i in 0..c.rows {
                    for j in 0..c.n {
                        let idx = i * c.out_stride + j;
                        let (_, mag, _) = c.reference(&xr, &wr, i, j);
                        let diff = (f64::from(out_a[idx]) - f64::from(out_b[idx])).abs();
                        prop_assert!(
                            diff <= 2.0 * c.bound(mag),
                            "{a} vs {b} at ({i}, {j}): {} vs {}", out_a[idx], out_b[idx]
                        );
                    }
                }
            }
        }
    }

    /// Small integers are exact in bf16 and their sums exact in f32: every backend then
    /// returns the reference exactly (a layout or indexing slip cannot hide in rounding).
    #[test]
    fn small_integers_are_exact(
        rows in 1usize..=40,
        k in 1usize..=300,
        n in 1usize..=40,
        seed in any::<u64>(),
        accumulate in any::<bool>(),
    ) {
        let mut state = seed | 1;
        let mut int = |range: u64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % (2 * range + 1)) as f32 - range as f32
        };
        let c = Case {
            rows,
            k,
            n,
            x_stride: k,
            out_stride: n,
            x: (0..rows * k).map(|_| int(4)).collect(),
            w: (0..n * k).map(|_| int(4)).collect(),
            bias: Some((0..n).map(|_| int(100)).collect()),
            out0: (0..rows * n).map(|_| int(100)).collect(),
            accumulate,
        };
        let w = c.packed();
        for backend in supported() {
            let out = c.run(&w, backend, 1);
            for i in 0..rows {
                for j in 0..n {
                    let (want, _, _) = c.reference(&c.x, &c.w, i, j);
                    prop_assert_eq!(f64::from(out[i * n + j]), want, "{} at ({}, {})", backend, i, j);
                }
            }
        }
    }
}

/// A deterministic case of the given shape (values in `[-1, 1)`).
fn fixed_case(rows: usize, k: usize, n: usize, accumulate: bool, bias: bool, gap: usize) -> Case {
    let mut state = (rows * 7919 + k * 104_729 + n * 1_299_709) as u64 | 1;
    let mut next = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    };
    let x_stride = k + gap;
    let x_len = if rows == 0 {
        0
    } else {
        (rows - 1) * x_stride + k
    };
    Case {
        rows,
        k,
        n,
        x_stride,
        out_stride: n + gap,
        x: (0..x_len).map(|_| next()).collect(),
        w: (0..n * k).map(|_| next()).collect(),
        bias: bias.then(|| (0..n).map(|_| next()).collect()),
        out0: (0..rows * n).map(|_| next()).collect(),
        accumulate,
    }
}

/// Shapes around the tile sizes (16 rows, 32 k, 16 and 32 columns): odd k, 1 × 1, edges on
/// every side, k = 0 (the bias alone), and every bias / accumulate combination.
#[test]
fn odd_shapes_on_every_backend() {
    let shapes = [
        (1, 1, 1),
        (1, 2, 1),
        (3, 1, 17),
        (2, 3, 2),
        (16, 32, 16),
        (17, 33, 15),
        (31, 31, 31),
        (32, 32, 32),
        (33, 63, 33),
        (32, 64, 64),
        (64, 64, 64),
        (65, 97, 95),
        (100, 300, 200),
        (4, 0, 5),
        (1, 0, 3),
        // Around the AVX2 blocking: 6-row tiles, 16-column panels, 256-k slices, 192-row
        // chunks.
        (1, 300, 33),
        (5, 256, 16),
        (6, 257, 16),
        (7, 255, 17),
        (13, 512, 47),
        (193, 513, 18),
    ];
    for &(rows, k, n) in &shapes {
        for (accumulate, bias) in [(false, false), (false, true), (true, false), (true, true)] {
            for gap in [0, 3] {
                let c = fixed_case(rows, k, n, accumulate, bias, gap);
                let w = c.packed();
                for backend in supported() {
                    let label =
                        format!("{backend} {rows}×{k}→{n} acc={accumulate} bias={bias} gap={gap}");
                    c.check(&c.run(&w, backend, 1), &w, &label).expect(&label);
                }
            }
        }
    }
}

/// Empty products: no rows or no output features write nothing and succeed.
#[test]
fn empty_shapes_are_no_ops() {
    for backend in supported() {
        for (rows, k, n) in [(0, 5, 3), (4, 5, 0), (0, 0, 0)] {
            let c = fixed_case(rows, k, n, false, true, 0);
            let w = c.packed();
            let out = c.run(&w, backend, 1);
            assert_eq!(out, c.initial_out(), "{backend} {rows}×{k}→{n}");
            assert_eq!(c.run(&w, backend, 2), c.initial_out());
        }
    }
}

/// More rows than one packed chunk of `x` (k = 4096 gives 64-row chunks on the AVX-512
/// backends, 16 k-slices on AVX2), and more than one AVX2 chunk (192 rows, several slices),
/// so chunk boundaries and the reuse of the packing buffers are exercised.
#[test]
fn several_chunks_of_rows() {
    for (rows, k, n) in [(150, 4096, 48), (401, 777, 40)] {
        let c = fixed_case(rows, k, n, true, true, 1);
        let w = c.packed();
        for backend in supported() {
            let result = c.check(&c.run(&w, backend, 1), &w, backend.name());
            assert!(result.is_ok(), "{backend} {rows}×{k}→{n}: {result:?}");
        }
    }
}

/// The thread split (rows, and columns when rows are few) gives bit for bit the
/// one-thread result.
#[test]
fn threads_do_not_change_the_result() {
    for (rows, k, n) in [
        (256, 256, 128),
        (200, 200, 200),
        (40, 512, 512),
        (20, 600, 700),
        (450, 300, 100),
    ] {
        for (accumulate, bias) in [(false, true), (true, true), (true, false)] {
            let c = fixed_case(rows, k, n, accumulate, bias, 2);
            let w = c.packed();
            for backend in supported() {
                let one = c.run(&w, backend, 1);
                c.check(&one, &w, backend.name()).expect("one thread");
                for threads in [2, 3] {
                    let many = c.run(&w, backend, threads);
                    assert!(
                        one.iter()
                            .zip(&many)
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{backend} {rows}×{k}→{n} on {threads} threads differs"
                    );
                }
            }
        }
    }
}

/// Bad shapes are named errors, before anything is computed.
#[test]
fn shape_errors_are_named() {
    let w = PackedBf16::from_f32(&[0.5; 12], 3, 4).expect("weight");
    let x = [1.0f32; 8];
    let mut out = [7.0f32; 6];
    let backend = Backend::Portable;
    let xv = |cols| F32View::new(&x[..2 * cols], 2, cols).expect("x");
    // `x` with `x_cols` columns into `out` viewed as `rows × cols`.
    let linear = |x_cols, bias: Option<&[f32]>, out: &mut [f32], rows, cols| {
        let out = F32ViewMut::new(out, rows, cols).expect("o");
        linear_bf16(xv(x_cols), &w, bias, out, false, backend)
    };
    let err = linear(3, None, &mut out, 2, 3);
    assert!(
        matches!(
            err,
            Err(Bf16Error::Dim {
                tensor: "x",
                expected: 4,
                actual: 3,
                ..
            })
        ),
        "{err:?}"
    );
    let err = linear(4, None, &mut out[..3], 1, 3);
    assert!(
        matches!(
            err,
            Err(Bf16Error::Dim {
                tensor: "output",
                dim: "rows",
                ..
            })
        ),
        "{err:?}"
    );
    let err = linear(4, None, &mut out[..4], 2, 2);
    assert!(
        matches!(
            err,
            Err(Bf16Error::Dim {
                tensor: "output",
                ..
            })
        ),
        "{err:?}"
    );
    let err = linear(4, Some(&[1.0; 2]), &mut out, 2, 3);
    assert!(
        matches!(err, Err(Bf16Error::Dim { tensor: "bias", .. })),
        "{err:?}"
    );
    #[cfg(feature = "std")]
    {
        let err = linear_bf16_par(
            xv(4),
            &w,
            None,
            F32ViewMut::new(&mut out, 2, 3).expect("o"),
            false,
            backend,
            0,
        );
        assert!(
            matches!(
                err,
                Err(Bf16Error::Invalid {
                    param: "threads",
                    ..
                })
            ),
            "{err:?}"
        );
    }
    assert_eq!(out, [7.0; 6], "nothing written on error");

    assert!(matches!(
        F32View::new(&x, 3, 3),
        Err(Bf16Error::Length {
            expected: 9,
            actual: 8,
            ..
        })
    ));
    assert!(matches!(
        F32View::with_row_stride(&x, 2, 4, 3),
        Err(Bf16Error::Stride {
            stride: 3,
            cols: 4,
            ..
        })
    ));
    assert!(matches!(
        F32View::with_row_stride(&x, 2, 3, 6),
        Err(Bf16Error::Length { expected: 9, .. })
    ));
    assert!(
        F32View::with_row_stride(&x, 1, 8, 0).is_ok(),
        "one row needs no stride"
    );
    assert!(matches!(
        F32View::new(&x, usize::MAX, 2),
        Err(Bf16Error::Overflow { .. })
    ));
    assert!(matches!(
        PackedBf16::from_f32(&[0.0; 5], 2, 3),
        Err(Bf16Error::Length {
            tensor: "weight",
            ..
        })
    ));
    assert!(matches!(
        PackedBf16::from_bf16_le_bytes(&[0; 11], 2, 3),
        Err(Bf16Error::Length {
            tensor: "weight",
            ..
        })
    ));
    assert!(matches!(
        PackedBf16::from_f32(&[], usize::MAX, 2),
        Err(Bf16Error::Overflow { .. })
    ));
}

/// A backend the CPU lacks is refused with [`Bf16Error::Unsupported`], and nothing is
/// computed (so no instruction of it runs). On a CPU with every backend there is nothing to
/// refuse; the selection logic for missing features is unit-tested in `src/backend.rs`.
#[test]
fn unsupported_backends_are_refused() {
    let c = fixed_case(3, 5, 4, false, true, 0);
    let w = c.packed();
    for backend in Backend::ALL {
        let mut out = c.initial_out();
        let x = F32View::new(&c.x, c.rows, c.k).expect("x");
        let result = linear_bf16(
            x,
            &w,
            c.bias.as_deref(),
            F32ViewMut::new(&mut out, c.rows, c.n).expect("out"),
            false,
            backend,
        );
        match backend.check() {
            Ok(()) => assert!(result.is_ok()),
            Err(e) => {
                println!("{backend} refused as expected: {e}");
                assert!(
                    matches!(result, Err(Bf16Error::Unsupported { backend: b, .. }) if b == backend)
                );
                assert_eq!(out, c.initial_out(), "{backend}: output touched");
                assert_eq!(Backend::from_override(Some(backend.name())), Err(e));
            }
        }
    }
    assert!(
        Backend::Portable.is_supported(),
        "the fallback runs everywhere"
    );
    assert!(supported().contains(&Backend::detect()));
}

/// Detection follows the CPU: AVX2 runs exactly where CPUID (and the OS) report AVX2 and
/// FMA, and [`Backend::detect`] takes it over the portable fallback when there is no
/// AVX-512 backend.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[test]
fn avx2_is_detected_where_the_cpu_has_it() {
    let has = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
    assert_eq!(Backend::Avx2.is_supported(), has);
    let best = Backend::ALL
        .into_iter()
        .find(|b| b.is_supported())
        .expect("portable");
    assert_eq!(
        Backend::detect(),
        best,
        "the first supported, fastest first"
    );
    if has && !Backend::Amx.is_supported() && !Backend::Avx512Bf16.is_supported() {
        assert_eq!(Backend::detect(), Backend::Avx2);
    }
}

/// The three ways to build a packed weight agree, and it reads back as the rounded `W`.
#[test]
fn packed_weight_round_trips() {
    let c = fixed_case(1, 37, 21, false, false, 0);
    let from_f32 = c.packed();
    let rounded: Vec<bf16> = c.w.iter().map(|&v| round_to_bf16(v)).collect();
    let bytes: Vec<u8> = rounded
        .iter()
        .flat_map(|v| v.to_bits().to_le_bytes())
        .collect();
    assert_eq!(
        PackedBf16::from_bf16(&rounded, 21, 37).expect("bf16"),
        from_f32
    );
    assert_eq!(
        PackedBf16::from_bf16_le_bytes(&bytes, 21, 37).expect("bytes"),
        from_f32
    );
    let back = from_f32.to_f32();
    for (i, (&r, &b)) in rounded.iter().zip(&back).enumerate() {
        assert_eq!(r.to_f32(), b);
        assert_eq!(from_f32.get(i / 37, i % 37), Some(r));
    }
    assert_eq!(from_f32.get(21, 0), None);
    assert_eq!(from_f32.get(0, 37), None);
    assert_eq!((from_f32.out_features(), from_f32.in_features()), (21, 37));
    assert_eq!(from_f32.packed_bytes(), 32 * 64 * 2, "padded to 32 × 64");
}

/// Child half of the environment-override tests: checks [`Backend::selected`] against
/// `UNICORRN_BF16_EXPECT` (ignored unless the parent runs it with that variable set).
#[cfg(feature = "std")]
#[test]
#[ignore = "run by env_override_selects_the_backend with UNICORRN_BF16_EXPECT set"]
fn child_selected_backend() {
    let Ok(expected) = std::env::var("UNICORRN_BF16_EXPECT") else {
        return;
    };
    let got = match Backend::selected() {
        Ok(b) => b.name().to_string(),
        Err(Bf16Error::UnknownBackend { .. }) => "unknown".to_string(),
        Err(Bf16Error::Unsupported { .. }) => "unsupported".to_string(),
        Err(e) => format!("{e}"),
    };
    assert_eq!(got, expected);
}

/// `UNICORRN_BF16_BACKEND` forces each backend (the portable fallback included), refuses
/// an unknown name, and refuses a backend the CPU lacks; unset or `auto` detects.
#[cfg(feature = "std")]
#[test]
fn env_override_selects_the_backend() {
    let mut cases: Vec<(&str, String)> = vec![
        ("portable", "portable".into()),
        ("PORTABLE", "portable".into()),
        ("auto", Backend::detect().name().into()),
        ("", Backend::detect().name().into()),
        ("avx3", "unknown".into()),
    ];
    for b in [Backend::Amx, Backend::Avx512Bf16, Backend::Avx2] {
        let expect = if b.is_supported() {
            b.name()
        } else {
            "unsupported"
        };
        cases.push((b.name(), expect.into()));
    }
    let exe = std::env::current_exe().expect("test binary");
    for (value, expect) in cases {
        let output = std::process::Command::new(&exe)
            .args([
                "--exact",
                "child_selected_backend",
                "--ignored",
                "--test-threads=1",
            ])
            .env(BACKEND_ENV, value)
            .env("UNICORRN_BF16_EXPECT", &expect)
            .output()
            .expect("spawn the test binary");
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(
            output.status.success() && stdout.contains("1 passed"),
            "{BACKEND_ENV}={value:?} should select {expect}:\n{stdout}\n{}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
}

/// Without `std` there is no detection: only the portable backend runs, the others are
/// refused (`cargo test -p unicorrn-bf16-gemm --no-default-features` checks this on any CPU,
/// AMX ones included).
#[cfg(not(feature = "std"))]
#[test]
fn without_std_only_the_portable_backend_runs() {
    assert_eq!(Backend::detect(), Backend::Portable);
    assert_eq!(Backend::selected(), Ok(Backend::Portable));
    for backend in [Backend::Amx, Backend::Avx512Bf16, Backend::Avx2] {
        assert!(matches!(
            backend.check(),
            Err(Bf16Error::Unsupported { backend: b, .. }) if b == backend
        ));
    }
}
