//! Attention kernels of UniCorrn: the decoder's Gaussian attention with several value
//! streams, and standard multi-head scaled-dot-product attention (SDPA).
//!
//! Use this crate for any softmax attention of the model. Each kind comes as a streaming
//! kernel (blocked GEMMs, online softmax, caller-owned [`AttentionScratch`], optional
//! threads) and a reference twin that materialises every logit; the two agree up to
//! rounding and the property tests hold them to it.
//!
//! * [`gaussian_attention`] / [`gaussian_attention_reference`] with [`GaussianParams`]:
//!   `softmax(−‖q − k‖² / D)` (`D` = head dim, not its square root), one softmax shared by
//!   several value streams of different widths. [`GaussianMemory`] prepares the keys and
//!   values once for many sets of queries (a decoder layer's memory and its query chunks).
//! * [`sdpa`] / [`sdpa_reference`] with [`SdpaParams`]: `softmax(q kᵀ · scale) v`.
//! * [`AttentionScratch`]: the streaming kernels' working memory, and their block sizes.
//! * [`AttentionError`] and [`Operand`]: named refusals.
//!
//! # Head layout
//! `q` and `k` are `N × H·dh`; head `h` is the column block `h·dh .. (h+1)·dh`. A value
//! stream of width `W` is split the same way into `H` blocks of `W / H`, and head `h`'s
//! result lands in the same columns of the stream's output (heads concatenated in head
//! order). Inputs may be column blocks of a wider matrix, e.g. the q, k, v thirds of a fused
//! `qkv` projection.
//!
//! # Example
//! One decoder layer's cross-attention: one head of 256, three value streams.
//! ```
//! use unicorrn_attention::{AttentionScratch, GaussianParams, gaussian_attention};
//! use unicorrn_tensor::{Mat, Par};
//!
//! let (queries, keys) = (3, 5);
//! let q = Mat::zeros(queries, 256);
//! let k = Mat::zeros(keys, 256);
//! let (v, res, gm) = (Mat::zeros(keys, 256), Mat::zeros(keys, 256), Mat::zeros(keys, 4));
//! let (mut x, mut r, mut g) = (
//!     Mat::zeros(queries, 256),
//!     Mat::zeros(queries, 256),
//!     Mat::zeros(queries, 4),
//! );
//! let mut scratch = AttentionScratch::new(); // keep it across calls
//! gaussian_attention(
//!     q.as_ref(),
//!     k.as_ref(),
//!     &[v.as_ref(), res.as_ref(), gm.as_ref()],
//!     &mut [x.as_mut(), r.as_mut(), g.as_mut()],
//!     GaussianParams::for_head_dim(1, 256), // D = 256
//!     &mut scratch,
//!     Par::threads(2),
//! )?;
//! # Ok::<(), unicorrn_attention::AttentionError>(())
//! ```
//!
//! # Numerics and validation
//! * Shapes: at least one head, a non-zero head dim, widths divisible by the number of
//!   heads, at least one key. Zero queries or zero-width value streams are fine.
//! * Every input is scanned once before any work (cost `O((Nq + Nk)·H·dh + Nk·ΣW)`, against
//!   `O(Nq·Nk·(H·dh + ΣW))` for the attention): NaN or Inf anywhere is refused, as are query
//!   or key rows with squared norm above [`MAX_ROW_SQUARED_NORM`] and values above
//!   `f32::MAX / (2·Nk)` in magnitude. Within these bounds no intermediate can be NaN, so
//!   **a successful call leaves only finite numbers in the outputs**, whatever the logits'
//!   magnitude (logits of `−1e8` are fine: the softmax subtracts the running maximum).
//!   Logits that overflow through a huge scale or a tiny divisor are clamped to `±f32::MAX`.
//! * The streaming Gaussian kernel drops the per-query constant `−‖q‖²` of
//!   `−‖q − k‖² = 2q·k − ‖k‖² − ‖q‖²` (the softmax is invariant to it). Like the reference
//!   implementation's augmented-vector trick it suffers cancellation when the vectors are
//!   long compared with their differences (spec §10 item 29).
//! * The online softmax accumulates in `f32`, as xFormers does; expect ~1e-6 relative
//!   differences from a one-shot softmax.
//!
//! # Features
//! * `std` (default): `unicorrn-tensor`'s run-time dispatched GEMMs and up to
//!   [`Par`](unicorrn_tensor::Par) threads on rayon's pool. Without it, portable loops on one
//!   thread; same results up to rounding.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod check;
mod error;
mod gaussian;
mod logits;
mod reference;
mod rows;
mod scratch;
mod sdpa;
mod stream;

pub use check::MAX_ROW_SQUARED_NORM;
pub use error::{AttentionError, Operand};
pub use gaussian::{
    GaussianMemory, GaussianParams, gaussian_attention, gaussian_attention_reference,
};
pub use scratch::AttentionScratch;
pub use sdpa::{SdpaParams, sdpa, sdpa_reference};
/// The bf16 kernels a call may ask for ([`GaussianParams::bf16`], [`SdpaParams::bf16`]).
pub use unicorrn_bf16_gemm::Backend as Bf16Backend;

/// The examples of `README.md`, compiled and run as doctests so that the README stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
