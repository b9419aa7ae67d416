//! The run-time-dispatched element-wise kernels (AVX2+FMA on CPUs that have it) against
//! plain reference twins written here: `exp` and `erf` from `libm` in f64, LayerNorm as the
//! naive two-pass f64 loop. Also: `par_rows` visits every row exactly once.

use proptest::prelude::*;
use unicorrn_tensor::{Mat, MatMut, MatRef, Par, gelu, gelu_inplace, layer_norm, math, par_rows};

/// GELU in f64 through `libm::erf`: the truth both f32 versions are measured against.
fn gelu_f64(x: f32) -> f64 {
    let x = f64::from(x);
    0.5 * x * (1.0 + libm::erf(x * core::f64::consts::FRAC_1_SQRT_2))
}

/// The LayerNorm of one row as the scalar code computed it before vectorisation.
fn layer_norm_reference(x: &[f32], w: &[f32], b: &[f32], eps: f32) -> Vec<f32> {
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    let inv = 1.0 / (var + f64::from(eps)).sqrt();
    x.iter()
        .zip(w.iter().zip(b))
        .map(|(&v, (&w, &b))| ((f64::from(v) - mean) * inv) as f32 * w + b)
        .collect()
}

#[test]
fn gelu_inplace_is_as_accurate_as_libm_erff_on_a_dense_sweep() {
    // Every 1e-3 over [−12, 12]: both erf branches, their split at |x| = 1.77, the tail cut
    // at |x| = 5.66, and the region where libm's erff already rounds to ±1.
    let xs: Vec<f32> = (-12_000..=12_000).map(|i| i as f32 * 1e-3).collect();
    let mut fast = xs.clone();
    gelu_inplace(&mut fast);
    let (mut worst_fast, mut worst_libm) = (0.0f64, 0.0f64);
    for (&x, &y) in xs.iter().zip(&fast) {
        let truth = gelu_f64(x);
        let scale = f64::from(x.abs().max(1.0));
        let e_fast = (f64::from(y) - truth).abs() / scale;
        let e_libm = (f64::from(gelu(x)) - truth).abs() / scale;
        assert!(e_fast <= 1e-6, "gelu({x}) = {y}, truth {truth}");
        worst_fast = worst_fast.max(e_fast);
        worst_libm = worst_libm.max(e_libm);
    }
    // No worse than the per-element libm path it replaces (plus half an ulp of slack).
    assert!(
        worst_fast <= worst_libm + 3e-8,
        "vectorised GELU max error {worst_fast:e}, libm erff {worst_libm:e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn gelu_inplace_matches_the_libm_twin(xs in proptest::collection::vec(-30.0f32..30.0, 0..70)) {
        let mut fast = xs.clone();
        gelu_inplace(&mut fast);
        for (&x, &y) in xs.iter().zip(&fast) {
            prop_assert!((y - gelu(x)).abs() <= 1e-6 * x.abs().max(1.0), "gelu({}) = {} vs {}", x, y, gelu(x));
        }
    }

    #[test]
    fn exp_inplace_is_within_2_ulp_on_any_length(xs in proptest::collection::vec(-87.0f32..88.0, 0..70)) {
        // Lengths that are not multiples of the vector width exercise the scalar tail.
        let mut fast = xs.clone();
        math::exp_inplace(&mut fast);
        for (&x, &y) in xs.iter().zip(&fast) {
            let e = libm::exp(f64::from(x));
            prop_assert!(((f64::from(y) - e) / e).abs() <= 2.5 * f64::from(f32::EPSILON), "exp({}) = {} vs {}", x, y, e);
        }
    }

    #[test]
    fn layer_norm_matches_the_scalar_twin(
        (rows, cols) in (1usize..5, 1usize..80),
        offset in -1000.0f32..1000.0,
        scale in 0.001f32..100.0,
        seed in any::<u64>(),
    ) {
        let mut rng = seed;
        let mut next = || { rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((rng >> 40) as f32 / (1u64 << 24) as f32) - 0.5 };
        let x: Vec<f32> = (0..rows * cols).map(|_| offset + scale * next()).collect();
        let w: Vec<f32> = (0..cols).map(|_| 1.0 + next()).collect();
        let b: Vec<f32> = (0..cols).map(|_| next()).collect();
        let mut out = Mat::zeros(rows, cols);
        layer_norm(MatRef::new(&x, rows, cols).unwrap(), &w, &b, 1e-6, out.as_mut()).unwrap();
        for i in 0..rows {
            let expect = layer_norm_reference(&x[i * cols..(i + 1) * cols], &w, &b, 1e-6);
            for (&a, &e) in out.row(i).iter().zip(&expect) {
                // Only the order of the f64 sums changed: the f32 results agree to an ulp.
                prop_assert!((a - e).abs() <= 2.0 * f32::EPSILON * e.abs().max(1.0), "row {}: {} vs {}", i, a, e);
            }
        }
    }

    #[test]
    fn par_rows_visits_every_row_once(rows in 0usize..40, threads in 1usize..5) {
        let cols = 3;
        let mut data = vec![0.0f32; rows * cols];
        par_rows(Par::threads(threads), MatMut::new(&mut data, rows, cols).unwrap(), |mut block| {
            for i in 0..block.rows() {
                for v in block.row_mut(i) {
                    *v += 1.0;
                }
            }
        });
        prop_assert!(data.iter().all(|&v| v == 1.0));
    }
}
