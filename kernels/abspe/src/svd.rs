//! Thin singular value decomposition by one-sided (Hestenes) Jacobi rotations, in f64.
//!
//! One-sided Jacobi orthogonalises the columns of the matrix in place by plane rotations; the
//! rotations accumulate into `V`, the final column norms are the singular values and the
//! normalised columns are `U`. It is short, needs no bidiagonalisation, and is accurate to
//! working precision even for small singular values, which is what a pseudo-inverse cutoff
//! needs. The matrices here are small (the position encodings are 256×2 and 256×3; a rigid
//! registration solver has 3×3), so its `O(m n² · sweeps)` cost does not matter.

use alloc::vec;
use alloc::vec::Vec;

use unicorrn_tensor::MatRef;
use unicorrn_tensor::math::sqrt_f64;

use crate::SvdError;

/// Sweeps after which the iteration is declared not to converge. Jacobi converges
/// quadratically; well under 20 sweeps suffice in f64 for any matrix we have tried.
const MAX_SWEEPS: usize = 64;

/// The thin SVD `A = U diag(s) Vᵀ` of an `m × n` matrix, with `r = min(m, n)`.
///
/// `U` is `m × r` and `V` is `n × r`, both with orthonormal columns, stored row-major; the
/// singular values `s` are non-negative and in non-increasing order (ties keep column order).
/// Columns of `U` that belong to a zero singular value are completed to an orthonormal set.
///
/// Accuracy: singular values are those of a matrix within `~ε‖A‖_F` of `A`. A direction whose
/// singular value is below `ε‖A‖_F` and that the rotations cannot separate from the others
/// (rounding noise of a rank-deficient matrix) is reported as an exact zero; tiny singular
/// values that are cleanly separated (say `diag(1, 1e-20)`) are kept to full relative accuracy.
#[derive(Clone, Debug, PartialEq)]
pub struct Svd {
    rows: usize,
    cols: usize,
    u: Vec<f64>,
    s: Vec<f64>,
    v: Vec<f64>,
}

impl Svd {
    /// Decomposes the row-major `rows × cols` matrix `a`.
    ///
    /// # Errors
    /// [`SvdError::Empty`] for a matrix without rows or columns, [`SvdError::Length`] when
    /// `a.len() != rows * cols`, [`SvdError::NonFinite`] for a NaN or infinite element,
    /// [`SvdError::NoConvergence`] if the rotations do not settle (not observed in practice).
    pub fn new(a: &[f64], rows: usize, cols: usize) -> Result<Self, SvdError> {
        if rows == 0 || cols == 0 {
            return Err(SvdError::Empty);
        }
        let expected = rows.checked_mul(cols).ok_or(SvdError::Overflow)?;
        if a.len() != expected {
            return Err(SvdError::Length {
                expected,
                actual: a.len(),
            });
        }
        if let Some(index) = a.iter().position(|x| !x.is_finite()) {
            return Err(SvdError::NonFinite { index });
        }
        // Work on a tall matrix: A = U S Vᵀ is Aᵀ = V S Uᵀ, so a wide matrix swaps roles.
        let tall = rows >= cols;
        let (m, n) = if tall { (rows, cols) } else { (cols, rows) };
        let at = |i: usize, j: usize| {
            if tall {
                a[i * cols + j]
            } else {
                a[j * cols + i]
            }
        };

        // Scale by a power of two (exact) so that squared column norms can neither overflow
        // nor underflow; undone on the singular values at the end.
        let amax = a.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
        let (_, exponent) = libm::frexp(amax);
        let mut g = vec![0.0f64; m * n]; // column-major: column j is g[j*m .. (j+1)*m]
        for j in 0..n {
            for i in 0..m {
                g[j * m + i] = libm::ldexp(at(i, j), -exponent);
            }
        }
        let mut v = vec![0.0f64; n * n]; // column-major as well
        for j in 0..n {
            v[j * n + j] = 1.0;
        }
        // Rounding noise of the rotations is of order ε‖A‖_F: a column shorter than that
        // carries no information and may be impossible to orthogonalise (it can lie in the
        // span of the others), so it takes part in no rotation.
        let negligible = f64::EPSILON * norm(&g);
        if amax > 0.0 {
            orthogonalise_columns(&mut g, &mut v, m, n, negligible)?;
        }

        // Singular values are the column norms; order them, largest first.
        let mut norms: Vec<f64> = (0..n).map(|j| norm(&g[j * m..(j + 1) * m])).collect();
        // A negligible column still orthogonal to all others is a genuine tiny singular
        // direction (e.g. diag(1, 1e-20)); one that is not is rounding noise: a zero.
        for (j, nj) in norms.iter_mut().enumerate() {
            if *nj > 0.0 && *nj <= negligible && !is_orthogonal_to_rest(&g, m, n, j) {
                *nj = 0.0;
            }
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&x, &y| norms[y].total_cmp(&norms[x]));

        let mut left = vec![0.0f64; m * n]; // row-major m × n
        let mut right = vec![0.0f64; n * n]; // row-major n × n
        let mut s = vec![0.0f64; n];
        for (dst, &src) in order.iter().enumerate() {
            let sigma = norms[src];
            s[dst] = libm::ldexp(sigma, exponent);
            for i in 0..m {
                left[i * n + dst] = if sigma > 0.0 {
                    g[src * m + i] / sigma
                } else {
                    0.0
                };
            }
            for i in 0..n {
                right[i * n + dst] = v[src * n + i];
            }
        }
        complete_orthonormal(&mut left, m, n, &norms, &order);

        let (u, v) = if tall { (left, right) } else { (right, left) };
        Ok(Self {
            rows,
            cols,
            u,
            s,
            v,
        })
    }

