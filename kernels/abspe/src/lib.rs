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
//! # Example
//! Encode 2-D points into 4-D codes and read them back.
//! ```
//! use unicorrn_abspe::BijectivePosEncoding;
//! use unicorrn_tensor::{Mat, MatRef};
//!
//! // Linear(2 → 4): weight (4, 2), bias (4).
//! let w = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, -1.0];
//! let pe = BijectivePosEncoding::new(MatRef::new(&w, 4, 2)?, &[0.0, 0.0, 1.0, -1.0])?;
//! let x = Mat::from_vec(vec![0.25, -2.0, 3.0, 0.5], 2, 2)?;
//! let mut codes = Mat::zeros(2, 4);
//! pe.encode(x.as_ref(), codes.as_mut())?;
//! assert_eq!(codes.row(0), &[0.25, -2.0, -0.75, 1.25]); // W x + b
//! let mut back = Mat::zeros(2, 2);
//! pe.decode(codes.as_ref(), back.as_mut())?;
//! for (a, b) in back.data().iter().zip(x.data()) {
//!     assert!((a - b).abs() < 1e-5);
//! }
//! # Ok::<(), unicorrn_abspe::AbsPeError>(())
//! ```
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

/// The examples of `README.md`, compiled and run as doctests so that the README stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
