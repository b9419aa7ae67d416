//! Properties of the Jacobi SVD, the pseudo-inverse and the position encoding.
//!
//! Matrices are small and of random shape (tall, square and wide), and a share of them is made
//! rank-deficient on purpose: a zero column, a duplicated column or row, a column scaled by a
//! power of two, or an integer product of lower inner dimension (all exact in f32).

use proptest::prelude::*;
use unicorrn_abspe::{
    BijectivePosEncoding, Svd, TORCH_PINVERSE_RCOND, pseudo_inverse, pseudo_inverse_with_rcond,
};
use unicorrn_tensor::{Mat, MatRef};

/// A random `m × n` matrix, possibly made rank-deficient.
#[derive(Debug, Clone)]
struct Case {
    m: usize,
    n: usize,
    data: Vec<f32>,
}

fn matrix() -> impl Strategy<Value = Case> {
    (1usize..=10, 1usize..=8)
        .prop_flat_map(|(m, n)| {
            (
                Just(m),
                Just(n),
                prop::collection::vec(-2.0f32..2.0, m * n),
                prop::collection::vec(-3i8..=3, (m + n) * 8),
                0u8..6,
                any::<prop::sample::Index>(),
                any::<prop::sample::Index>(),
            )
        })
        .prop_map(|(m, n, mut data, ints, defect, a, b)| {
            let (i, j) = (a.index(n), b.index(n));
            let (r1, r2) = (a.index(m), b.index(m));
            match defect {
                1 => (0..m).for_each(|r| data[r * n + i] = 0.0),
                2 => (0..m).for_each(|r| data[r * n + i] = data[r * n + j]),
                3 => (0..m).for_each(|r| data[r * n + i] = -4.0 * data[r * n + j]),
                4 => (0..n).for_each(|c| data[r1 * n + c] = data[r2 * n + c]),
                5 => {
                    // B (m × k) · C (k × n) with small integers: exact, rank ≤ k < min(m, n).
                    let k = 1.max(m.min(n).saturating_sub(1));
                    let bm = |r: usize, t: usize| f32::from(ints[r * 8 + t]);
                    let cm = |t: usize, c: usize| f32::from(ints[(m + c) * 8 + t]);
                    for r in 0..m {
                        for c in 0..n {
                            data[r * n + c] = (0..k).map(|t| bm(r, t) * cm(t, c)).sum();
                        }
                    }
                }
                _ => {}
            }
            Case { m, n, data }
        })
}

fn widen(a: &[f32]) -> Vec<f64> {
    a.iter().map(|&x| f64::from(x)).collect()
}

/// `a (m × k) · b (k × n)` in f64.
fn mul(a: &[f64], b: &[f64], m: usize, k: usize, n: usize) -> Vec<f64> {
    let mut out = vec![0.0; m * n];
    for i in 0..m {
        for j in 0..n {
            out[i * n + j] = (0..k).map(|t| a[i * k + t] * b[t * n + j]).sum();
        }
    }
    out
}