    /// Decomposes an `f32` matrix (each element is widened to f64 exactly).
    ///
    /// # Errors
    /// As [`Svd::new`].
    pub fn from_mat(a: MatRef<'_>) -> Result<Self, SvdError> {
        let data: Vec<f64> = a
            .iter_rows()
            .flat_map(|row| row.iter().map(|&x| f64::from(x)))
            .collect();
        Self::new(&data, a.rows(), a.cols())
    }

    /// Rows `m` of the decomposed matrix.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns `n` of the decomposed matrix.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The singular values, non-increasing, `min(m, n)` of them.
    pub fn singular_values(&self) -> &[f64] {
        &self.s
    }

    /// `U`, row-major `m × min(m, n)`.
    pub fn u(&self) -> &[f64] {
        &self.u
    }

    /// `V`, row-major `n × min(m, n)` (the decomposition is `U diag(s) Vᵀ`).
    pub fn v(&self) -> &[f64] {
        &self.v
    }

    /// The number of singular values above `rcond · s_max` (the numerical rank at that cutoff).
    pub fn rank(&self, rcond: f64) -> usize {
        let cutoff = self.cutoff(rcond);
        self.s.iter().filter(|&&s| s > cutoff).count()
    }

    fn cutoff(&self, rcond: f64) -> f64 {
        rcond * self.s.first().copied().unwrap_or(0.0)
    }

    /// The Moore–Penrose pseudo-inverse `V diag(1/s) Uᵀ`, row-major `n × m`, keeping the
    /// singular values `s > rcond · s_max` and treating the others as zero (as
    /// `torch.pinverse(a, rcond)` does).
    ///
    /// # Errors
    /// [`SvdError::InvalidRcond`] unless `rcond` is finite and non-negative.
    pub fn pseudo_inverse(&self, rcond: f64) -> Result<Vec<f64>, SvdError> {
        if !(rcond.is_finite() && rcond >= 0.0) {
            return Err(SvdError::InvalidRcond { rcond });
        }
        let (m, n) = (self.rows, self.cols);
        let r = self.s.len();
        let cutoff = self.cutoff(rcond);
        let mut pinv = vec![0.0f64; n * m];
        for (j, &sigma) in self.s.iter().enumerate() {
            if sigma <= cutoff {
                continue;
            }
            for i in 0..n {
                let vij = self.v[i * r + j] / sigma;
                for (k, out) in pinv[i * m..(i + 1) * m].iter_mut().enumerate() {
                    *out += vij * self.u[k * r + j];
                }
            }
        }
        Ok(pinv)
    }
}

fn norm(x: &[f64]) -> f64 {
    sqrt_f64(x.iter().map(|v| v * v).sum())
}

