//! The Moore–Penrose pseudo-inverse of an f32 matrix, computed in f64.

use alloc::vec::Vec;

use unicorrn_tensor::{Mat, MatRef};

use crate::{Svd, SvdError};

/// The default cutoff of `torch.pinverse`: singular values `≤ 1e-15 · s_max` count as zero.
///
/// It is far below f32 precision, so an f32 matrix that is rank-deficient only up to
/// rounding keeps its tiny singular values (as in torch). Pass a larger `rcond`, e.g.
/// `max(m, n) · f32::EPSILON` (the default of `torch.linalg.pinv`), to drop them.
pub const TORCH_PINVERSE_RCOND: f64 = 1e-15;

/// `A⁺` (`n × m`) of `a` (`m × n`) with `torch.pinverse`'s default cutoff
/// [`TORCH_PINVERSE_RCOND`]; computed through a Jacobi SVD in f64 and rounded to f32 once.
///
/// # Errors
/// As [`pseudo_inverse_with_rcond`].
pub fn pseudo_inverse(a: MatRef<'_>) -> Result<Mat, SvdError> {
    pseudo_inverse_with_rcond(a, TORCH_PINVERSE_RCOND)
}

/// `A⁺` keeping the singular values `s > rcond · s_max`.
///
/// # Errors
/// [`SvdError::Empty`] for an empty matrix, [`SvdError::NonFinite`] for NaN or infinite
/// elements, [`SvdError::InvalidRcond`] unless `rcond` is finite and non-negative,
/// [`SvdError::NoConvergence`] if the SVD fails.
pub fn pseudo_inverse_with_rcond(a: MatRef<'_>, rcond: f64) -> Result<Mat, SvdError> {
    let pinv = Svd::from_mat(a)?.pseudo_inverse(rcond)?;
    // Rounding f64 → f32 is the intended single cast (`as` rounds to nearest).
    let data: Vec<f32> = pinv.iter().map(|&x| x as f32).collect();
    Mat::from_vec(data, a.cols(), a.rows()).map_err(|_| SvdError::Length {
        expected: a.cols() * a.rows(),
        actual: pinv.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_column_rank_is_a_left_inverse() {
        // W (3×2): W⁺ W = I.
        let w = [1.0f32, 2.0, 0.0, 1.0, 1.0, 1.0];
        let wv = MatRef::new(&w, 3, 2).unwrap();
        let p = pseudo_inverse(wv).unwrap();
        assert_eq!((p.rows(), p.cols()), (2, 3));
        for i in 0..2 {
            for j in 0..2 {
                let x: f32 = (0..3).map(|k| p.row(i)[k] * w[k * 2 + j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((x - want).abs() < 1e-6, "({i},{j}) = {x}");
            }
        }
        // (WᵀW)⁻¹Wᵀ by hand: WᵀW = [[2, 3], [3, 6]], inverse [[2, -1], [-1, 2/3]].
        let expected = [0.0f32, -1.0, 1.0, 1.0 / 3.0, 2.0 / 3.0, -1.0 / 3.0];
        for (x, y) in p.data().iter().zip(expected) {
            assert!((x - y).abs() < 1e-6, "{x} vs {y}");
        }
    }
}
