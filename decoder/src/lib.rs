//! UniCorrn after the backbones (modules are documented one by one; each is parity-tested
//! against the official fixtures).
//!
//! * [`fusion`]: the feature-fusion encoder — modal input projections and the cross-view
//!   blocks, applied in both directions with shared weights, then `dec_norm`.
//! * [`upsample`]: the 2D upsampler (concatenate, Mlp, pixel shuffle ×4) and the 3D one
//!   (serialized unpooling onto level 1, then PTv3 blocks).
//! * [`matching`]: the dual-stream matching decoder — descriptor sampling, Gaussian attention
//!   shared by the appearance, position and coordinate streams, the final decode.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod fusion;
pub mod matching;
pub mod upsample;