/// Rotates pairs of columns of `g` (`m × n`, column-major, `m ≥ n`) until all are mutually
/// orthogonal to working precision, applying the same rotations to `v` (`n × n`).
fn orthogonalise_columns(
    g: &mut [f64],
    v: &mut [f64],
    m: usize,
    n: usize,
    negligible: f64,
) -> Result<(), SvdError> {
    let tol = orthogonality_tol(m);
    let negligible_sq = negligible * negligible;
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..n {
            for q in p + 1..n {
                let (gp, gq) = (&g[p * m..(p + 1) * m], &g[q * m..(q + 1) * m]);
                let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
                for (&x, &y) in gp.iter().zip(gq) {
                    alpha += x * x;
                    beta += y * y;
                    gamma += x * y;
                }
                if gamma == 0.0
                    || alpha <= negligible_sq
                    || beta <= negligible_sq
                    || gamma.abs() <= tol * sqrt_f64(alpha) * sqrt_f64(beta)
                {
                    continue;
                }
                rotated = true;
                let (c, s) = jacobi_rotation(alpha, beta, gamma);
                rotate(g, m, p, q, c, s);
                rotate(v, n, p, q, c, s);
            }
        }
        if !rotated {
            return Ok(());
        }
    }
    Err(SvdError::NoConvergence { sweeps: MAX_SWEEPS })
}

/// Two columns count as orthogonal once `|gᵖ·g^q| ≤ tol |gᵖ| |g^q|`; the dot product itself
/// carries a rounding error of order `m·ε`, so a tighter test could cycle forever.
fn orthogonality_tol(m: usize) -> f64 {
    f64::EPSILON * m as f64
}

fn is_orthogonal_to_rest(g: &[f64], m: usize, n: usize, j: usize) -> bool {
    let tol = orthogonality_tol(m);
    let gj = &g[j * m..(j + 1) * m];
    (0..n).filter(|&p| p != j).all(|p| {
        let gp = &g[p * m..(p + 1) * m];
        let dot: f64 = gj.iter().zip(gp).map(|(x, y)| x * y).sum();
        dot.abs() <= tol * norm(gj) * norm(gp)
    })
}

/// The rotation `(c, s)` that makes columns with squared norms `alpha`, `beta` and dot
/// product `gamma ≠ 0` orthogonal (the smaller of the two possible angles).
fn jacobi_rotation(alpha: f64, beta: f64, gamma: f64) -> (f64, f64) {
    let zeta = (beta - alpha) / (2.0 * gamma);
    let sign = if zeta >= 0.0 { 1.0 } else { -1.0 };
    // t = tan θ = sign / (|ζ| + √(1 + ζ²)); for huge ζ the square would overflow and
    // t ≈ 1 / (2ζ) is exact to working precision.
    let t = if zeta.abs() > 1e150 {
        0.5 / zeta
    } else {
        sign / (zeta.abs() + sqrt_f64(1.0 + zeta * zeta))
    };
    let c = 1.0 / sqrt_f64(1.0 + t * t);
    (c, c * t)
}

/// Columns `p`, `q` (length `len`, column-major) ← `(c·p − s·q, s·p + c·q)`.
fn rotate(x: &mut [f64], len: usize, p: usize, q: usize, c: f64, s: f64) {
    let (head, tail) = x.split_at_mut(q * len);
    let (xp, xq) = (&mut head[p * len..(p + 1) * len], &mut tail[..len]);
    for (a, b) in xp.iter_mut().zip(xq.iter_mut()) {
        let (va, vb) = (*a, *b);
        *a = c * va - s * vb;
        *b = s * va + c * vb;
    }
}

