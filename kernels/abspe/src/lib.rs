//! The bijective absolute position encoding of UniCorrn's query decoder, and the pseudo-inverse
//! it needs.
//!
//! The decoder carries query positions as `R`-dimensional codes `p = W x + b` of 2-D or 3-D
//! coordinates `x` (a `torch.nn.Linear(c → R)`), and reads positions back with the
//! Moore–Penrose pseudo-inverse, `x = W⁺ (p − b)` (spec §6.4, pitfall 18). Use this crate for
//! that pair of maps, or when you need a small, dependable SVD or pseudo-inverse in `no_std`.
//!
//! * [`BijectivePosEncoding`]: `encode` (`N × c → N × R`) and `decode` (`Q × R → Q × c`),
//!   with `W⁺` computed once when the encoding is built.
//! * [`pseudo_inverse`], [`pseudo_inverse_with_rcond`]: `A⁺` of an f32 matrix, computed in
//!   f64 with `torch.pinverse`'s cutoff ([`TORCH_PINVERSE_RCOND`]) or your own.
//! * [`Svd`]: the thin SVD behind them, by one-sided Jacobi rotations in f64.
//!
//! # Features
//! * `std` (default): nothing beyond `unicorrn-tensor/std` (its faster `sqrt`). The maths is
//!   the same without it.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod encoding;
mod error;
mod pinv;
mod svd;

pub use encoding::BijectivePosEncoding;
pub use error::{AbsPeError, SvdError};
pub use pinv::{TORCH_PINVERSE_RCOND, pseudo_inverse, pseudo_inverse_with_rcond};
pub use svd::Svd;
