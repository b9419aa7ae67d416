//! Thin wrappers over faer's decompositions for the small fixed-size matrices the solvers use,
//! plus a few 3-vector helpers glam lacks.

use alloc::vec::Vec;
use faer::{Mat, Side};
use glam::{DMat3, DVec3};

use crate::math::is_positive;

/// `m = U · diag(s) · Vᵀ`, singular values non-increasing.
pub(crate) struct Svd3 {
    pub(crate) u: DMat3,
    pub(crate) s: DVec3,
    pub(crate) v: DMat3,
}

fn to_faer(m: &DMat3) -> Mat<f64> {
    // glam is column-major: `col(j)[i]` is entry (i, j).
    Mat::from_fn(3, 3, |i, j| m.col(j)[i])
}

fn from_faer(m: faer::MatRef<'_, f64>) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(m[(0, 0)], m[(1, 0)], m[(2, 0)]),
        DVec3::new(m[(0, 1)], m[(1, 1)], m[(2, 1)]),
        DVec3::new(m[(0, 2)], m[(1, 2)], m[(2, 2)]),
    )
}

/// Full SVD of a 3×3 matrix; `None` if it has non-finite entries or does not converge.
pub(crate) fn svd3(m: &DMat3) -> Option<Svd3> {
    if !m.is_finite() {
        return None;
    }
    let svd = to_faer(m).svd().ok()?;
    let s = svd.S().column_vector();
    Some(Svd3 {
        u: from_faer(svd.U()),
        s: DVec3::new(s[0], s[1], s[2]),
        v: from_faer(svd.V()),
    })
}

/// Eigen-decomposition of a symmetric 3×3 matrix: eigenvalues non-decreasing, eigenvectors as
/// the columns of the returned matrix.
pub(crate) fn sym_eigen3(m: &DMat3) -> Option<(DVec3, DMat3)> {
    if !m.is_finite() {
        return None;
    }
    let evd = to_faer(m).self_adjoint_eigen(Side::Lower).ok()?;
    let s = evd.S().column_vector();
    Some((DVec3::new(s[0], s[1], s[2]), from_faer(evd.U())))
}

/// The right singular vectors of a row-major `rows × cols` matrix for its `k` smallest singular
/// values (the last `k` columns of V), smallest last. Rows may be fewer than columns.
pub(crate) fn smallest_right_singular_vectors(
    data: &[f64],
    cols: usize,
    k: usize,
) -> Option<Vec<Vec<f64>>> {
    if cols == 0
        || !data.len().is_multiple_of(cols)
        || k > cols
        || data.iter().any(|x| !x.is_finite())
    {
        return None;
    }
    let rows = data.len() / cols;
    let a = Mat::from_fn(rows, cols, |i, j| data[i * cols + j]);
    // With more rows than columns the thin SVD already holds all of V.
    let svd = if rows >= cols {
        a.thin_svd().ok()?
    } else {
        a.svd().ok()?
    };
    let v = svd.V();
    Some(
        (cols - k..cols)
            .map(|j| (0..cols).map(|i| v[(i, j)]).collect())
            .collect(),
    )
}

/// Solves the symmetric positive-definite system `a · x = b` (row-major `n × n`) by Cholesky;
/// `None` if `a` is not positive definite.
pub(crate) fn solve_spd(a: &[f64], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    if a.len() != n * n {
        return None;
    }
    let mut l = alloc::vec![0.0; n * n];
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= l[j * n + k] * l[j * n + k];
        }
        if !is_positive(d) {
            return None;
        }
        let d = crate::math::sqrt(d);
        l[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = s / d;
        }
    }
    let mut y = b.to_vec();
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    Some(y)
}

/// Solves `a · x = b` in place for a row-major `n × n` matrix `a` and `m` right-hand sides
/// (row-major `n × m` in `b`) by Gaussian elimination with partial pivoting; `false` if `a`
/// is singular to working precision.
pub(crate) fn solve_linear(a: &mut [f64], b: &mut [f64], n: usize, m: usize) -> bool {
    if a.len() != n * n || b.len() != n * m {
        return false;
    }
    let scale = a.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    if !is_positive(scale) || !scale.is_finite() {
        return false;
    }
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()));
        let Some(p) = pivot else { return false };
        if a[p * n + col].is_nan() || a[p * n + col].abs() <= 1e-14 * scale {
            return false;
        }
        if p != col {
            for k in 0..n {
                a.swap(p * n + k, col * n + k);
            }
            for k in 0..m {
                b.swap(p * m + k, col * m + k);
            }
        }
        let inv = 1.0 / a[col * n + col];
        for row in 0..n {
            if row == col {
                continue;
            }
            let f = a[row * n + col] * inv;
            if f == 0.0 {
                continue;
            }
            for k in col..n {
                a[row * n + k] -= f * a[col * n + k];
            }
            for k in 0..m {
                b[row * m + k] -= f * b[col * m + k];
            }
        }
    }
    for row in 0..n {
        let inv = 1.0 / a[row * n + row];
        for k in 0..m {
            b[row * m + k] *= inv;
        }
    }
    true
}