/// Fills the columns of `u` (row-major `m × n`) that belong to a zero singular value with unit
/// vectors orthogonal to every other column: of the standard basis vectors, the one with the
/// largest part outside the span of the other columns (Gram–Schmidt, done twice). Such a
/// vector always has a part of length ≥ 1/√m, so the choice is well conditioned.
fn complete_orthonormal(u: &mut [f64], m: usize, n: usize, norms: &[f64], order: &[usize]) {
    for dst in 0..n {
        if norms[order[dst]] > 0.0 {
            continue;
        }
        let mut best: Option<(f64, Vec<f64>)> = None;
        for basis in 0..m {
            let mut e = vec![0.0f64; m];
            e[basis] = 1.0;
            for _ in 0..2 {
                for j in (0..n).filter(|&j| j != dst) {
                    let dot: f64 = (0..m).map(|i| u[i * n + j] * e[i]).sum();
                    for (i, ei) in e.iter_mut().enumerate() {
                        *ei -= dot * u[i * n + j];
                    }
                }
            }
            let len = norm(&e);
            if best.as_ref().is_none_or(|(l, _)| len > *l) {
                best = Some((len, e));
            }
        }
        if let Some((len, e)) = best.filter(|(len, _)| *len > 0.0) {
            for (i, ei) in e.iter().enumerate() {
                u[i * n + dst] = ei / len;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reconstruct(svd: &Svd) -> Vec<f64> {
        let (m, n, r) = (svd.rows, svd.cols, svd.s.len());
        let mut a = vec![0.0; m * n];
        for i in 0..m {
            for k in 0..n {
                a[i * n + k] = (0..r)
                    .map(|j| svd.u[i * r + j] * svd.s[j] * svd.v[k * r + j])
                    .sum();
            }
        }
        a
    }

    #[test]
    fn two_by_two_matches_hand_computation() {
        // [[3, 0], [4, 5]] has singular values √45 and √5.
        let svd = Svd::new(&[3.0, 0.0, 4.0, 5.0], 2, 2).unwrap();
        let s = svd.singular_values();
        assert!((s[0] - 45f64.sqrt()).abs() < 1e-14);
        assert!((s[1] - 5f64.sqrt()).abs() < 1e-14);
        let back = reconstruct(&svd);
        for (x, y) in back.iter().zip([3.0, 0.0, 4.0, 5.0]) {
            assert!((x - y).abs() < 1e-14);
        }
    }

    #[test]
    fn wide_and_zero_and_tiny_matrices() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let svd = Svd::new(&a, 2, 3).unwrap();
        assert_eq!((svd.u().len(), svd.v().len()), (4, 6));
        for (x, y) in reconstruct(&svd).iter().zip(a) {
            assert!((x - y).abs() < 1e-13);
        }
        // The zero matrix: zero singular values, orthonormal U, zero pseudo-inverse.
        let zero = Svd::new(&[0.0; 6], 3, 2).unwrap();
        assert_eq!(zero.singular_values(), &[0.0, 0.0]);
        let u = zero.u();
        let dot = |p: usize, q: usize| (0..3).map(|i| u[i * 2 + p] * u[i * 2 + q]).sum::<f64>();
        assert!((dot(0, 0) - 1.0).abs() < 1e-15 && (dot(1, 1) - 1.0).abs() < 1e-15);
        assert!(dot(0, 1).abs() < 1e-15);
        assert!(
            zero.pseudo_inverse(1e-15)
                .unwrap()
                .iter()
                .all(|&x| x == 0.0)
        );
        // Scaling keeps extreme magnitudes representable.
        let huge = Svd::new(&[0.0, 1e300, 1e290, 0.0], 2, 2).unwrap();
        assert_eq!(huge.singular_values(), &[1e300, 1e290]);
        // A cleanly separated tiny singular value is kept exactly.
        let separated = Svd::new(&[1.0, 0.0, 0.0, 1e-20], 2, 2).unwrap();
        assert_eq!(separated.singular_values(), &[1.0, 1e-20]);
        let tiny = Svd::new(&[1e-305, 0.0, 0.0, 1e-300], 2, 2).unwrap();
        assert_eq!(tiny.singular_values(), &[1e-300, 1e-305]);
    }

    #[test]
    fn rank_deficient_columns_converge_to_an_exact_zero() {
        // Three columns in a 2-D span: the third direction is pure rounding noise, which
        // Jacobi alone would keep rotating (shrinking by ε a sweep) instead of converging.
        let a = [
            0.0,
            1.2728037,
            0.0, //
            1.4861318,
            1.9963336,
            -0.91526526, //
            0.0,
            0.0,
            0.0,
        ];
        let svd = Svd::new(&a, 3, 3).unwrap();
        assert_eq!(svd.singular_values()[2], 0.0);
        for (x, y) in reconstruct(&svd).iter().zip(a) {
            assert!((x - y).abs() < 1e-14);
        }
    }

    #[test]
    fn bad_input_is_a_named_error() {
        assert_eq!(Svd::new(&[], 0, 3), Err(SvdError::Empty));
        assert_eq!(
            Svd::new(&[1.0; 5], 2, 3),
            Err(SvdError::Length {
                expected: 6,
                actual: 5
            })
        );
        assert_eq!(
            Svd::new(&[1.0, f64::NAN], 1, 2),
            Err(SvdError::NonFinite { index: 1 })
        );
        let svd = Svd::new(&[1.0], 1, 1).unwrap();
        assert!(matches!(
            svd.pseudo_inverse(-1.0),
            Err(SvdError::InvalidRcond { .. })
        ));
    }
}
