//! The two ways the reference computes a Euclidean distance, and coordinate validation.

use alloc::vec::Vec;

use unicorrn_tensor::math::sqrt;
use unicorrn_tensor::{MatRef, TensorError};

use crate::KnnError;

/// Largest coordinate magnitude accepted: squared distances of points this far apart stay
/// finite in f32 (`3 · (2e18)² ≈ 1.2e37 < 3.4e38`).
const COORD_LIMIT: f32 = 1e18;

/// How the distance between a query `y` and a point `x` is evaluated, in f32.
///
/// Neighbours are ranked by this value, so the choice can change which neighbour wins a
/// near-tie, and it feeds the Gaussian weights.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Distance {
    /// `√((y₀−x₀)² + (y₁−x₁)² + (y₂−x₂)²)`: what the official GPU install computes through
    /// KeOps (`(x_i − x_j).norm2()`), and the accurate choice.
    #[default]
    Direct,
    /// `√max(0, [−2y, |y|², 1] · [x, 1, |x|²])`, summed left to right: the matrix-product form
    /// `torch.cdist` uses (CPU and GPU) whenever either set has more than 25 rows, i.e. the
    /// reference without KeOps, which produced the parity fixtures. It loses accuracy near
    /// zero (a query on a point gets up to ~2e-4 instead of 0); use it only to reproduce such
    /// a run. Always evaluated by brute force.
    MatrixProduct,
}

/// `|y − x|²` with the components summed in axis order (the order kiddo uses too).
#[inline]
pub(crate) fn squared_direct(y: &[f32; 3], x: &[f32; 3]) -> f32 {
    let d = [y[0] - x[0], y[1] - x[1], y[2] - x[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

#[inline]
pub(crate) fn squared_norm(x: &[f32; 3]) -> f32 {
    x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
}

/// The matrix-product form; `y_sq` and `x_sq` are [`squared_norm`]s.
#[inline]
pub(crate) fn matrix_product(y: &[f32; 3], y_sq: f32, x: &[f32; 3], x_sq: f32) -> f32 {
    let dot = (-2.0 * y[0]) * x[0] + (-2.0 * y[1]) * x[1] + (-2.0 * y[2]) * x[2] + y_sq + x_sq;
    sqrt(dot.max(0.0))
}

/// The rows of an `n × 3` coordinate matrix, checked.
pub(crate) fn coordinates(tensor: &'static str, m: MatRef<'_>) -> Result<Vec<[f32; 3]>, KnnError> {
    TensorError::check_dim(tensor, "cols", 3, m.cols())?;
    m.iter_rows()
        .enumerate()
        .map(|(row, r)| {
            let p = [r[0], r[1], r[2]];
            if p.iter().any(|v| !v.is_finite() || v.abs() > COORD_LIMIT) {
                Err(KnnError::InvalidCoordinate { tensor, row })
            } else {
                Ok(p)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_forms_agree_away_from_zero_and_differ_near_it() {
        let (y, x) = ([1.0f32, 2.0, 3.0], [4.0f32, 6.0, 3.0]);
        assert_eq!(sqrt(squared_direct(&y, &x)), 5.0);
        assert_eq!(
            matrix_product(&y, squared_norm(&y), &x, squared_norm(&x)),
            5.0
        );
        // A query on a point: the direct form is exactly 0, the product form need not be.
        let p = [0.1f32, 0.7, -0.3];
        assert_eq!(squared_direct(&p, &p), 0.0);
        assert!(matrix_product(&p, squared_norm(&p), &p, squared_norm(&p)) >= 0.0);
    }

    #[test]
    fn coordinates_are_validated() {
        let bad = [0.0f32, 0.0, 0.0, 1.0, f32::NAN, 0.0];
        assert_eq!(
            coordinates("points", MatRef::new(&bad, 2, 3).unwrap()),
            Err(KnnError::InvalidCoordinate {
                tensor: "points",
                row: 1
            })
        );
        let huge = [0.0f32, 2e18, 0.0];
        assert!(coordinates("queries", MatRef::new(&huge, 1, 3).unwrap()).is_err());
        assert!(matches!(
            coordinates("queries", MatRef::new(&bad, 3, 2).unwrap()),
            Err(KnnError::Tensor(TensorError::Dim {
                tensor: "queries",
                ..
            }))
        ));
    }
}
