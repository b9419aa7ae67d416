//! Serialized point order as Point Transformer v3 computes it.
//!
//! PTv3 attends over patches of points taken consecutively along a space-filling curve. This
//! crate turns the voxel coordinates of a batch of clouds into those orders, bit for bit as
//! the official code (`Point.serialization` and the `serialization/` encoders), and computes
//! the index side of the stride-2 `SerializedPooling`.
//!
//! * [`Curve`], [`CURVES`]: the four curves `z`, `z-trans`, `hilbert`, `hilbert-trans`
//!   (the `-trans` ones swap x and y), in the encoder's fixed order.
//! * [`serialize`]: codes `(batch << 3·depth) | curve code`, sorted orders and inverses, one
//!   [`Row`] per curve, with `depth = bit_length(max grid coordinate)` ≤ 16.
//!   [`serialize_at_depth`] fixes the depth instead.
//! * [`Serialization::permute_rows`]: the official `randperm` row shuffle, with the
//!   permutation chosen by the caller.
//! * [`Serialization::pool`] → [`Pooling`]: clusters of points sharing `(batch, grid >> 1)`,
//!   their members in CSR form, and the coarse level's serialization.
//! * [`reference`](mod@reference): slow literal encoders to test against.
//!
//! Orders are **stable** (ties, which only duplicate voxels produce, by ascending point
//! index); the official CPU `argsort` is not, so tied points may come out swapped relative to
//! the reference.
//!
//! # Example
//! ```
//! use unicorrn_serialize::{CURVES, serialize};
//!
//! // Two clouds: points 0..2 and 2..3.
//! let grid = [[5, 3, 6], [0, 0, 1], [7, 0, 2]];
//! let s = serialize(&grid, &[2, 3], &CURVES)?;
//! assert_eq!(s.depth(), 3);
//! assert_eq!(s.rows()[2].code(), &[400, 3, 512 + 451]); // hilbert
//! assert_eq!(s.rows()[2].order(), &[1, 0, 2]);
//! # Ok::<(), unicorrn_serialize::SerializeError>(())
//! ```
//!
//! # Features
//! * `std` (default): nothing beyond `unicorrn-tensor/std`; the crate is `no_std` + `alloc`.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod curve;
mod error;
mod hilbert;
mod morton;
mod offsets;
mod pooling;
pub mod reference;
mod serialization;
mod sort;

pub use curve::{CURVES, Curve, MAX_DEPTH};
pub use error::{OffsetsError, SerializeError};
pub use offsets::{batch_ids, check_offsets};
pub use pooling::Pooling;
pub use serialization::{Row, Serialization, grid_depth, serialize, serialize_at_depth};

/// The examples of `README.md`, compiled and run as doctests so that the README stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