fn transpose(a: &[f64], m: usize, n: usize) -> Vec<f64> {
    let mut out = vec![0.0; m * n];
    for i in 0..m {
        for j in 0..n {
            out[j * m + i] = a[i * n + j];
        }
    }
    out
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The f32-resolution cutoff below which a singular value of an f32 matrix is rounding noise.
fn f32_rcond(m: usize, n: usize) -> f64 {
    m.max(n) as f64 * f64::from(f32::EPSILON)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// `U diag(s) Vᵀ = A` with orthonormal `U`, `V` and sorted non-negative `s`.
    #[test]
    fn svd_reconstructs_with_orthonormal_factors(case in matrix()) {
        let Case { m, n, data } = case;
        let a = widen(&data);
        let svd = Svd::new(&a, m, n).unwrap();
        let r = m.min(n);
        let s = svd.singular_values();
        prop_assert_eq!(s.len(), r);
        prop_assert!(s.windows(2).all(|w| w[0] >= w[1]) && s[r - 1] >= 0.0);
        let mut us = svd.u().to_vec();
        for i in 0..m {
            for j in 0..r {
                us[i * r + j] *= s[j];
            }
        }
        let back = mul(&us, &transpose(svd.v(), n, r), m, r, n);
        let tol = 16.0 * (m * n) as f64 * f64::EPSILON * s[0].max(f64::MIN_POSITIVE);
        prop_assert!(max_abs_diff(&back, &a) <= tol, "reconstruction off by {}", max_abs_diff(&back, &a));
        let eye = |k: usize| -> Vec<f64> {
            (0..k * k).map(|i| if i / k == i % k { 1.0 } else { 0.0 }).collect()
        };
        let utu = mul(&transpose(svd.u(), m, r), svd.u(), r, m, r);
        let vtv = mul(&transpose(svd.v(), n, r), svd.v(), r, n, r);
        let orth_tol = 64.0 * (m + n) as f64 * f64::EPSILON;
        prop_assert!(max_abs_diff(&utu, &eye(r)) <= orth_tol, "UᵀU off by {}", max_abs_diff(&utu, &eye(r)));
        prop_assert!(max_abs_diff(&vtv, &eye(r)) <= orth_tol, "VᵀV off by {}", max_abs_diff(&vtv, &eye(r)));
    }

    /// The four Moore–Penrose identities, for the f32 `A⁺` at the f32-resolution cutoff,
    /// with a tolerance that grows with the condition number of the kept part of `A`.
    #[test]
    fn moore_penrose_identities(case in matrix()) {
        let Case { m, n, data } = case;
        let rcond = f32_rcond(m, n);
        let pinv = pseudo_inverse_with_rcond(MatRef::new(&data, m, n).unwrap(), rcond).unwrap();
        prop_assert_eq!((pinv.rows(), pinv.cols()), (n, m));
        let svd = Svd::new(&widen(&data), m, n).unwrap();
        let s = svd.singular_values();
        let rank = svd.rank(rcond);
        let (a, p) = (widen(&data), widen(pinv.data()));
        if rank == 0 {
            prop_assert!(p.iter().all(|&x| x == 0.0));
            return Ok(());
        }
        let (smax, smin) = (s[0], s[rank - 1]);
        let kappa = smax / smin;
        // A⁺ is exact up to its f32 rounding (relative ε₃₂ per element) and the f64 SVD.
        let tol = 8.0 * (m + n) as f64 * f64::from(f32::EPSILON) * kappa;
        let ap = mul(&a, &p, m, n, m);
        let pa = mul(&p, &a, n, m, n);
        let apa = mul(&ap, &a, m, m, n);
        let pap = mul(&pa, &p, n, n, m);
        prop_assert!(max_abs_diff(&apa, &a) <= tol * smax, "A A⁺ A − A = {}", max_abs_diff(&apa, &a));
        prop_assert!(max_abs_diff(&pap, &p) <= tol / smin, "A⁺ A A⁺ − A⁺ = {}", max_abs_diff(&pap, &p));
        prop_assert!(max_abs_diff(&ap, &transpose(&ap, m, m)) <= tol, "A A⁺ not symmetric");
        prop_assert!(max_abs_diff(&pa, &transpose(&pa, n, n)) <= tol, "A⁺ A not symmetric");
    }

    /// `(A⁺)⁺ = A` for well-conditioned full-rank matrices.
    #[test]
    fn pinv_of_pinv_is_the_matrix(m in 1usize..=10, n in 1usize..=8, seed in prop::collection::vec(-2.0f32..2.0, 80)) {
        let data: Vec<f32> = seed[..m * n].to_vec();
        let svd = Svd::new(&widen(&data), m, n).unwrap();
        let s = svd.singular_values();
        let kappa = s[0] / s[s.len() - 1];
        prop_assume!(kappa < 1e3);
        let a = MatRef::new(&data, m, n).unwrap();
        let twice = pseudo_inverse(pseudo_inverse(a).unwrap().as_ref()).unwrap();
        prop_assert_eq!((twice.rows(), twice.cols()), (m, n));
        let tol = 8.0 * (m + n) as f64 * f64::from(f32::EPSILON) * kappa * kappa * s[0];
        prop_assert!(max_abs_diff(&widen(twice.data()), &widen(&data)) <= tol);
    }

    /// The pseudo-inverse of a rectangular diagonal matrix inverts the non-zero entries.
    #[test]
    fn pinv_of_diagonal(m in 1usize..=8, n in 1usize..=8, diag in prop::collection::vec(prop_oneof![Just(0.0f32), 0.1f32..10.0, -10.0f32..-0.1], 8)) {
        let mut data = vec![0.0f32; m * n];
        for (i, &d) in diag.iter().enumerate().take(m.min(n)) {
            data[i * n + i] = d;
        }
        let p = pseudo_inverse(MatRef::new(&data, m, n).unwrap()).unwrap();
        for (i, &d) in diag.iter().enumerate().take(n) {
            for j in 0..m {
                let want = if i == j && d != 0.0 { 1.0 / d } else { 0.0 };
                let got = p.row(i)[j];
                prop_assert!((got - want).abs() <= 4.0 * f32::EPSILON * want.abs(), "({}, {}): {} vs {}", i, j, got, want);
            }
        }
    }

    /// Our f64 pseudo-inverse and singular values agree with faer's thin SVD.
    #[test]
    fn agrees_with_faer(m in 1usize..=10, n in 1usize..=8, seed in prop::collection::vec(-2.0f32..2.0, 80)) {
        let data: Vec<f32> = seed[..m * n].to_vec();
        let a = widen(&data);
        let ours = Svd::new(&a, m, n).unwrap();
        let s = ours.singular_values();
        let kappa = s[0] / s[s.len() - 1];
        prop_assume!(kappa < 1e6);
        let fa = faer::Mat::<f64>::from_fn(m, n, |i, j| a[i * n + j]);
        let theirs = fa.thin_svd().unwrap();
        let fs = theirs.S().column_vector();
        for (j, &sj) in s.iter().enumerate() {
            prop_assert!((sj - fs[j]).abs() <= 64.0 * f64::EPSILON * (m + n) as f64 * s[0]);
        }
        let fp = theirs.pseudoinverse();
        let ours_p = ours.pseudo_inverse(TORCH_PINVERSE_RCOND).unwrap();
        let tol = 64.0 * f64::EPSILON * (m + n) as f64 * kappa / s[s.len() - 1];
        for i in 0..n {
            for j in 0..m {
                prop_assert!((ours_p[i * m + j] - fp[(i, j)]).abs() <= tol);
            }
        }
    }

    /// `decode(encode(x)) = x` for well-conditioned tall weights, within the error the f32
    /// roundings can cause (amplified by `1 / s_min`).
    #[test]
    fn decode_inverts_encode(
        (r, c) in prop_oneof![Just((16usize, 3usize)), Just((256, 2)), Just((256, 3)), Just((5, 5))],
        seed in any::<u64>(),
        rows in 1usize..20,
    ) {
        let mut state = seed | 1;
        let mut gauss = move || {
            // Box–Muller on a xorshift stream: W is Gaussian, as at initialisation.
            let mut uniform = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (u1, u2) = (uniform(), uniform());
            ((-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()) as f32
        };
        let w: Vec<f32> = (0..r * c).map(|_| gauss()).collect();
        let b: Vec<f32> = (0..r).map(|_| gauss()).collect();
        let x: Vec<f32> = (0..rows * c).map(|_| gauss()).collect();
        let svd = Svd::new(&widen(&w), r, c).unwrap();
        let s = svd.singular_values();
        let smin = s[c - 1];
        prop_assume!(s[0] / smin < 1e3);
        let enc = BijectivePosEncoding::new(MatRef::new(&w, r, c).unwrap(), &b).unwrap();
        prop_assert!(enc.is_bijective());
        let mut codes = Mat::zeros(rows, r);
        enc.encode(MatRef::new(&x, rows, c).unwrap(), codes.as_mut()).unwrap();
        let mut back = Mat::zeros(rows, c);
        enc.decode(codes.as_ref(), back.as_mut()).unwrap();
        let norm = |v: &[f32]| v.iter().map(|&t| f64::from(t) * f64::from(t)).sum::<f64>().sqrt();
        let eps = f64::from(f32::EPSILON);
        for i in 0..rows {
            let (xi, yi, pi) = (&x[i * c..(i + 1) * c], back.row(i), codes.row(i));
            // Rounding of p and of p − b (relative ε each), seen through W⁺, plus the f32
            // rounding of W⁺ itself (relative ε on x through κ).
            let tol = 4.0 * eps * (norm(pi) + norm(&b)) / smin + 4.0 * eps * (s[0] / smin) * norm(xi);
            for (a, e) in yi.iter().zip(xi) {
                prop_assert!(f64::from((a - e).abs()) <= tol, "{} vs {} (tol {})", a, e, tol);
            }
        }
    }
}

#[test]
fn torch_cutoff_is_relative_to_the_largest_singular_value() {
    // diag(1, 1e-14, 1e-16): torch.pinverse keeps 1e-14 (> 1e-15) and drops 1e-16.
    let a = [1.0f64, 0.0, 0.0, 0.0, 1e-14, 0.0, 0.0, 0.0, 1e-16];
    let svd = Svd::new(&a, 3, 3).unwrap();
    assert_eq!(svd.rank(TORCH_PINVERSE_RCOND), 2);
    let p = svd.pseudo_inverse(TORCH_PINVERSE_RCOND).unwrap();
    assert_eq!(p[0], 1.0);
    assert!((p[4] - 1e14).abs() <= 1e14 * 1e-15);
    assert_eq!(p[8], 0.0);
}