/// The cross-product matrix `[v]×`, so that `[v]× · w = v × w`.
pub(crate) fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

/// Rotation `exp([ω]×)` (Rodrigues), with the Taylor series near zero.
pub(crate) fn so3_exp(omega: DVec3) -> DMat3 {
    let theta2 = omega.length_squared();
    let k = skew(omega);
    let (a, b) = if theta2 < 1e-12 {
        (1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
    } else {
        let theta = crate::math::sqrt(theta2);
        let (s, c) = crate::math::sin_cos(theta);
        (s / theta, (1.0 - c) / theta2)
    };
    DMat3::IDENTITY + k * a + (k * k) * b
}

/// Frobenius norm `sqrt(Σ mᵢⱼ²)`.
pub(crate) fn frobenius(m: &DMat3) -> f64 {
    crate::math::sqrt(m.to_cols_array().iter().map(|v| v * v).sum())
}

/// Row-major 3×3 array of a glam matrix.
pub(crate) fn rows(m: &DMat3) -> [[f64; 3]; 3] {
    let r = m.transpose();
    [
        r.x_axis.to_array(),
        r.y_axis.to_array(),
        r.z_axis.to_array(),
    ]
}

/// glam matrix from a row-major 3×3 array.
pub(crate) fn from_rows(r: &[[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols_array_2d(r).transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svd3_reconstructs() {
        let m = from_rows(&[[1.0, 2.0, 3.0], [0.5, -1.0, 4.0], [2.0, 0.0, -1.0]]);
        let svd = svd3(&m).expect("svd");
        let back = svd.u * DMat3::from_diagonal(svd.s) * svd.v.transpose();
        assert!((back - m).abs().to_cols_array().iter().all(|&e| e < 1e-12));
        assert!(svd.s.x >= svd.s.y && svd.s.y >= svd.s.z && svd.s.z >= 0.0);
    }

    #[test]
    fn gaussian_elimination_solves_with_pivoting() {
        // A zero leading entry forces a row swap.
        let mut a = [0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0];
        let x = [1.0, -1.0, 2.0, 0.5, 3.0, -2.0]; // two right-hand sides, row-major 3×2
        let a0 = a;
        let mut b = [0.0; 6];
        for i in 0..3 {
            for c in 0..2 {
                b[i * 2 + c] = (0..3).map(|j| a0[i * 3 + j] * x[j * 2 + c]).sum();
            }
        }
        assert!(solve_linear(&mut a, &mut b, 3, 2));
        for k in 0..6 {
            assert!((b[k] - x[k]).abs() < 1e-12);
        }
        let mut singular = [1.0, 2.0, 2.0, 4.0];
        assert!(!solve_linear(&mut singular, &mut [1.0, 1.0], 2, 1));
    }

    #[test]
    fn spd_solve_matches() {
        let a = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let x = [1.0, -2.0, 0.5];
        let b: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| a[i * 3 + j] * x[j]).sum())
            .collect();
        let got = solve_spd(&a, &b).expect("spd");
        for i in 0..3 {
            assert!((got[i] - x[i]).abs() < 1e-12);
        }
        assert!(solve_spd(&[1.0, 2.0, 2.0, 1.0], &[1.0, 1.0]).is_none());
    }

    #[test]
    fn so3_exp_is_a_rotation_by_the_angle() {
        let w = DVec3::new(0.1, 0.7, -0.4);
        let r = so3_exp(w);
        assert!(
            (r.transpose() * r - DMat3::IDENTITY)
                .abs()
                .to_cols_array()
                .iter()
                .all(|&e| e < 1e-12)
        );
        let cos = (r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) / 2.0;
        assert!((crate::math::acos(cos) - w.length()).abs() < 1e-12);
        assert!((r * w - w).length() < 1e-12);
    }
}
