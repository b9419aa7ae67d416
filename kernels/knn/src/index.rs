//! A point set prepared once for many kNN queries.

use alloc::vec::Vec;
use core::fmt;

use unicorrn_tensor::{MatRef, Par, TensorError};

use crate::KnnError;
use crate::distance::{Distance, coordinates};
use crate::search::{BruteForce, search_all};
use crate::select::Neighbour;

/// A validated 3-D point set, with a k-d tree over it when the `std` feature is on.
///
/// Build it once per cloud and query it as often as needed: the decoder samples the same
/// cloud for every batch of queries. Results do not depend on how the search runs:
/// neighbours come in ascending distance, ties broken by the lower point index, exactly as
/// the brute-force [`knn_reference`](crate::knn_reference) finds them.
pub struct KnnIndex {
    points: Vec<[f32; 3]>,
    #[cfg(feature = "std")]
    tree: kiddo::ImmutableKdTree<f32, 3>,
}

impl fmt::Debug for KnnIndex {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("KnnIndex")
            .field("num_points", &self.points.len())
            .finish_non_exhaustive()
    }
}

impl KnnIndex {
    /// Indexes `points (N, 3)`.
    ///
    /// # Errors
    /// [`KnnError::NoPoints`] for `N = 0`, [`KnnError::TooManyPoints`] beyond `u32::MAX`,
    /// [`KnnError::InvalidCoordinate`] naming `"points"` and the row,
    /// [`KnnError::Tensor`] when `points` does not have 3 columns.
    pub fn new(points: MatRef<'_>) -> Result<Self, KnnError> {
        let points = checked_points(points)?;
        #[cfg(feature = "std")]
        {
            // Building from a slice fails only when the indices overflow `u32`.
            let tree = kiddo::ImmutableKdTree::new_from_slice(&points).map_err(|_| {
                KnnError::TooManyPoints {
                    count: points.len(),
                }
            })?;
            Ok(Self { points, tree })
        }
        #[cfg(not(feature = "std"))]
        Ok(Self { points })
    }

    /// `N`, the number of points (at least one).
    pub fn num_points(&self) -> usize {
        self.points.len()
    }

    /// The points, in the order given.
    pub fn points(&self) -> &[[f32; 3]] {
        &self.points
    }

    /// The `k' = min(k, N)` nearest points of every query in `queries (Q, 3)`, by `distance`.
    ///
    /// Writes row-major `Q × k'` point indices and distances (not squared), nearest first,
    /// ties by the lower index, and returns `k'` — the reference's caller clamps `k` the same
    /// way. [`Distance::Direct`] searches the k-d tree under `std`;
    /// [`Distance::MatrixProduct`] and builds without `std` compare every point.
    ///
    /// # Errors
    /// [`KnnError::ZeroK`]; [`KnnError::InvalidCoordinate`] naming `"queries"`;
    /// [`KnnError::Tensor`] naming `"queries"` (not 3 columns), `"indices"` or `"distances"`
    /// (length not `Q · k'`).
    pub fn nearest(
        &self,
        queries: MatRef<'_>,
        k: usize,
        distance: Distance,
        indices: &mut [u32],
        distances: &mut [f32],
        par: Par,
    ) -> Result<usize, KnnError> {
        let k = clamp_k(k, self.points.len())?;
        let queries = coordinates("queries", queries)?;
        check_len("indices", queries.len() * k, indices.len())?;
        check_len("distances", queries.len() * k, distances.len())?;
        let found = self.search_all(&queries, k, distance, par);
        for ((n, i), d) in found
            .iter()
            .zip(indices.iter_mut())
            .zip(distances.iter_mut())
        {
            *i = n.index;
            *d = n.distance;
        }
        Ok(k)
    }

    /// The neighbours of every query, `queries.len() × k`; `k ≤ N` already.
    pub(crate) fn search_all(
        &self,
        queries: &[[f32; 3]],
        k: usize,
        distance: Distance,
        par: Par,
    ) -> Vec<Neighbour> {
        #[cfg(feature = "std")]
        if distance == Distance::Direct {
            return search_all(
                &crate::tree::TreeSearch::new(&self.tree, &self.points),
                queries,
                k,
                par,
            );
        }
        search_all(
            &BruteForce {
                points: &self.points,
                distance,
            },
            queries,
            k,
            par,
        )
    }
}

/// The point rows, checked, with `N ≥ 1` and addressable by `u32`.
pub(crate) fn checked_points(points: MatRef<'_>) -> Result<Vec<[f32; 3]>, KnnError> {
    let points = coordinates("points", points)?;
    if points.is_empty() {
        return Err(KnnError::NoPoints);
    }
    if u32::try_from(points.len()).is_err() {
        return Err(KnnError::TooManyPoints {
            count: points.len(),
        });
    }
    Ok(points)
}

/// `k' = min(k, N)`, rejecting `k = 0`.
pub(crate) fn clamp_k(k: usize, num_points: usize) -> Result<usize, KnnError> {
    if k == 0 {
        return Err(KnnError::ZeroK);
    }
    Ok(k.min(num_points))
}

pub(crate) fn check_len(
    tensor: &'static str,
    expected: usize,
    actual: usize,
) -> Result<(), KnnError> {
    if expected == actual {
        Ok(())
    } else {
        Err(TensorError::Length {
            tensor,
            expected,
            actual,
        }
        .into())
    }
}

// The tree is shared by reference across query threads.
const _: () = {
    const fn assert_sync<T: Sync + Send>() {}
    assert_sync::<KnnIndex>();
};
