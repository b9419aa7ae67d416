//! The three rotary position embeddings (RoPE) of UniCorrn, computed in float32 exactly as
//! the official PyTorch code computes them.
//!
//! Use this crate to rotate the queries and keys of an attention layer by token positions.
//! UniCorrn has three different RoPEs (spec §7, pitfall 13), one type each so that they
//! cannot be mixed up:
//!
//! | type | used in | positions | base | pairs | dims ← axis |
//! |---|---|---|---|---|---|
//! | [`RopeVit2d`] | CroCo ViT | integer `(row, col)` | 100 | `(j, j+d/4)` in each half | `[row ‖ col]` halves |
//! | [`RopeContinuous2d`] | fusion, decoder (image side) | float `(x, y)` | 10000 | `(2i, 2i+1)` | `[x ‖ y]` halves |
//! | [`Rope3d`] | PTv3, fusion, decoder (point side) | float `(x, y, z)` | 10000 | `(2i, 2i+1)` | `[x ‖ y ‖ z]` blocks, truncated to `d` |
//!
//! Each variant turns a position set into a [`RopeTable`] (cos and sin of every token and
//! pair) once; the table then rotates every head of q, and of k when k has the same
//! positions, in place ([`RopeTable::apply`]). [`RopeLayout`] names the two pairings.
//!
//! Frequencies, angles (`position · frequency`) and rotations are float32 with the
//! reference's order of operations (spec pitfall 30); cos and sin come from
//! [`unicorrn_tensor::math::sin_cos`].
//!
//! # Example
//! ```
//! use unicorrn_rope::Rope3d;
//! use unicorrn_tensor::{Mat, Par};
//!
//! // Two tokens, two heads of 16, a fused `q | k | v` buffer.
//! let rope = Rope3d::new(16)?;
//! let table = rope.table(&[[0.0, 0.0, 0.0], [0.5, 0.1, -0.2]], Par::Seq)?;
//! let mut qkv = Mat::zeros(2, 3 * 32);
//! let mut view = qkv.as_mut();
//! table.apply(view.columns_mut(0, 32)?, 2, Par::Seq)?; // q
//! table.apply(view.columns_mut(32, 32)?, 2, Par::Seq)?; // k
//! # Ok::<(), unicorrn_tensor::TensorError>(())
//! ```
//!
//! # Features
//! * `std` (default): large tables are built and applied on up to [`Par`] threads. The
//!   result does not depend on the thread count.
//!
//! [`Par`]: unicorrn_tensor::Par
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod continuous2d;
mod par;
mod plan;
mod rope3d;
mod table;
mod vit2d;

pub use continuous2d::RopeContinuous2d;
pub use rope3d::Rope3d;
pub use table::{RopeLayout, RopeTable};
pub use vit2d::RopeVit2d;

#[cfg(test)]
mod testing;

/// The examples of `README.md`, compiled and run as doctests so that the README stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
