//! Real eigenpairs of small dense non-symmetric matrices (the five-point action matrix is
//! 10×10): Householder reduction to Hessenberg form, Francis double-shift QR sweeps with
//! deflation (Golub & Van Loan, *Matrix Computations*, §7.4–7.5), then inverse iteration for
//! the eigenvector of each real eigenvalue.
//!
//! faer's general eigen-solver is accurate but spends ~0.1 ms on a 10×10 matrix (it is built
//! for large ones); this runs in a few microseconds and is checked against it in the tests.

use alloc::vec;
use alloc::vec::Vec;

use crate::math::{self, is_positive};

/// `(re, im)` of every eigenvalue of the row-major `n × n` matrix, or `None` if a sweep
/// does not converge (or the input is not finite).
pub(crate) fn eigenvalues(matrix: &[f64], n: usize) -> Option<Vec<(f64, f64)>> {
    if matrix.len() != n * n || matrix.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let mut h = matrix.to_vec();
    hessenberg(&mut h, n);
    let mut out = Vec::with_capacity(n);
    let mut hi = n;
    let mut stalled = 0;
    while hi > 0 {
        let last = hi - 1;
        // The active block is h[lo..=last]: walk up to the first negligible subdiagonal.
        let mut lo = last;
        while lo > 0 {
            let scale = h[(lo - 1) * n + lo - 1].abs() + h[lo * n + lo].abs();
            let sub = h[lo * n + lo - 1].abs();
            if sub <= f64::EPSILON * scale || sub < f64::MIN_POSITIVE {
                h[lo * n + lo - 1] = 0.0;
                break;
            }
            lo -= 1;
        }
        if lo == last {
            out.push((h[last * n + last], 0.0));
            hi -= 1;
            stalled = 0;
        } else if lo + 1 == last {
            let (a, b, c, d) = (
                h[lo * n + lo],
                h[lo * n + last],
                h[last * n + lo],
                h[last * n + last],
            );
            out.extend_from_slice(&eigenvalues_2x2(a, b, c, d));
            hi -= 2;
            stalled = 0;
        } else {
            stalled += 1;
            if stalled > 100 {
                return None;
            }
            francis_step(&mut h, n, lo, last, stalled % 10 == 0);
        }
    }
    Some(out)
}

/// Eigenvalues of `[[a, b], [c, d]]` without cancellation.
fn eigenvalues_2x2(a: f64, b: f64, c: f64, d: f64) -> [(f64, f64); 2] {
    let p = 0.5 * (a - d);
    let disc = p * p + b * c;
    if disc >= 0.0 {
        let r = math::sqrt(disc);
        let z = if p >= 0.0 { p + r } else { p - r };
        let second = if z == 0.0 { d } else { d - b * c / z };
        [(d + z, 0.0), (second, 0.0)]
    } else {
        let im = math::sqrt(-disc);
        [(d + p, im), (d + p, -im)]
    }
}

/// Householder vector of `w`: `(v, β)` with `(I − β·v·vᵀ)·w = ∓‖w‖·e₁`; `β = 0` for `w = 0`.
fn householder<const N: usize>(w: [f64; N]) -> ([f64; N], f64) {
    let norm = math::sqrt(w.iter().map(|x| x * x).sum());
    if norm == 0.0 {
        return (w, 0.0);
    }
    let mut v = w;
    v[0] += if w[0] >= 0.0 { norm } else { -norm };
    let vv: f64 = v.iter().map(|x| x * x).sum();
    (v, if vv > 0.0 { 2.0 / vv } else { 0.0 })
}

/// `H ← P·H·P` for the reflector `P = I − β·v·vᵀ` acting on indices `first..first + N`,
/// restricted to columns `cols` on the left and rows `rows` on the right.
fn reflect<const N: usize>(
    h: &mut [f64],
    n: usize,
    first: usize,
    (v, beta): ([f64; N], f64),
    cols: core::ops::Range<usize>,
    rows: core::ops::Range<usize>,
) {
    if beta == 0.0 {
        return;
    }
    for j in cols {
        let s = beta * (0..N).map(|i| v[i] * h[(first + i) * n + j]).sum::<f64>();
        for i in 0..N {
            h[(first + i) * n + j] -= s * v[i];
        }
    }
    for i in rows {
        let s = beta * (0..N).map(|j| h[i * n + first + j] * v[j]).sum::<f64>();
        for j in 0..N {
            h[i * n + first + j] -= s * v[j];
        }
    }
}

