//! Gaussian-weighted kNN pooling: `GaussianKNNSample` of the official decoder.

use unicorrn_tensor::math::exp;
use unicorrn_tensor::{MatMut, MatRef, Par, TensorError};

use crate::distance::{Distance, coordinates};
use crate::index::{check_len, clamp_k};
use crate::select::Neighbour;
use crate::{KnnError, KnnIndex};

/// Added to the sum of the weights before normalising, as in the reference: a query far
/// from every point (nearest distance ≳ 6σ) gets a descriptor shrunk toward zero instead of
/// the normalised features of points that barely count.
const WEIGHT_EPS: f32 = 1e-8;

/// The parameters of Gaussian kNN pooling: `k`, `σ` and the distance form.
///
/// For each query `y` with nearest points `x_i` (`i < k' = min(k, N)`, nearest first) at
/// distances `d_i`: `w_i = exp(−d_i² / (2σ²))`, `ŵ_i = w_i / (Σ_j w_j + 1e-8)`, and the
/// pooled descriptor is `Σ_i ŵ_i F[idx_i]`, accumulated in neighbour order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianKnn {
    k: usize,
    sigma: f32,
    distance: Distance,
}

impl GaussianKnn {
    /// `k` neighbours (4 in the model) and the learned scale `σ`
    /// (`decoder.knn_sampler.sigma`), with [`Distance::Direct`]. Only `σ²` matters, so a
    /// negative `σ` acts as `|σ|`.
    ///
    /// # Errors
    /// [`KnnError::ZeroK`]; [`KnnError::InvalidSigma`] unless `2σ²` is finite and non-zero.
    pub fn new(k: usize, sigma: f32) -> Result<Self, KnnError> {
        if k == 0 {
            return Err(KnnError::ZeroK);
        }
        let two_sigma_sq = 2.0 * (sigma * sigma);
        if !(two_sigma_sq.is_finite() && two_sigma_sq > 0.0) {
            return Err(KnnError::InvalidSigma { sigma });
        }
        Ok(Self {
            k,
            sigma,
            distance: Distance::Direct,
        })
    }

    /// The same parameters with another distance form.
    #[must_use]
    pub fn with_distance(self, distance: Distance) -> Self {
        Self { distance, ..self }
    }

    /// `k` as given.
    pub fn k(&self) -> usize {
        self.k
    }

    /// `σ`.
    pub fn sigma(&self) -> f32 {
        self.sigma
    }

    /// The distance form.
    pub fn distance(&self) -> Distance {
        self.distance
    }

    /// `k' = min(k, N)`, the neighbours each query gets from `num_points` points: the length
    /// of each row of the `indices` output.
    pub fn neighbours(&self, num_points: usize) -> usize {
        self.k.min(num_points)
    }

    /// Pools `features (N, C)` of the indexed points at `queries (Q, 3)` into `out (Q, C)`,
    /// and writes the `Q × k'` neighbour indices (nearest first) if `indices` is given.
    ///
    /// Non-finite features are not rejected; they propagate to the rows that use them.
    ///
    /// # Errors
    /// [`KnnError::Tensor`] naming `"features"` (rows ≠ N), `"queries"` (not 3 columns),
    /// `"output"` or `"indices"`; [`KnnError::InvalidCoordinate`] naming `"queries"`.
    pub fn pool(
        &self,
        index: &KnnIndex,
        features: MatRef<'_>,
        queries: MatRef<'_>,
        out: MatMut<'_>,
        indices: Option<&mut [u32]>,
        par: Par,
    ) -> Result<(), KnnError> {
        let k = clamp_k(self.k, index.num_points())?;
        let queries = coordinates("queries", queries)?;
        check_shapes(
            index.num_points(),
            &features,
            queries.len(),
            k,
            &out,
            &indices,
        )?;
        let found = index.search_all(&queries, k, self.distance, par);
        self.combine(&found, k, features, out, indices);
        Ok(())
    }

    /// `out = Σ_i ŵ_i F[idx_i]` per query from the neighbours found; shapes checked.
    pub(crate) fn combine(
        &self,
        found: &[Neighbour],
        k: usize,
        features: MatRef<'_>,
        mut out: MatMut<'_>,
        indices: Option<&mut [u32]>,
    ) {
        if let Some(indices) = indices {
            for (i, n) in indices.iter_mut().zip(found) {
                *i = n.index;
            }
        }
        if k == 0 {
            out.fill(0.0);
            return;
        }
        // The reference's order of operations: d², then −d² / (2·σ²), then exp.
        let two_sigma_sq = 2.0 * (self.sigma * self.sigma);
        let mut weights = alloc::vec![0.0f32; k];
        for (q, neighbours) in found.chunks_exact(k).enumerate() {
            for (w, n) in weights.iter_mut().zip(neighbours) {
                *w = exp(-(n.distance * n.distance) / two_sigma_sq);
            }
            let norm = weights.iter().fold(0.0f32, |acc, &w| acc + w) + WEIGHT_EPS;
            let row = out.row_mut(q);
            row.fill(0.0);
            for (&w, n) in weights.iter().zip(neighbours) {
                let w = w / norm;
                // Indices come from a point set of exactly `features.rows()` points.
                let f = features.row(n.index as usize);
                for (o, &v) in row.iter_mut().zip(f) {
                    *o += w * v;
                }
            }
        }
    }
}

