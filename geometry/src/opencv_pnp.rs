//! OpenCV's `solvePnPRansac(..., flags=SOLVEPNP_P3P)`, as the official 7-Scenes and RGB-D
//! Scenes v2 benchmarks call it, re-implemented from its definition (OpenCV 3.4 – 5.1,
//! `solvepnp.cpp` and `ptsetreg.cpp`'s `RANSACPointSetRegistrator`), so that benchmark numbers
//! can be reproduced without OpenCV; and the pixel clamping of the official pcd2img benchmark.
//!
//! The official wrapper (`registration_with_pnp_ransac` in `vision3d/utils/opencv.py`) calls
//! `cv2.solvePnPRansac(points, pixels, K, zeros(4, 1), iterationsCount=50000,
//! reprojectionError=8.0, flags=cv2.SOLVEPNP_P3P)`, so the confidence is OpenCV's default
//! 0.99 and the search stops adaptively. OpenCV then:
//!
//! 1. with exactly 4 correspondences, skips RANSAC: P3P on the four, all four inliers;
//! 2. otherwise draws 4 *distinct* correspondences (`model_points = 4` for P3P): P3P on the
//!    first three, and of its up to four poses the one with the smallest sum of squared
//!    reprojection errors over all four (one model per sample);
//! 3. counts inliers as squared reprojection error `≤ reprojectionError²`; the projection is
//!    `projectPoints`, which divides by `z` whatever its sign (`1/z`, or 1 for `z = 0`), so a
//!    point behind the camera can be an inlier;
//! 4. keeps a model if it has strictly more inliers than the best so far and at least 4, and
//!    then sets `niters = RANSACUpdateNumIters(confidence, outliers / n, 4, niters)`
//!    ([`opencv_ransac_update_num_iters`]);
//! 5. fails (`false`, no pose) if no model reached 4 inliers;
//! 6. refits on the best model's inliers with `SOLVEPNP_EPNP` and returns that pose, with the
//!    *best model's* inlier mask (not recomputed after the refit).
//!
//! OpenCV's generator is re-seeded with the same constant on every call, so its result is
//! deterministic; ours is seeded with [`SplitMix64`] and cannot match its draws.

use alloc::vec::Vec;
use glam::{DVec2, DVec3};

use crate::degeneracy::collinear3;
use crate::error::{GeometryError, Result};
use crate::intrinsics::Intrinsics;
use crate::math::{self, is_positive};
use crate::p3p;
use crate::pnp::gauss_newton;
use crate::point::{Point2, Point3, check_pairs, finite2, finite3};
use crate::rng::SplitMix64;
use crate::transform::RigidTransform;

/// Points of a P3P sample in OpenCV's RANSAC: three to solve, one to choose among the poses.
pub const OPENCV_P3P_MODEL_POINTS: usize = 4;

/// Gauss-Newton iterations of the final refit.
const REFIT_ITERATIONS: usize = 20;

/// Settings of [`pnp_ransac_opencv`], named as OpenCV names them.
///
/// Start from [`OpencvPnpOptions::new`] (OpenCV's defaults) or [`OpencvPnpOptions::OFFICIAL`]
/// (the official benchmarks' call); `#[non_exhaustive]`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct OpencvPnpOptions {
    /// `reprojectionError`: inlier threshold in pixels, finite and positive.
    pub reprojection_error: f64,
    /// `iterationsCount`: hypotheses drawn at most, at least 1 (OpenCV treats 0 as 1).
    pub iterations_count: usize,
    /// `confidence`, strictly between 0 and 1 (OpenCV asserts it).
    pub confidence: f64,
    /// Seed of the sampler.
    pub seed: u64,
}

impl OpencvPnpOptions {
    /// The official 7-Scenes / RGB-D Scenes v2 call: 8 px, 50 000 iterations at most, OpenCV's
    /// default confidence 0.99 (not passed, so adaptive), seed 0.
    pub const OFFICIAL: Self = Self {
        reprojection_error: 8.0,
        iterations_count: 50_000,
        confidence: 0.99,
        seed: 0,
    };

    /// OpenCV's defaults: 8 px, 100 iterations, confidence 0.99; seed 0.
    pub fn new() -> Self {
        Self {
            reprojection_error: 8.0,
            iterations_count: 100,
            confidence: 0.99,
            seed: 0,
        }
    }

