//! The two upsamplers after the fusion (spec §4.5, §4.6), both owned by `feat_encoder`.
//!
//! * [`ImageUpsampler`] (`img_upsampler`, CatMLPUpsampler2D): `[backbone | fused]` → Mlp →
//!   pixel shuffle ([`pixel_shuffle`]) onto a grid `factor` times finer.
//! * [`PointUpsampler`] (`pcd_upsampler`, PTv3Upsampler3D): serialized unpooling from the last
//!   level onto its parent, then PTv3 blocks on the parent level.
//! * [`UpsamplerConfigs`]: both configurations (`FEAT_ENCODER.{IMG,PCD}_UPSAMPLER.*`).

mod image;
mod points;

pub use image::{ImageTokens, ImageUpsampler, ImageUpsamplerConfig, UpsampledImage, pixel_shuffle};
pub use points::{PointUpsampler, PointUpsamplerConfig, PointUpsamplerScratch};

/// The configurations of both upsamplers.
#[derive(Clone, Debug, PartialEq)]
pub struct UpsamplerConfigs {
    /// `FEAT_ENCODER.IMG_UPSAMPLER.*`.
    pub image: ImageUpsamplerConfig,
    /// `FEAT_ENCODER.PCD_UPSAMPLER.*`.
    pub points: PointUpsamplerConfig,
}

impl UpsamplerConfigs {
    /// The released LARGE stage-2 upsamplers; the model's LARGE preset is built from them.
    pub const LARGE: Self = Self {
        image: ImageUpsamplerConfig::LARGE,
        points: PointUpsamplerConfig::LARGE,
    };
}
