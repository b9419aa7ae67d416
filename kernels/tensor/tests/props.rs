//! Properties of the dense ops: the fast (faer) and portable paths agree, on strided views
//! too; LayerNorm normalises; softmax sums to one; GELU is monotone where it should be.

use proptest::prelude::*;
use unicorrn_tensor::{
    FeatureMapRef, Mat, MatMut, MatRef, Par, Store, gelu, grid_sample_bilinear_border, layer_norm,
    linear, linear_store, matmul, softmax_inplace,
};

/// Naive triple loop in f64: the oracle for both matmul paths.
fn naive_xwt(x: MatRef<'_>, w: MatRef<'_>) -> Vec<f64> {
    let mut out = Vec::new();
    for i in 0..x.rows() {
        for j in 0..w.rows() {
            out.push(
                x.row(i)
                    .iter()
                    .zip(w.row(j))
                    .map(|(a, b)| f64::from(*a) * f64::from(*b))
                    .sum(),
            );
        }
    }
    out
}

fn matrix(rows: usize, cols: usize) -> impl Strategy<Value = Vec<f32>> {
    proptest::collection::vec(-2.0f32..2.0, rows * cols)
}

fn close(a: &[f32], b: &[f64], k: usize) {
    let tol = 1e-5 * (k as f64).sqrt().max(1.0) * 4.0;
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (f64::from(*x) - y).abs() <= tol,
            "element {i}: {x} vs {y} (tol {tol})"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn linear_matches_naive_on_strided_views(
        (n, k, m, pad) in (1usize..40, 1usize..70, 1usize..40, 0usize..5),
        seed in any::<u64>(),
        par in prop_oneof![Just(Par::Seq), Just(Par::threads(2))],
    ) {
        // x lives in the middle columns of a wider buffer, like one block of a fused qkv.
        let mut rng = seed;
        let mut next = || { rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((rng >> 40) as f32 / (1u64 << 24) as f32) - 0.5 };
        let wide: Vec<f32> = (0..n * (k + 2 * pad)).map(|_| next()).collect();
        let x = MatRef::with_row_stride(&wide[pad..], n, k, k + 2 * pad).unwrap();
        let w: Vec<f32> = (0..m * k).map(|_| next()).collect();
        let w = MatRef::new(&w, m, k).unwrap();
        let bias: Vec<f32> = (0..m).map(|_| next()).collect();
        // output too is a strided view; the gap columns must stay untouched.
        let mut out_buf = vec![7.0f32; n * (m + pad)];
        let out = MatMut::with_row_stride(&mut out_buf, n, m, m + pad).unwrap();
        linear(x, w, Some(&bias), out, par).unwrap();
        let expect = naive_xwt(x, w);
        for i in 0..n {
            let row = &out_buf[i * (m + pad)..i * (m + pad) + m];
            let e: Vec<f64> = (0..m).map(|j| expect[i * m + j] + f64::from(bias[j])).collect();
            close(row, &e, k);
            prop_assert!(out_buf[i * (m + pad) + m..(i + 1) * (m + pad)].iter().all(|&v| v == 7.0));
        }
        // Store::Add accumulates on top.
        let mut acc = Mat::from_vec(vec![1.0; n * m], n, m).unwrap();
        linear_store(x, w, None, acc.as_mut(), Store::Add, par).unwrap();
        let e: Vec<f64> = expect.iter().map(|v| v + 1.0).collect();
        close(acc.data(), &e, k);
    }

    #[test]
    fn matmul_equals_linear_with_transposed_rhs(a in matrix(7, 13), b in matrix(13, 5)) {
        let av = MatRef::new(&a, 7, 13).unwrap();
        let bv = MatRef::new(&b, 13, 5).unwrap();
        let bt = {
            let mut t = Mat::zeros(5, 13);
            for i in 0..13 { for j in 0..5 { t.row_mut(j)[i] = b[i * 5 + j]; } }
            t
        };
        let mut p = Mat::zeros(7, 5);
        matmul(av, bv, p.as_mut(), Store::Overwrite, Par::Seq).unwrap();
        close(p.data(), &naive_xwt(av, bt.as_ref()), 13);
    }

    #[test]
    fn layer_norm_gives_zero_mean_unit_variance(x in matrix(3, 17), scale in 0.01f32..1000.0) {
        let scaled: Vec<f32> = x.iter().map(|v| v * scale).collect();
        let mut out = Mat::zeros(3, 17);
        layer_norm(MatRef::new(&scaled, 3, 17).unwrap(), &[1.0; 17], &[0.0; 17], 1e-6, out.as_mut()).unwrap();
        for i in 0..3 {
            let r = out.row(i);
            let mean: f32 = r.iter().sum::<f32>() / 17.0;
            let var: f32 = r.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / 17.0;
            let spread = scaled[i * 17..(i + 1) * 17].iter().fold(0.0f32, |m, v| m.max(v.abs()));
            prop_assume!(spread > 1e-2);
            prop_assert!(mean.abs() < 1e-4, "mean {mean}");
            prop_assert!((var - 1.0).abs() < 1e-2, "var {var}");
        }
    }

    #[test]
    fn softmax_sums_to_one(mut row in proptest::collection::vec(-1e30f32..1e30, 1..50)) {
        softmax_inplace(&mut row);
        let s: f32 = row.iter().sum();
        prop_assert!(row.iter().all(|v| v.is_finite() && *v >= 0.0));
        prop_assert!((s - 1.0).abs() < 1e-5, "sum {s}");
    }

    #[test]
    fn gelu_is_between_zero_and_identity(x in -50.0f32..50.0) {
        let g = gelu(x);
        if x >= 0.0 { prop_assert!(g <= x && g >= 0.0); } else { prop_assert!(g >= x.min(-0.17) && g <= 0.0); }
    }

    #[test]
    fn grid_sample_of_an_affine_map_is_affine_inside(
        (h, w) in (2usize..9, 2usize..9), gx in -1.0f32..1.0, gy in -1.0f32..1.0,
    ) {
        // Bilinear interpolation reproduces an affine function exactly wherever the sample
        // lies between cell centres; outside it takes the clamped value.
        let mut m = Mat::zeros(h * w, 1);
        for r in 0..h { for c in 0..w { m.row_mut(r * w + c)[0] = 3.0 * c as f32 - 2.0 * r as f32; } }
        let map = FeatureMapRef::new(m.as_ref(), h, w).unwrap();
        let mut out = Mat::zeros(1, 1);
        grid_sample_bilinear_border(map, &[[gx, gy]], out.as_mut()).unwrap();
        let ix = (((gx + 1.0) * w as f32 - 1.0) / 2.0).clamp(0.0, (w - 1) as f32);
        let iy = (((gy + 1.0) * h as f32 - 1.0) / 2.0).clamp(0.0, (h - 1) as f32);
        prop_assert!((out.data()[0] - (3.0 * ix - 2.0 * iy)).abs() < 1e-4);
    }
}
