//! End-to-end pipelines as the official inference code runs them (spec §8): from pixels
//! and points in the user's own units to matches in the same units.
//!
//! * Inputs: [`prepare_image`] (ImageNet normalisation, bilinear resize to the network
//!   size; 2D-2D) or [`prepare_image_2d3d`] (antialiased uint8 resize, then normalisation;
//!   2D-3D) into a [`PreparedImage`]; [`prepare_cloud`] (unit sphere and 2 cm grid, in the
//!   order the [`CloudRole`] needs; [`prepare_cloud_f64`] keeps f64 coordinates f64) into a
//!   [`PreparedCloud`].
//! * 2D↔2D: [`match_coarse`], [`match_coarse_to_fine`] (crop refinement, [`fine`]; a
//!   [`Refinement`] picks what it refines, [`Selection`], and the sub-pixel scale) and
//!   [`match_cycle`] (bidirectional consistency); queries are [`Queries2d`], the official
//!   [`grid_queries`], or keypoints sampled by confidence ([`sample_keypoints`]).
//! * With clouds: [`locate`] (image → cloud), [`locate_reverse`] (cloud → image),
//!   [`register`] (cloud → cloud, optional cycle filter).
//! * Every pipeline returns a [`MatchSet`] of [`Coords`]; [`rigid_pose`], [`camera_pose`]
//!   and [`relative_pose`] turn one into a pose.
//! * One [`Request`] (two [`Side`]s, [`Queries`], a [`Mode`], [`Settings`]) is what the
//!   `unicorrn` commands and the server both make; [`run`] prepares its sides and calls the
//!   pipeline of its direction, returning a [`Response`]; [`run_with`] takes and gives back
//!   the sides' encodings ([`SideEncodings`]), for callers that see an input again. The official defaults
//!   ([`PIXEL_GRID_STEP`], [`CYCLE_RADIUS_PX`], [`VOXEL_SIZE`], …) live there once.
//! * Many pairs: [`PairPlan`] (exhaustive, sequential, listed) and [`match_pairs`], an
//!   iterator of [`PairMatches`] that encodes each image once and keeps the prepared images
//!   within a byte budget ([`PairOptions`], [`PairStats`]).
//! * [`PipelineError`] names the stage and the input that was refused ([`InputName`]).
#![forbid(unsafe_code)]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a runtime crate"
)]

mod clouds;
mod encodings;
mod error;
pub mod fine;
mod finite;
mod images;
mod matches;
mod pairs;
mod pose;
mod prepare;
mod request;
mod select;

pub use clouds::{locate, locate_reverse, register};
pub use error::{InputName, PipelineError};
pub use images::{
    Queries2d, grid_queries, match_coarse, match_coarse_to_fine, match_cycle, sample_keypoints,
};
pub use matches::{Coords, MatchSet};
pub use pairs::{
    PairError, PairMatcher, PairMatches, PairOptions, PairPlan, PairStats, match_pairs,
};
pub use pose::{camera_pose, relative_pose, rigid_pose};
pub use prepare::{
    CloudRole, PreparedCloud, PreparedImage, VOXEL_SIZE, prepare_cloud, prepare_cloud_f64,
    prepare_image, prepare_image_2d3d,
};
pub use request::{
    CYCLE_GRID_STEP, CYCLE_RADIUS_3D, CYCLE_RADIUS_PX, MAX_POINT_QUERIES, Mode, PIXEL_GRID_STEP,
    Prepared, Queries, Request, Response, Settings, Side, SideEncodings, Which, evenly_spaced, run,
    run_with,
};
pub use select::{
    CONF_THRESHOLD, CONF_TOP_K, KEYPOINT_CELL, KEYPOINT_COUNT, KEYPOINT_TEMPERATURE, Refinement,
    Selection, keypoint_grid, sample_by_confidence, select_by_confidence,
};