    /// The same options with another seed.
    pub fn with_seed(self, seed: u64) -> Self {
        Self { seed, ..self }
    }

    /// The same options with another iteration cap.
    pub fn with_iterations_count(self, iterations_count: usize) -> Self {
        Self {
            iterations_count,
            ..self
        }
    }

    /// The same options with another confidence.
    pub fn with_confidence(self, confidence: f64) -> Self {
        Self { confidence, ..self }
    }

    /// The same options with another pixel threshold.
    pub fn with_reprojection_error(self, reprojection_error: f64) -> Self {
        Self {
            reprojection_error,
            ..self
        }
    }

    /// Checks the ranges documented on the fields.
    ///
    /// # Errors
    /// [`GeometryError::InvalidParameter`] naming the first field out of range.
    pub fn validate(&self) -> Result<()> {
        if !(self.reprojection_error.is_finite() && is_positive(self.reprojection_error)) {
            return Err(GeometryError::InvalidParameter {
                name: "reprojection_error",
                value: self.reprojection_error,
            });
        }
        if self.iterations_count == 0 {
            return Err(GeometryError::InvalidParameter {
                name: "iterations_count",
                value: 0.0,
            });
        }
        if !(is_positive(self.confidence) && self.confidence < 1.0) {
            return Err(GeometryError::InvalidParameter {
                name: "confidence",
                value: self.confidence,
            });
        }
        Ok(())
    }
}

impl Default for OpencvPnpOptions {
    fn default() -> Self {
        Self::new()
    }
}

/// The result of [`pnp_ransac_opencv`].
#[derive(Debug, Clone, PartialEq)]
pub struct OpencvPnpEstimate {
    /// The returned pose (world → camera, `x_cam = R·X + t`): the refit on `inliers`.
    pub pose: RigidTransform,
    /// The best minimal-sample pose (OpenCV's internal `_local_model`), which `inliers` are
    /// measured against.
    pub sample_pose: RigidTransform,
    /// Indices of the correspondences within the threshold under `sample_pose`, ascending.
    pub inliers: Vec<usize>,
    /// Hypotheses drawn (0 when exactly 4 correspondences bypass RANSAC).
    pub iterations: usize,
}

/// OpenCV's `RANSACUpdateNumIters(p, ep, modelPoints, maxIters)`: the number of samples
/// needed to draw an outlier-free one with probability `p` when a fraction `ep` are outliers.
///
/// With `p` and `ep` clipped to `[0, 1]`: `num = ln(max(1 − p, DBL_MIN))`,
/// `denom = ln(1 − (1 − ep)^modelPoints)`; 0 if `1 − (1 − ep)^m` is below `DBL_MIN` (no
/// outliers), `max_iters` if `denom ≥ 0` or `−num ≥ max_iters·(−denom)`, else
/// `cvRound(num / denom)` (to nearest, ties to even). It never exceeds `max_iters`.
///
/// # Errors
/// [`GeometryError::InvalidParameter`] for `model_points == 0` (OpenCV raises) or a NaN
/// probability.
pub fn opencv_ransac_update_num_iters(
    p: f64,
    ep: f64,
    model_points: usize,
    max_iters: usize,
) -> Result<usize> {
    if model_points == 0 {
        return Err(GeometryError::InvalidParameter {
            name: "model_points",
            value: 0.0,
        });
    }
    for (name, value) in [("p", p), ("ep", ep)] {
        if value.is_nan() {
            return Err(GeometryError::InvalidParameter { name, value });
        }
    }
    let (p, ep) = (p.clamp(0.0, 1.0), ep.clamp(0.0, 1.0));
    let num = (1.0 - p).max(f64::MIN_POSITIVE);
    let denom = 1.0 - libm::pow(1.0 - ep, model_points as f64);
    if denom < f64::MIN_POSITIVE {
        return Ok(0);
    }
    let (num, denom) = (math::ln(num), math::ln(denom));
    if denom >= 0.0 || -num >= max_iters as f64 * -denom {
        return Ok(max_iters);
    }
    // 0 < num/denom < max_iters here, so the rounded value fits.
    Ok(libm::rint(num / denom) as usize)
}

