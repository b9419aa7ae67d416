//! Structure-from-motion outputs for `unicorrn match-pairs`: what COLMAP and hloc read.
//!
//! * Keypoints: a detector-free matcher gives every pair its own matched positions, while
//!   COLMAP and hloc want one keypoint list per image. A [`KeypointSet`] per image merges
//!   the positions within a radius ([`DEFAULT_MERGE_RADIUS_PX`]) into one keypoint;
//!   [`one_to_one`] then keeps each pair's matches one-to-one.
//! * COLMAP: [`ColmapDatabase`] writes a database with COLMAP 3.8's schema
//!   ([`COLMAP_SCHEMA_VERSION`], read by COLMAP 3.8 and by current COLMAP and pycolmap):
//!   [`Camera`]s ([`CameraModel`]), images, keypoints, matches and
//!   [`TwoViewGeometry`]s ([`TwoViewConfig`], [`RelativePose`], [`Mat3`]) under COLMAP's
//!   [`pair_id`] ([`pair_id_to_images`], [`MAX_NUM_IMAGES`]); `matched_pairs` lists what a
//!   resumed run skips.
//! * hloc (feature `hloc`, on by default; it links the system libhdf5): `HlocFeatures`
//!   (`features.h5`) and `HlocMatches` (`matches.h5`, keyed by `names_to_pair`);
//!   `has_pair` tells a resumed run what to skip.
//! * [`SfmError`] names the image, pair or file that was refused.
//!
//! Pixel frames: the crate's inputs are in the pipelines' frame, where x = 0 is the left
//! edge of the image and pixel `j`'s centre is at `x = j + 0.5`
//! (`unicorrn_protocol::rules`). COLMAP uses the same frame (the first pixel's centre is at
//! (0.5, 0.5)), so [`ColmapDatabase`] stores positions unchanged ([`COLMAP_PIXEL_OFFSET`]
//! is 0); hloc puts the first pixel's centre at (0, 0), so `HlocFeatures` adds
//! `HLOC_PIXEL_OFFSET` (−0.5).
#![forbid(unsafe_code)]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a runtime crate"
)]

mod colmap;
mod error;
#[cfg(feature = "hloc")]
mod hloc;
mod keypoints;

pub use colmap::{
    COLMAP_PIXEL_OFFSET, COLMAP_SCHEMA_VERSION, Camera, CameraModel, ColmapDatabase,
    MAX_NUM_IMAGES, Mat3, RelativePose, TwoViewConfig, TwoViewGeometry, pair_id, pair_id_to_images,
};
pub use error::SfmError;
#[cfg(feature = "hloc")]
pub use hloc::{HLOC_PIXEL_OFFSET, HlocFeatures, HlocMatches, names_to_pair};
pub use keypoints::{DEFAULT_MERGE_RADIUS_PX, KeypointSet, one_to_one};
