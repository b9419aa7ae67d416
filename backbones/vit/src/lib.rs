//! The CroCo-v2 ViT image encoder of UniCorrn.
//!
//! * [`VitConfig`]: depth, width, heads, MLP width, patch size, RoPE base;
//!   [`VitConfig::LARGE`] and [`large_stage2_shapes`]: the released LARGE encoder.
//! * [`Image`]: a normalised `3 × H × W` image, checked at construction.
//! * [`PatchEmbed`]: the 16×16/16 convolution, computed as one matmul over patches; tokens
//!   row-major, positions `(row, col)`.
//! * [`ImageEncoder`]: patch embedding, pre-norm blocks with the ViT RoPE 2D on q and k, and
//!   `enc_norm`; [`EncodedImage`] is its output.
//!
//! Weights load by the official names (`patch_embed.proj`, `img_encoder.enc_blocks.{i}.…`,
//! `img_encoder.enc_norm`); the same code builds the tiny fixture model and the LARGE one.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod block;
mod config;
mod encoder;
mod image;
mod patch_embed;

pub use block::{VitBlock, VitBlockScratch};
pub use config::{VitConfig, large_stage2_shapes};
pub use encoder::{EncodedImage, ImageEncoder, VitScratch};
pub use image::Image;
pub use patch_embed::PatchEmbed;