/// OpenCV's `projectPoints` without distortion: `(fx·x/z + cx, fy·y/z + cy)` with `1/z`
/// replaced by 1 when `z = 0`, and no test that the point is in front of the camera.
fn project_opencv(k: &Intrinsics, pose: &RigidTransform, x: DVec3) -> DVec2 {
    let p = pose.apply(x);
    let iz = if p.z == 0.0 { 1.0 } else { 1.0 / p.z };
    DVec2::new(k.fx * p.x * iz + k.cx, k.fy * p.y * iz + k.cy)
}

/// OpenCV's inlier test: squared reprojection error `≤ threshold²`.
fn is_inlier(error_sq: f64, threshold: f64) -> bool {
    error_sq <= threshold * threshold
}

struct Data {
    pixels: Vec<DVec2>,
    bearings: Vec<DVec3>,
    world: Vec<DVec3>,
    k: Intrinsics,
}

impl Data {
    fn error_sq(&self, pose: &RigidTransform, i: usize) -> f64 {
        (project_opencv(&self.k, pose, self.world[i]) - self.pixels[i]).length_squared()
    }

    fn inliers(&self, pose: &RigidTransform, threshold: f64) -> Vec<usize> {
        (0..self.pixels.len())
            .filter(|&i| is_inlier(self.error_sq(pose, i), threshold))
            .collect()
    }

    /// P3P on the first three of `sample`, the pose with the least squared reprojection error
    /// over all of `sample` (the first of equals, as OpenCV's stable sort keeps it).
    fn p3p_best_of(
        &self,
        sample: &[usize],
        scratch: &mut Vec<RigidTransform>,
    ) -> Option<RigidTransform> {
        let &[a, b, c, ..] = sample else { return None };
        let x = [self.world[a], self.world[b], self.world[c]];
        if collinear3(x[0], x[1], x[2]) {
            return None;
        }
        scratch.clear();
        p3p::solve(
            &[self.bearings[a], self.bearings[b], self.bearings[c]],
            &x,
            scratch,
        );
        let mut best: Option<(RigidTransform, f64)> = None;
        for pose in scratch.drain(..) {
            let e: f64 = sample.iter().map(|&i| self.error_sq(&pose, i)).sum();
            if best.is_none_or(|(_, b)| e < b) {
                best = Some((pose, e));
            }
        }
        best.map(|(pose, _)| pose)
    }
}

/// The camera pose (world → camera) from `pixels[i] ↔ world[i]` as OpenCV's
/// `solvePnPRansac(world, pixels, K, no distortion, iterationsCount, reprojectionError,
/// confidence, flags=SOLVEPNP_P3P)` computes it (see the module documentation for every step
/// and its source).
///
/// It reproduces the official benchmarks' RANSAC; [`crate::pnp_ransac`] is our own estimator:
/// 3-point samples, MSAC ranking, cheirality (points behind the camera never count), a
/// Gauss-Newton polish of every new best (LO-RANSAC), the adaptive count
/// `⌈ln(1 − confidence)/ln(1 − w³)⌉`, and a canonical order of the correspondences.
///
/// Where the inner solvers differ from OpenCV's: P3P is our Lambda Twist (OpenCV 5.1 uses Ding
/// et al.'s solver, 3.4 Gao et al.'s; each returns the same real poses up to rounding), and
/// the final refit is Gauss-Newton on the squared reprojection error of the inliers, started
/// from the best sample's pose, where OpenCV uses EPnP (closed form, no iterative polish); the
/// two agree on consistent inliers and differ at the noise level otherwise. OpenCV converts
/// the inputs to `f32` and measures errors in `f32`; everything here is `f64`.
///
/// # Errors
/// Length mismatch, fewer than 4 correspondences (OpenCV asserts), NaN, invalid intrinsics or
/// options; [`GeometryError::NoSolution`] when exactly 4 correspondences admit no P3P pose;
/// [`GeometryError::NoConsensus`] when no model reached 4 inliers (OpenCV returns `false`).
pub fn pnp_ransac_opencv<Px: Point2, W: Point3>(
    pixels: &[Px],
    world: &[W],
    intrinsics: &Intrinsics,
    options: &OpencvPnpOptions,
) -> Result<OpencvPnpEstimate> {
    options.validate()?;
    intrinsics.validate()?;
    check_pairs(
        "pixels",
        pixels.len(),
        "world",
        world.len(),
        OPENCV_P3P_MODEL_POINTS,
    )?;
    let px = finite2(pixels, "pixels")?;
    let w = finite3(world, "world")?;
    let data = Data {
        bearings: px.iter().map(|p| intrinsics.bearing(*p)).collect(),
        pixels: px,
        world: w,
        k: *intrinsics,
    };
    let n = data.pixels.len();
    let mut scratch = Vec::new();
    if n == OPENCV_P3P_MODEL_POINTS {
        let pose = data
            .p3p_best_of(&[0, 1, 2, 3], &mut scratch)
            .ok_or(GeometryError::NoSolution { solver: "p3p" })?;
        return Ok(OpencvPnpEstimate {
            pose,
            sample_pose: pose,
            inliers: (0..n).collect(),
            iterations: 0,
        });
    }
    let threshold = options.reprojection_error;
    let mut rng = SplitMix64::new(options.seed);
    let mut sample = [0usize; OPENCV_P3P_MODEL_POINTS];
    let mut best: Option<(RigidTransform, Vec<usize>)> = None;
    let mut niters = options.iterations_count;
    let mut iterations = 0;
    while iterations < niters {
        iterations += 1;
        rng.distinct(n, &mut sample);
        let Some(pose) = data.p3p_best_of(&sample, &mut scratch) else {
            continue;
        };
        let inliers = data.inliers(&pose, threshold);
        let best_count = best.as_ref().map_or(0, |(_, b)| b.len());
        if inliers.len() > best_count.max(OPENCV_P3P_MODEL_POINTS - 1) {
            let outliers = (n - inliers.len()) as f64 / n as f64;
            niters = opencv_ransac_update_num_iters(
                options.confidence,
                outliers,
                OPENCV_P3P_MODEL_POINTS,
                niters,
            )?;
            best = Some((pose, inliers));
        }
    }
    let Some((sample_pose, inliers)) = best else {
        return Err(GeometryError::NoConsensus { iterations });
    };
    let pose = gauss_newton(
        &data.pixels,
        &data.world,
        &inliers,
        intrinsics,
        &sample_pose,
        REFIT_ITERATIONS,
    );
    Ok(OpencvPnpEstimate {
        pose,
        sample_pose,
        inliers,
        iterations,
    })
}