/// Similarity reduction to upper Hessenberg form, column by column.
fn hessenberg(h: &mut [f64], n: usize) {
    for k in 0..n.saturating_sub(2) {
        let len = n - k - 1;
        let mut w = vec![0.0; len];
        for i in 0..len {
            w[i] = h[(k + 1 + i) * n + k];
        }
        let norm = math::sqrt(w.iter().map(|x| x * x).sum());
        if norm == 0.0 {
            continue;
        }
        w[0] += if w[0] >= 0.0 { norm } else { -norm };
        let beta = 2.0 / w.iter().map(|x| x * x).sum::<f64>();
        for j in k..n {
            let s = beta * (0..len).map(|i| w[i] * h[(k + 1 + i) * n + j]).sum::<f64>();
            for i in 0..len {
                h[(k + 1 + i) * n + j] -= s * w[i];
            }
        }
        for i in 0..n {
            let s = beta * (0..len).map(|j| h[i * n + k + 1 + j] * w[j]).sum::<f64>();
            for j in 0..len {
                h[i * n + k + 1 + j] -= s * w[j];
            }
        }
        for i in k + 2..n {
            h[i * n + k] = 0.0;
        }
    }
}

/// One implicit double-shift QR sweep on the unreduced block `lo..=hi` (at least 3×3):
/// the shifts are the eigenvalues of the trailing 2×2 block (or, when `exceptional`, an ad
/// hoc pair that breaks cycles), applied through a bulge chased down the subdiagonal. Only
/// the block is updated: the eigenvalues are all we need from `h`.
fn francis_step(h: &mut [f64], n: usize, lo: usize, hi: usize, exceptional: bool) {
    let at = |h: &[f64], i: usize, j: usize| h[i * n + j];
    let (s, t) = if exceptional {
        let e = at(h, hi, hi - 1).abs() + at(h, hi - 1, hi - 2).abs();
        (1.5 * e, e * e)
    } else {
        let (p, q) = (hi - 1, hi);
        (
            at(h, p, p) + at(h, q, q),
            at(h, p, p) * at(h, q, q) - at(h, p, q) * at(h, q, p),
        )
    };
    // First column of (H − σ₁I)(H − σ₂I) = H² − s·H + t·I.
    let (h00, h01, h10, h11, h21) = (
        at(h, lo, lo),
        at(h, lo, lo + 1),
        at(h, lo + 1, lo),
        at(h, lo + 1, lo + 1),
        at(h, lo + 2, lo + 1),
    );
    let mut x = h00 * h00 + h01 * h10 - s * h00 + t;
    let mut y = h10 * (h00 + h11 - s);
    let mut z = h10 * h21;
    for k in lo..=hi - 2 {
        let reflector = householder([x, y, z]);
        let col_start = if k > lo { k - 1 } else { lo };
        let row_end = (k + 3).min(hi);
        reflect(h, n, k, reflector, col_start..hi + 1, lo..row_end + 1);
        x = at(h, k + 1, k);
        y = at(h, k + 2, k);
        if k + 3 <= hi {
            z = at(h, k + 3, k);
        }
    }
    let reflector = householder([x, y]);
    reflect(h, n, hi - 1, reflector, hi - 2..hi + 1, lo..hi + 1);
}

