//! Poses from correspondences, and the metrics the official benchmarks score them with.
//!
//! Matches are rarely the goal: users want the rigid transform between two scans, the pose
//! of a camera in a map, or the relative pose of two cameras. This crate turns UniCorrn's
//! correspondences into those, with seeded, order-invariant RANSAC, and implements the
//! official evaluation protocols and the point-cloud pre-processing the model expects.
//!
//! * Rigid registration (3-D ↔ 3-D): [`kabsch`] / [`umeyama`] (weighted least squares,
//!   optional scale) and [`rigid_ransac`].
//! * Camera pose (2-D ↔ 3-D): [`p3p`] (Lambda Twist), [`pnp_ransac`] with Gauss-Newton
//!   refinement ([`refine_pnp`]), for a pinhole [`Intrinsics`].
//! * The official benchmarks' RANSACs, to reproduce their numbers: [`rigid_ransac_open3d`]
//!   (Open3D's `registration_ransac_based_on_correspondence`: samples with replacement,
//!   nearest-neighbour fitness between the clouds, ties broken by RMSE, no refit;
//!   [`evaluate_registration_open3d`] is its score) and [`pnp_ransac_opencv`] (OpenCV's
//!   `solvePnPRansac` with `SOLVEPNP_P3P`: 4-point samples, inlier count, the adaptive
//!   [`opencv_ransac_update_num_iters`], a refit on the inliers), plus the pcd2img benchmark's
//!   pixel clamping ([`pcd2img_pixel`]). They differ from our own estimators above, which are
//!   LO-RANSAC with MSAC scoring and order-invariant.
//! * Two views (2-D ↔ 2-D): [`fundamental_eight_point`] / [`fundamental_ransac`]
//!   (normalised 8-point), [`essential_five_point`] (Stewénius–Nistér) inside
//!   [`essential_ransac`], [`recover_pose`] by cheirality, [`refine_relative_pose`] on the
//!   Sampson error ([`sampson_distance`]), and [`homography_dlt`] / [`homography_ransac`]
//!   for planar scenes.
//! * Pre-processing: [`voxel_coords`] (the official `GridSample`), [`normalize_coord`] /
//!   [`denormalize`] (unit-sphere normalisation; [`normalize_coord_f64`] / [`denormalize_f64`]
//!   for f64 clouds, kept f64 as the official code keeps a float64 array).
//! * Metrics: [`metrics`] (IR, FMR, RR, RRE/RTE, pose AUC, the per-scene 2D-3D recall, the
//!   ModelNet chamfer distance).
//! * Building blocks: [`RigidTransform`], [`Similarity`], [`Intrinsics`], [`RansacOptions`]
//!   / [`RansacEstimate`], [`SplitMix64`], [`GeometryError`], and the input traits
//!   [`Point2`] / [`Point3`] (f32 or f64 arrays, glam vectors).
//!
//! Every solver works in f64 and returns a named [`GeometryError`] instead of panicking on
//! bad input (mismatched lengths, too few correspondences, NaN, coincident or collinear
//! points). Every RANSAC takes correspondence slices and [`RansacOptions`] (threshold,
//! confidence, iteration cap, seed) and returns the model with its inlier indices; it is
//! LO-RANSAC with MSAC scoring, and sorts the correspondences canonically first, so a
//! result depends on the *set* of correspondences and the seed, not on their order.
//!
//! # Example
//! A camera pose from 2-D ↔ 3-D matches, one of them wrong.
//! ```
//! use unicorrn_geometry::{Intrinsics, RansacOptions, pnp_ransac};
//!
//! let k = Intrinsics::new(100.0, 100.0, 50.0, 50.0)?;
//! // World points 5 m in front of a camera at the origin (identity pose).
//! let world = [
//!     [0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [0.0, 1.0, 5.0], [1.0, 1.0, 6.0],
//!     [-1.0, 0.5, 4.0], [0.5, -1.0, 7.0], [-0.5, -0.5, 5.5],
//! ];
//! let mut pixels: Vec<[f64; 2]> =
//!     world.iter().map(|&[x, y, z]| [100.0 * x / z + 50.0, 100.0 * y / z + 50.0]).collect();
//! pixels[6] = [90.0, 10.0]; // a wrong match
//!
//! let estimate = pnp_ransac(&pixels, &world, &k, &RansacOptions::new(1.0).with_seed(3))?;
//! assert_eq!(estimate.inliers, [0, 1, 2, 3, 4, 5]);
//! assert!(estimate.model.translation.length() < 1e-6);
//! # Ok::<(), unicorrn_geometry::GeometryError>(())
//! ```
//!
//! # Features
//! The crate is `no_std` + `alloc`; transcendentals come from `libm` either way.
//! * `std` (default): faer's std support (run-time SIMD dispatch in its decompositions,
//!   which may change results in the last bits).
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod degeneracy;
mod eigen;
mod error;
mod essential;
mod fundamental;
mod grid;
mod homography;
mod intrinsics;
mod kabsch;
mod kdtree;
mod linalg;
mod math;
pub mod metrics;
mod normalize;
mod open3d_ransac;
mod opencv_pnp;
mod p3p;
mod pnp;
mod point;
mod poly;
mod ransac;
mod rigid;
mod rng;
mod transform;
mod two_view;

/// The vector and matrix types of the public API ([`glam::DVec3`], [`glam::DMat3`], …),
/// re-exported so that a user needs no `glam` dependency of their own, nor the same version.
pub use glam;

pub use error::{GeometryError, Result};
pub use essential::{essential_five_point, sampson_distance};
pub use fundamental::{fundamental_eight_point, fundamental_ransac};
pub use grid::voxel_coords;
pub use homography::{apply_homography, homography_dlt, homography_ransac};
pub use intrinsics::Intrinsics;
pub use kabsch::{kabsch, umeyama};
pub use normalize::{
    MAX_COORDINATE, NORMALIZE_EPS, NormMeta, denormalize, denormalize_f64, first_too_large,
    normalize_coord, normalize_coord_f64,
};
pub use open3d_ransac::{
    Open3dRansacEstimate, Open3dRansacOptions, Open3dScore, evaluate_registration_open3d,
    rigid_ransac_open3d,
};
pub use opencv_pnp::{
    OPENCV_P3P_MODEL_POINTS, OpencvPnpEstimate, OpencvPnpOptions, opencv_ransac_update_num_iters,
    pcd2img_pixel, pcd2img_pixel_index, pnp_ransac_opencv,
};
pub use p3p::p3p;
pub use pnp::{PNP_MIN_CORRESPONDENCES, pnp_ransac, refine_pnp};
pub use point::{Point2, Point3};
pub use ransac::{RansacEstimate, RansacOptions, required_iterations};
pub use rigid::rigid_ransac;
pub use rng::SplitMix64;
pub use transform::{RigidTransform, Similarity};
pub use two_view::{
    RelativePose, essential_ransac, essential_ransac_normalized, recover_pose, refine_relative_pose,
};

/// The examples of `README.md`, compiled and run as doctests so that the README stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
