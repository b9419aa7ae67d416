//! The brute-force reference twins: every point is a candidate, in index order.
//!
//! They are the definition the fast path is tested against (exact equality of indices, order
//! and bits), and a fallback that needs nothing but the points.

use unicorrn_tensor::{MatMut, MatRef, Par};

use crate::distance::{Distance, coordinates};
use crate::index::{check_len, checked_points, clamp_k};
use crate::pool::check_shapes;
use crate::search::{BruteForce, search_all};
use crate::{GaussianKnn, KnnError};

/// The brute-force reference of [`GaussianKnn::pool`]: the same result, from every point.
///
/// # Errors
/// As [`GaussianKnn::pool`], plus those of [`KnnIndex::new`](crate::KnnIndex::new) for `points`.
pub fn pool_reference(
    sampler: &GaussianKnn,
    points: MatRef<'_>,
    features: MatRef<'_>,
    queries: MatRef<'_>,
    out: MatMut<'_>,
    indices: Option<&mut [u32]>,
) -> Result<(), KnnError> {
    let points = checked_points(points)?;
    let k = clamp_k(sampler.k(), points.len())?;
    let queries = coordinates("queries", queries)?;
    check_shapes(points.len(), &features, queries.len(), k, &out, &indices)?;
    let brute = BruteForce {
        points: &points,
        distance: sampler.distance(),
    };
    let found = search_all(&brute, &queries, k, Par::Seq);
    sampler.combine(&found, k, features, out, indices);
    Ok(())
}

/// The brute-force reference of [`KnnIndex::nearest`](crate::KnnIndex::nearest).
///
/// # Errors
/// As [`KnnIndex::nearest`](crate::KnnIndex::nearest), plus those of [`KnnIndex::new`](crate::KnnIndex::new) for `points`.
pub fn knn_reference(
    points: MatRef<'_>,
    queries: MatRef<'_>,
    k: usize,
    distance: Distance,
    indices: &mut [u32],
    distances: &mut [f32],
) -> Result<usize, KnnError> {
    let points = checked_points(points)?;
    let k = clamp_k(k, points.len())?;
    let queries = coordinates("queries", queries)?;
    check_len("indices", queries.len() * k, indices.len())?;
    check_len("distances", queries.len() * k, distances.len())?;
    let brute = BruteForce {
        points: &points,
        distance,
    };
    let found = search_all(&brute, &queries, k, Par::Seq);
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