/// The unit eigenvector of the real eigenvalue `lambda`, by two steps of inverse iteration
/// (an LU of `M − λI` whose vanishing pivots are nudged to a tiny fraction of the scale).
pub(crate) fn eigenvector(matrix: &[f64], n: usize, lambda: f64) -> Option<Vec<f64>> {
    let mut lu = matrix.to_vec();
    for i in 0..n {
        lu[i * n + i] -= lambda;
    }
    let scale = lu
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(f64::MIN_POSITIVE);
    let tiny = 1e-14 * scale;
    let mut perm: Vec<usize> = (0..n).collect();
    for col in 0..n {
        let p =
            (col..n).max_by(|&i, &j| lu[i * n + col].abs().total_cmp(&lu[j * n + col].abs()))?;
        if p != col {
            for k in 0..n {
                lu.swap(p * n + k, col * n + k);
            }
            perm.swap(p, col);
        }
        if lu[col * n + col].abs() < tiny {
            lu[col * n + col] = tiny;
        }
        for row in col + 1..n {
            let f = lu[row * n + col] / lu[col * n + col];
            lu[row * n + col] = f;
            for k in col + 1..n {
                lu[row * n + k] -= f * lu[col * n + k];
            }
        }
    }
    let mut v = vec![1.0; n];
    for _ in 0..2 {
        let mut y: Vec<f64> = perm.iter().map(|&p| v[p]).collect();
        for i in 0..n {
            for k in 0..i {
                y[i] -= lu[i * n + k] * y[k];
            }
        }
        for i in (0..n).rev() {
            for k in i + 1..n {
                y[i] -= lu[i * n + k] * y[k];
            }
            y[i] /= lu[i * n + i];
        }
        let norm = math::sqrt(y.iter().map(|x| x * x).sum());
        if !(norm.is_finite() && is_positive(norm)) {
            return None;
        }
        v = y.iter().map(|x| x / norm).collect();
    }
    Some(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn faer_eigenvalues(m: &[f64], n: usize) -> Vec<(f64, f64)> {
        let a = faer::Mat::from_fn(n, n, |i, j| m[i * n + j]);
        a.eigenvalues()
            .expect("faer evd")
            .iter()
            .map(|c| (c.re, c.im))
            .collect()
    }

    fn sorted(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        v
    }

    #[test]
    fn eigenvalues_match_faer_on_random_matrices() {
        let mut rng = SplitMix64::new(42);
        for n in [1usize, 2, 3, 4, 7, 10] {
            for _ in 0..50 {
                let m: Vec<f64> = (0..n * n).map(|_| rng.next_f64() * 2.0 - 1.0).collect();
                let ours = sorted(eigenvalues(&m, n).expect("converges"));
                let theirs = sorted(faer_eigenvalues(&m, n));
                assert_eq!(ours.len(), n);
                // Match each of ours to the nearest of faer's.
                for (re, im) in &ours {
                    let d = theirs
                        .iter()
                        .map(|(r, i)| math::sqrt((r - re) * (r - re) + (i - im) * (i - im)))
                        .fold(f64::INFINITY, f64::min);
                    assert!(d < 1e-9, "n = {n}: ({re}, {im}) not among {theirs:?}");
                }
            }
        }
    }

    #[test]
    fn eigenvectors_satisfy_the_definition() {
        let mut rng = SplitMix64::new(7);
        for _ in 0..50 {
            let n = 10;
            let m: Vec<f64> = (0..n * n).map(|_| rng.next_f64() * 2.0 - 1.0).collect();
            for (re, im) in eigenvalues(&m, n).expect("converges") {
                if im != 0.0 {
                    continue;
                }
                let v = eigenvector(&m, n, re).expect("vector");
                for i in 0..n {
                    let mv: f64 = (0..n).map(|j| m[i * n + j] * v[j]).sum();
                    assert!((mv - re * v[i]).abs() < 1e-9, "residual {}", mv - re * v[i]);
                }
            }
        }
    }

    #[test]
    fn handles_structured_matrices() {
        // Diagonal, already triangular, and a rotation block (complex pair).
        let diag = [3.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 2.0];
        assert_eq!(
            sorted(eigenvalues(&diag, 3).expect("ok")),
            [(-1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
        );
        let rot = [0.0, -1.0, 1.0, 0.0];
        let e = sorted(eigenvalues(&rot, 2).expect("ok"));
        assert!(e[0].0.abs() < 1e-15 && (e[0].1 + 1.0).abs() < 1e-15);
        assert!(eigenvalues(&[f64::NAN], 1).is_none());
    }
}
