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
//! # Example
//! ```
//! use unicorrn_knn::{GaussianKnn, KnnIndex};
//! use unicorrn_tensor::{Mat, Par};
//!
//! // Four points, features (N × 2); pool at one query with k = 2, σ = 0.5.
//! let points = Mat::from_vec(
//!     vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 3.0, 3.0, 3.0],
//!     4,
//!     3,
//! )?;
//! let features = Mat::from_vec(vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 9.0, 9.0], 4, 2)?;
//! let index = KnnIndex::new(points.as_ref())?;
//! let query = Mat::from_vec(vec![0.1, 0.0, 0.0], 1, 3)?;
//! let mut out = Mat::zeros(1, 2);
//! let mut nearest = [0u32; 2];
//! GaussianKnn::new(2, 0.5)?.pool(
//!     &index,
//!     features.as_ref(),
//!     query.as_ref(),
//!     out.as_mut(),
//!     Some(&mut nearest),
//!     Par::Seq,
//! )?;
//! assert_eq!(nearest, [0, 1]);
//! // w = exp(−d² / (2σ²)) for d = 0.1 and 0.9, normalised.
//! let (w0, w1) = ((-0.02f32).exp(), (-1.62f32).exp());
//! assert!((out.row(0)[0] - w0 / (w0 + w1)).abs() < 1e-6);
//! # Ok::<(), unicorrn_knn::KnnError>(())
//! ```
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

/// The examples of `README.md`, compiled and run as doctests so that the README stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
