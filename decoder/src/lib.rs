//! UniCorrn after the backbones (modules are documented one by one; each is parity-tested
//! against the official fixtures).
//!
//! * [`fusion`]: the feature-fusion encoder — modal input projections and the cross-view
//!   blocks, applied in both directions with shared weights, then `dec_norm`.
//! * [`upsample`]: the 2D upsampler (concatenate, Mlp, pixel shuffle ×4) and the 3D one
//!   (serialized unpooling onto level 1, then PTv3 blocks).
//! * [`matching`]: the dual-stream matching decoder — descriptor sampling, Gaussian attention
//!   shared by the appearance, position and coordinate streams, the final decode.
//! * [`large_stage2_shapes`]: this crate's part of the released LARGE state dict.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod fusion;
pub mod matching;
pub mod upsample;

use alloc::string::String;
use alloc::vec::Vec;

/// The keys and shapes of the LARGE stage-2 state dict this crate loads (`feat_encoder.*`,
/// `decoder.*`; 601 tensors, in registration order), for random weights of the released
/// shapes without a download. Each module's config has its released shape as `LARGE`
/// ([`fusion::FusionConfig::LARGE`], [`upsample::UpsamplerConfigs::LARGE`],
/// [`matching::MatchingConfig::LARGE`]).
pub fn large_stage2_shapes() -> Vec<(String, Vec<usize>)> {
    unicorrn_nn::parse_shapes(include_str!("../presets/large-stage2-state-dict.txt"))
}