pub(crate) fn check_shapes(
    num_points: usize,
    features: &MatRef<'_>,
    num_queries: usize,
    k: usize,
    out: &MatMut<'_>,
    indices: &Option<&mut [u32]>,
) -> Result<(), KnnError> {
    TensorError::check_dim("features", "rows", num_points, features.rows())?;
    TensorError::check_dim("output", "rows", num_queries, out.rows())?;
    TensorError::check_dim("output", "cols", features.cols(), out.cols())?;
    if let Some(indices) = indices {
        check_len("indices", num_queries * k, indices.len())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pool_reference;
    use alloc::vec;
    use unicorrn_tensor::Mat;

    fn mat(data: &[f32], cols: usize) -> MatRef<'_> {
        MatRef::new(data, data.len() / cols, cols).unwrap()
    }

    #[test]
    fn sigma_and_k_are_validated() {
        assert_eq!(GaussianKnn::new(0, 1.0), Err(KnnError::ZeroK));
        for sigma in [0.0, f32::NAN, f32::INFINITY, 1e-30, 1e30] {
            assert!(
                matches!(
                    GaussianKnn::new(4, sigma),
                    Err(KnnError::InvalidSigma { .. })
                ),
                "{sigma}"
            );
        }
        assert!(GaussianKnn::new(4, -0.05).is_ok());
    }

    #[test]
    fn two_points_match_hand_computation() {
        // Query at the origin, points at distance 1 and 2, σ = 1:
        // w = (e^-0.5, e^-2), features 10 and 20.
        let points = [1.0f32, 0.0, 0.0, 0.0, 2.0, 0.0];
        let features = [10.0f32, 20.0];
        let sampler = GaussianKnn::new(4, 1.0).unwrap();
        let mut out = Mat::zeros(1, 1);
        let mut idx = [0u32; 2];
        pool_reference(
            &sampler,
            mat(&points, 3),
            mat(&features, 1),
            mat(&[0.0, 0.0, 0.0], 3),
            out.as_mut(),
            Some(&mut idx),
        )
        .unwrap();
        assert_eq!(idx, [0, 1]);
        let (w0, w1) = ((-0.5f64).exp(), (-2.0f64).exp());
        let want = (10.0 * w0 + 20.0 * w1) / (w0 + w1 + 1e-8);
        assert!((f64::from(out.row(0)[0]) - want).abs() < 1e-5);
    }

    #[test]
    fn far_queries_shrink_toward_zero() {
        let sampler = GaussianKnn::new(1, 0.05).unwrap();
        let mut out = Mat::zeros(1, 2);
        pool_reference(
            &sampler,
            mat(&[0.0, 0.0, 0.0], 3),
            mat(&[1.0, -1.0], 2),
            mat(&[0.0, 0.0, 0.4], 3),
            out.as_mut(),
            None,
        )
        .unwrap();
        // d = 8σ: w = e^-32 ≈ 1.3e-14, so ŵ = w / (w + 1e-8) ≈ 1.3e-6.
        assert!(out.row(0)[0] > 0.0 && out.row(0)[0] < 1e-5);
    }

    #[test]
    fn shape_errors_are_named() {
        let sampler = GaussianKnn::new(4, 1.0).unwrap();
        let points = [0.0f32; 6];
        let index = KnnIndex::new(mat(&points, 3)).unwrap();
        let mut out = Mat::zeros(1, 2);
        let q = [0.0f32; 3];
        let err = sampler
            .pool(
                &index,
                mat(&[0.0; 6], 2),
                mat(&q, 3),
                out.as_mut(),
                None,
                Par::Seq,
            )
            .unwrap_err();
        assert!(matches!(
            err,
            KnnError::Tensor(TensorError::Dim {
                tensor: "features",
                ..
            })
        ));
        let mut idx = vec![0u32; 4];
        let err = sampler
            .pool(
                &index,
                mat(&[0.0; 4], 2),
                mat(&q, 3),
                out.as_mut(),
                Some(&mut idx),
                Par::Seq,
            )
            .unwrap_err();
        assert_eq!(
            err,
            KnnError::Tensor(TensorError::Length {
                tensor: "indices",
                expected: 2,
                actual: 4
            })
        );
        let nan_q = [0.0f32, f32::NAN, 0.0];
        let err = sampler
            .pool(
                &index,
                mat(&[0.0; 4], 2),
                mat(&nan_q, 3),
                out.as_mut(),
                None,
                Par::Seq,
            )
            .unwrap_err();
        assert_eq!(
            err,
            KnnError::InvalidCoordinate {
                tensor: "queries",
                row: 0
            }
        );
        assert_eq!(
            KnnIndex::new(MatRef::new(&[], 0, 3).unwrap()).unwrap_err(),
            KnnError::NoPoints
        );
    }
}
