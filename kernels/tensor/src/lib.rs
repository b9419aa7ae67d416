//! Shaped matrix views and the dense operations shared by every UniCorrn network.
//!
//! Use this crate when you need the numerical building blocks of the model with exactly the
//! conventions of the official PyTorch code: `Linear` as `y = x Wᵀ + b` with the weight stored
//! `(out, in)`, LayerNorm with biased variance and an explicit epsilon, exact-erf GELU, and
//! `grid_sample(bilinear, border, align_corners=False)`.
//!
//! * [`MatRef`] / [`MatMut`] / [`Mat`]: row-major matrices whose shape is checked once, when
//!   the view is made. A view may have a row stride larger than its width, so the query,
//!   key and value column blocks of a fused `qkv` projection are views, not copies.
//! * [`linear`], [`matmul`], [`layer_norm`], [`gelu_inplace`], [`softmax_inplace`]: dense ops.
//! * [`grid_sample_bilinear_border`]: bilinear sampling of a feature map.
//! * [`math`]: the one place transcendental functions come from (`libm`, or `std` where faster).
//! * [`counters`]: GEMM operation counts and time, for benchmarks.
//! * [`Par`]: how many threads an op may use; [`par_rows`] splits element-wise work by rows.
//!
//! # Example
//! A `Linear` on a column block of a wider matrix (one third of a fused `qkv`), then
//! LayerNorm.
//! ```
//! use unicorrn_tensor::{Mat, MatRef, Par, layer_norm_inplace, linear};
//!
//! // Two tokens of a fused q | k | v projection, 2 columns each; take k.
//! let qkv = Mat::from_vec((1..=12).map(|v| v as f32).collect(), 2, 6)?;
//! let k = qkv.as_ref().columns(2, 2)?; // a view: [[3, 4], [9, 10]]
//!
//! // Linear(2 → 3), weight stored (out, in) as torch stores it: y = k Wᵀ + b.
//! let w = [1.0, 0.0, 0.0, 1.0, 1.0, -1.0];
//! let mut y = Mat::zeros(2, 3);
//! linear(k, MatRef::new(&w, 3, 2)?, Some(&[0.0, 0.0, 0.5]), y.as_mut(), Par::Seq)?;
//! assert_eq!(y.data(), &[3.0, 4.0, -0.5, 9.0, 10.0, -0.5]);
//!
//! // LayerNorm over the 3 features of each token (biased variance, eps inside the root).
//! layer_norm_inplace(y.as_mut(), &[1.0; 3], &[0.0; 3], 1e-5)?;
//! let mean: f32 = y.row(0).iter().sum::<f32>() / 3.0;
//! assert!(mean.abs() < 1e-6);
//! # Ok::<(), unicorrn_tensor::TensorError>(())
//! ```
//!
//! # Features
//! * `std` (default): `linear` and `matmul` run on our packed GEMM, with AVX-512 or AVX2+FMA
//!   micro-kernels chosen at run time (both give bit-identical results; the environment
//!   variable `UNICORRN_GEMM=avx512|avx2|faer` overrides the choice), on faer's matmul on
//!   other CPUs, and may use threads. Without `std` a portable loop is used; results agree
//!   to rounding. The only `unsafe` code of the crate is the micro-kernels' module.
#![no_std]
#![deny(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod activation;
pub mod counters;
mod error;
#[cfg(feature = "std")]
mod gemm;
mod linear;
pub mod math;
mod norm;
mod par;
mod par_rows;
mod sample;
#[cfg(feature = "std")]
mod simd;
mod softmax;
mod view;

pub use activation::{gelu, gelu_inplace};
pub use error::TensorError;
pub use linear::{PackedMat, Store, linear, linear_store, matmul, matmul_packed};
pub use norm::{layer_norm, layer_norm_inplace};
pub use par::{Par, about_equal};
pub use par_rows::par_rows;
pub use sample::{FeatureMapRef, grid_sample_bilinear_border};
pub use softmax::softmax_inplace;
pub use view::{Mat, MatMut, MatRef};

/// The examples of `README.md`, compiled and run as doctests so that the README stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