/// The official pcd2img benchmark's pixel from a predicted normalised image coordinate
/// (`evaluate_2d3d_rgbdscenes.py`, `evaluate_unified_pcd2img`):
/// `x = clamp(u·W, 0, W − 1)`, `y = clamp(v·H, 0, H − 1)` for `(u, v)` in `[0, 1]²`, `(x, y)` =
/// (column, row). These clamped, unrounded pixels go to `solvePnPRansac`; the depth look-up
/// of the 3-D point uses [`pcd2img_pixel_index`].
///
/// # Errors
/// [`GeometryError::InvalidParameter`] for a zero width or height; [`GeometryError::NonFinite`]
/// for a NaN or infinite coordinate (index 0).
pub fn pcd2img_pixel<P: Point2>(normalized: P, width: usize, height: usize) -> Result<DVec2> {
    for (name, value) in [("width", width), ("height", height)] {
        if value == 0 {
            return Err(GeometryError::InvalidParameter { name, value: 0.0 });
        }
    }
    let uv = normalized.to_dvec2();
    if !uv.is_finite() {
        return Err(GeometryError::NonFinite {
            input: "normalized",
            index: 0,
        });
    }
    let (w, h) = (width as f64, height as f64);
    Ok(DVec2::new(
        (uv.x * w).clamp(0.0, w - 1.0),
        (uv.y * h).clamp(0.0, h - 1.0),
    ))
}

