//! bf16 × bf16 → f32 Linear for UniCorrn: `out (+)= x Wᵀ + b` with the weight rounded to
//! bf16 once, `x` rounded to bf16 as it is packed, and f32 accumulation and output.
//!
//! * [`PackedBf16`]: the weight `W (out, in)` as `torch.nn.Linear` stores it, rounded and
//!   packed once (from f32, bf16 values or little-endian bf16 bytes).
//! * [`linear_bf16`]: the product on the calling thread; [`linear_bf16_par`] (feature
//!   `std`) splits it into independent row (or column) parts on rayon's pool.
//! * [`PackedRows`] and [`product_bf16`]: `x` packed once, then blocks of the product (a
//!   range of output features, a range of `k`) — the two products of an attention tile.
//!   [`PackedBf16::from_rows`] and [`PackedBf16::from_columns`] pack keys and values
//!   straight from strided f32 views.
//! * [`Backend`]: which kernel runs. [`Backend::detect`] picks the fastest the CPU has:
//!   **AMX** (`TDPBF16PS` tiles), then **AVX512-BF16** (`VDPBF16PS`), then **AVX2** (bf16
//!   widened to f32 as it is used, FMA; for CPUs without AVX-512), then the **portable**
//!   f32 fallback. [`Backend::selected`] honours the override [`BACKEND_ENV`]
//!   (`UNICORRN_BF16_BACKEND=amx|avx512bf16|avx2|portable`). Asking for a backend the CPU
//!   lacks is an error ([`Bf16Error::Unsupported`]), never a crash: a CPU without AMX never
//!   executes an AMX instruction.
//! * [`round_to_bf16`]: the rounding every backend applies (nearest, ties to even;
//!   subnormals to zero, exactly Intel's `VCVTNE2PS2BF16`).
//!
//! # Accuracy
//! Let `x̃`, `w̃` be the bf16-rounded inputs and `K = in_features`. Products of two bf16
//! values are exact in f32, so every backend returns the exact `Σₖ x̃ₖ w̃ₖ + b (+ out)`
//! up to the f32 rounding of its additions, in some order:
//!
//! `|y − y_exact(x̃, w̃)| ≤ (K + 2) · 2⁻²⁴ · (Σₖ |x̃ₖ w̃ₖ| + |b| + |out|)`
//!
//! (plus `(K + 2) · 2⁻¹²⁶` for products the hardware flushes as denormal). Against the
//! unrounded f32 inputs, each rounding is at most a relative `2⁻⁸`, so
//! `|y − y_exact(x, w)| ≤ (2⁻⁷ + 2⁻¹⁶) · Σₖ |xₖ wₖ|` more. Backends differ from each
//! other by at most twice the first bound. `tests/props.rs` checks all three.
//!
//! # Example
//! ```
//! use unicorrn_bf16_gemm::{Backend, F32View, F32ViewMut, PackedBf16, linear_bf16};
//!
//! // W (out 2, in 3), as torch.nn.Linear stores it; x has 2 rows.
//! let w = PackedBf16::from_f32(&[1.0, 2.0, 3.0, -1.0, 0.5, 0.25], 2, 3)?;
//! let x = [1.0, 1.0, 1.0, 2.0, 0.0, 4.0];
//! let mut y = [0.0; 4];
//! let backend = Backend::selected()?; // UNICORRN_BF16_BACKEND, else the fastest here
//! linear_bf16(
//!     F32View::new(&x, 2, 3)?,
//!     &w,
//!     Some(&[0.5, 0.0]),
//!     F32ViewMut::new(&mut y, 2, 2)?,
//!     false,
//!     backend,
//! )?;
//! assert_eq!(y, [6.5, -0.25, 14.5, -1.0]);
//! # Ok::<(), unicorrn_bf16_gemm::Bf16Error>(())
//! ```
//!
//! # Features
//! * `std` (default): run-time CPU detection, the Linux AMX permission request, the
//!   environment override and [`linear_bf16_par`]. Without it the crate is `no_std` +
//!   `alloc` and only [`Backend::Portable`] is supported (the others return
//!   [`Bf16Error::Unsupported`]).
#![no_std]
#![deny(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod backend;
mod convert;
mod error;
mod gemm;
mod packed;
mod portable;
mod rows;
mod view;
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[allow(
    unsafe_code,
    reason = "AMX through asm!, AVX512-BF16 and AVX2 intrinsics, CPUID/XGETBV and the arch_prctl syscall"
)]
mod x86;

pub use backend::{BACKEND_ENV, Backend};
pub use convert::round_to_bf16;
pub use error::Bf16Error;
#[cfg(feature = "std")]
pub use gemm::linear_bf16_par;
pub use gemm::{linear_bf16, product_bf16};
pub use half::bf16;
pub use packed::PackedBf16;
pub use rows::PackedRows;
pub use view::{F32View, F32ViewMut};
