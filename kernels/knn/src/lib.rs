//! Gaussian kNN pooling of point features, as UniCorrn's decoder samples 3-D descriptors
//! (spec §6.3, pitfall 17).
//!
//! For each query the `k` nearest points are found, weighted by `exp(−d² / (2σ²))`,
//! normalised with a `+1e-8` in the denominator, and their features averaged. Use this crate
//! for that pooling, or for exact kNN over a 3-D point set that is queried many times.
//!
//! * [`KnnIndex`]: a point set prepared once (a kiddo k-d tree under `std`), with
//!   [`KnnIndex::nearest`] for indices and distances.
//! * [`GaussianKnn`]: `k`, `σ` and the [`Distance`] form; [`GaussianKnn::pool`] pools.
//! * [`knn_reference`], [`pool_reference`]: the brute-force twins, which the fast path
//!   matches exactly (indices, order and bits).
//!
//! Conventions: neighbours come in ascending distance, ties broken by the lower point index;
//! `k` is clamped to `min(k, N)` as the reference's caller does; indices are `u32`.
//!
//! # Features
//! * `std` (default): the k-d tree (kiddo) and threads. Without it every search is brute
//!   force, with the same results.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod distance;
mod error;
mod index;
mod pool;
mod reference;
mod search;
mod select;
#[cfg(feature = "std")]
mod tree;

pub use distance::Distance;
pub use error::KnnError;
pub use index::KnnIndex;
pub use pool::GaussianKnn;
pub use reference::{knn_reference, pool_reference};