/// The `[column, row]` the official pcd2img benchmark reads the back-projected depth at for a
/// [`pcd2img_pixel`]: both truncated toward zero (`.long()` on the non-negative clamped
/// values), so always inside the image.
///
/// # Errors
/// As [`pcd2img_pixel`].
pub fn pcd2img_pixel_index<P: Point2>(
    normalized: P,
    width: usize,
    height: usize,
) -> Result<[usize; 2]> {
    let p = pcd2img_pixel(normalized, width, height)?;
    // Clamped to [0, W − 1] × [0, H − 1] above, so the truncations are in range.
    Ok([math::floor(p.x) as usize, math::floor(p.y) as usize])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn update_num_iters_matches_hand_computed_values() {
        let u = |p, ep, m, max| opencv_ransac_update_num_iters(p, ep, m, max).expect("valid");
        // 25 % outliers, 4 points, 0.99: ln(0.01)/ln(1 − 0.75⁴) = 12.106 → 12 (rounded, where
        // a ceiling would give 13).
        assert_eq!(u(0.99, 0.25, 4, 50_000), 12);
        // 30 %: 16.77 → 17; 50 %: 71.36 → 71; 70 %: 566.23 → 566.
        assert_eq!(u(0.99, 0.3, 4, 50_000), 17);
        assert_eq!(u(0.99, 0.5, 4, 50_000), 71);
        assert_eq!(u(0.99, 0.7, 4, 50_000), 566);
        // Capped by max_iters; no outliers → 0; all outliers → max_iters.
        assert_eq!(u(0.99, 0.7, 4, 500), 500);
        assert_eq!(u(0.99, 0.0, 4, 50_000), 0);
        assert_eq!(u(0.99, 1.0, 4, 50_000), 50_000);
        // p = 1 is clipped to 1 − DBL_MIN: ln(DBL_MIN) = −708.4 over ln(1 − 0.5⁴) = −0.0645
        // → 10 976.
        assert_eq!(u(1.0, 0.5, 4, 50_000), 10_976);
        // Out-of-range probabilities are clipped.
        assert_eq!(u(0.99, -0.5, 4, 50_000), 0);
        assert!(opencv_ransac_update_num_iters(0.99, 0.5, 0, 10).is_err());
        assert!(opencv_ransac_update_num_iters(f64::NAN, 0.5, 4, 10).is_err());
    }

    #[test]
    fn inlier_test_is_inclusive_and_projection_ignores_the_sign_of_z() {
        assert!(is_inlier(64.0, 8.0));
        assert!(!is_inlier(64.000_001, 8.0));
        let k = Intrinsics::new(100.0, 200.0, 50.0, 60.0).expect("valid");
        // Behind the camera: divided by z = −2 all the same.
        let p = project_opencv(&k, &RigidTransform::IDENTITY, DVec3::new(1.0, 2.0, -2.0));
        assert_eq!(p, DVec2::new(0.0, -140.0));
        // z = 0: 1/z is replaced by 1.
        let p = project_opencv(&k, &RigidTransform::IDENTITY, DVec3::new(1.0, 2.0, 0.0));
        assert_eq!(p, DVec2::new(150.0, 460.0));
    }

    #[test]
    fn options_are_validated() {
        assert!(OpencvPnpOptions::OFFICIAL.validate().is_ok());
        assert_eq!(OpencvPnpOptions::default(), OpencvPnpOptions::new());
        let o = OpencvPnpOptions::new();
        let bad = [
            (o.with_reprojection_error(0.0), "reprojection_error"),
            (o.with_reprojection_error(f64::NAN), "reprojection_error"),
            (o.with_iterations_count(0), "iterations_count"),
            (o.with_confidence(1.0), "confidence"),
            (o.with_confidence(0.0), "confidence"),
            (o.with_confidence(f64::NAN), "confidence"),
        ];
        for (opts, field) in bad {
            assert!(
                matches!(opts.validate(), Err(GeometryError::InvalidParameter { name, .. }) if name == field),
                "{field}"
            );
        }
    }

    #[test]
    fn pcd2img_clamps_to_the_last_pixel() {
        let px = |u: f64, v: f64| pcd2img_pixel([u, v], 512, 384).expect("valid");
        assert_eq!(px(0.5, 0.25), DVec2::new(256.0, 96.0));
        assert_eq!(px(-0.1, 1.0), DVec2::new(0.0, 383.0));
        // 0.999·384 = 383.6 is past the last row: clamped.
        assert_eq!(px(1.2, 0.999), DVec2::new(511.0, 383.0));
        assert_eq!(px(0.25, 0.75), DVec2::new(128.0, 288.0));
        let idx = pcd2img_pixel_index([0.999, 0.999], 512, 384).expect("valid");
        assert_eq!(idx, [511, 383]);
        assert_eq!(
            pcd2img_pixel_index([0.1, 0.5], 512, 384).expect("valid"),
            [51, 192]
        );
        assert!(matches!(
            pcd2img_pixel([0.5, 0.5], 0, 384),
            Err(GeometryError::InvalidParameter { name: "width", .. })
        ));
        assert_eq!(
            pcd2img_pixel([f64::NAN, 0.5], 512, 384),
            Err(GeometryError::NonFinite {
                input: "normalized",
                index: 0
            })
        );
    }
}
