//! Open3D's `registration_ransac_based_on_correspondence`, as the official 3DMatch and
//! ModelNet benchmarks call it, re-implemented from its definition (Open3D 0.19/0.20,
//! `pipelines/registration/Registration.cpp`), so that benchmark numbers can be reproduced
//! without Open3D.
//!
//! The official wrapper (`registration_with_ransac_from_correspondences` in
//! `vision3d/utils/open3d.py`) builds a source cloud from the first points, a target cloud
//! from the second, pairs them `(i, i)`, and calls
//! `registration_ransac_based_on_correspondence(src, tgt, corres, 0.05,
//! TransformationEstimationPointToPoint(False), ransac_n=3, criteria=
//! RANSACConvergenceCriteria(50000, 50000))` with **no correspondence checkers**. Open3D then:
//!
//! 1. draws `ransac_n` correspondences uniformly *with replacement* (a sample may repeat one);
//! 2. fits them by Umeyama without scale (point-to-point Kabsch), with no degeneracy test;
//! 3. scores the hypothesis on the **clouds, not the correspondences**: every transformed
//!    source point looks up its nearest target point, and counts if the squared distance is
//!    strictly below `threshold²`. Fitness = matched source points / source points,
//!    inlier RMSE = √(mean squared distance of the matched ones);
//! 4. keeps the hypothesis if its fitness is greater, or equal with a strictly smaller RMSE
//!    (`IsBetterRANSACThan`), starting from the identity with fitness 0;
//! 5. on each new best, updates the iteration bound from the *correspondence* inlier ratio
//!    `w` (pairs with `‖T·sᵢ − tᵢ‖² < threshold²`):
//!    `k = ⌈ln(1 − confidence) / ln(1 − wⁿ)⌉`, kept only if it is not negative and below the
//!    current bound. `RANSACConvergenceCriteria(50000, 50000)` is `(max_iteration,
//!    confidence)` since Open3D 0.12 (the vision3d code was written for the older
//!    `(max_iteration, max_validation)`); the confidence is clipped to 1, `ln 0 = −∞`, so all
//!    50 000 hypotheses are tried;
//! 6. returns the best *sampled* transform: **no refit** on its inliers.
//!
//! Open3D runs the loop in parallel threads on a global generator seeded from
//! `std::random_device` (the official scripts never call `o3d.utility.random.seed`), so its
//! results are not reproducible run to run. This is the sequential equivalent, seeded with
//! [`SplitMix64`]; it cannot match Open3D's draws bit for bit.

use alloc::vec::Vec;
use glam::DVec3;

use crate::error::{GeometryError, Result};
use crate::kabsch::procrustes;
use crate::kdtree::KdTree;
use crate::math::{self, is_positive};
use crate::point::{Point3, check_pairs, finite3};
use crate::rng::SplitMix64;
use crate::transform::RigidTransform;

/// Settings of [`rigid_ransac_open3d`], named as Open3D names them.
///
/// Start from [`Open3dRansacOptions::new`] (Open3D's defaults) or
/// [`Open3dRansacOptions::OFFICIAL`] (the official benchmarks' call); `#[non_exhaustive]`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Open3dRansacOptions {
    /// `max_correspondence_distance`: a transformed source point is matched if its nearest
    /// target point is strictly closer than this (metres). Finite and positive.
    pub distance_threshold: f64,
    /// Correspondences per sample, at least 3.
    pub ransac_n: usize,
    /// `RANSACConvergenceCriteria.max_iteration`: hypotheses drawn at most, at least 1.
    pub max_iteration: usize,
    /// `RANSACConvergenceCriteria.confidence`, clipped to `[0, 1]` as Open3D's constructor
    /// clips it (so the official `50000` means 1: no early stop). Not NaN.
    pub confidence: f64,
    /// Seed of the sampler.
    pub seed: u64,
}

impl Open3dRansacOptions {
    /// The official 3DMatch / ModelNet call: 5 cm, 3-point samples, 50 000 iterations,
    /// confidence 1 (the `50000` passed as confidence, clipped), seed 0.
    pub const OFFICIAL: Self = Self {
        distance_threshold: 0.05,
        ransac_n: 3,
        max_iteration: 50_000,
        confidence: 1.0,
        seed: 0,
    };

    /// `distance_threshold` with Open3D's defaults: `ransac_n = 3`,
    /// `RANSACConvergenceCriteria()` = 100 000 iterations at confidence 0.999; seed 0.
    pub fn new(distance_threshold: f64) -> Self {
        Self {
            distance_threshold,
            ransac_n: 3,
            max_iteration: 100_000,
            confidence: 0.999,
            seed: 0,
        }
    }

    /// The same options with another seed.
    pub fn with_seed(self, seed: u64) -> Self {
        Self { seed, ..self }
    }

    /// The same options with another iteration cap.
    pub fn with_max_iteration(self, max_iteration: usize) -> Self {
        Self {
            max_iteration,
            ..self
        }
    }

    /// The same options with another confidence (clipped to `[0, 1]` when used).
    pub fn with_confidence(self, confidence: f64) -> Self {
        Self { confidence, ..self }
    }

    /// The same options with another sample size.
    pub fn with_ransac_n(self, ransac_n: usize) -> Self {
        Self { ransac_n, ..self }
    }

    /// Checks the ranges documented on the fields.
    ///
    /// # Errors
    /// [`GeometryError::InvalidParameter`] naming the first field out of range. (Open3D
    /// returns the identity with fitness 0 instead for a threshold ≤ 0 or `ransac_n < 3`.)
    pub fn validate(&self) -> Result<()> {
        if !(self.distance_threshold.is_finite() && is_positive(self.distance_threshold)) {
            return Err(GeometryError::InvalidParameter {
                name: "distance_threshold",
                value: self.distance_threshold,
            });
        }
        if self.ransac_n < 3 {
            return Err(GeometryError::InvalidParameter {
                name: "ransac_n",
                value: self.ransac_n as f64,
            });
        }
        if self.max_iteration == 0 {
            return Err(GeometryError::InvalidParameter {
                name: "max_iteration",
                value: 0.0,
            });
        }
        if self.confidence.is_nan() {
            return Err(GeometryError::InvalidParameter {
                name: "confidence",
                value: self.confidence,
            });
        }
        Ok(())
    }
}

/// Open3D's `fitness` and `inlier_rmse` of a transform, and its RANSAC ranking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Open3dScore {
    /// Matched source points / all source points, in `[0, 1]`.
    pub fitness: f64,
    /// √(mean squared distance to the nearest target point) over the matched source points;
    /// 0 when none matched.
    pub inlier_rmse: f64,
}

impl Open3dScore {
    /// What Open3D's RANSAC starts from (the identity's placeholder score): any hypothesis
    /// that matches a point beats it.
    pub const NONE: Self = Self {
        fitness: 0.0,
        inlier_rmse: 0.0,
    };

    /// Open3D's `IsBetterRANSACThan`: greater fitness, or equal fitness and strictly smaller
    /// RMSE. An equal score is not better, so the first hypothesis found keeps a tie.
    pub fn is_better_than(&self, other: &Self) -> bool {
        self.fitness > other.fitness
            || (self.fitness == other.fitness && self.inlier_rmse < other.inlier_rmse)
    }
}

/// The result of [`rigid_ransac_open3d`]: Open3D's `RegistrationResult` plus the search's
/// bookkeeping.
#[derive(Debug, Clone, PartialEq)]
pub struct Open3dRansacEstimate {
    /// The best sampled transform, `target ≈ R·source + t`, not refitted; the identity when
    /// no hypothesis matched a single point (fitness 0), as in Open3D.
    pub transform: RigidTransform,
    /// Its fitness and inlier RMSE.
    pub score: Open3dScore,
    /// Open3D's `correspondence_set`: `[source index, nearest target index]` for every
    /// matched source point, ascending by source index.
    pub correspondence_set: Vec<[usize; 2]>,
    /// Indices of the correspondences `i` with `‖T·source[i] − target[i]‖ < threshold`
    /// (what the early stop counts), ascending.
    pub inliers: Vec<usize>,
    /// Hypotheses drawn: `max_iteration` when the confidence is 1.
    pub iterations: usize,
}

/// Open3D's fitness and inlier RMSE of `transform` (its `evaluate_registration`): each
/// transformed `source` point is matched to its nearest `target` point when their distance is
/// strictly below `distance_threshold`.
///
/// The clouds need not have the same size. This is the score [`rigid_ransac_open3d`] ranks
/// hypotheses by, with [`Open3dScore::is_better_than`].
///
/// # Errors
/// [`GeometryError::TooFewCorrespondences`] for an empty cloud, [`GeometryError::NonFinite`],
/// [`GeometryError::InvalidParameter`] for a threshold that is not finite and positive.
pub fn evaluate_registration_open3d<P: Point3>(
    source: &[P],
    target: &[P],
    transform: &RigidTransform,
    distance_threshold: f64,
) -> Result<Open3dScore> {
    if !(distance_threshold.is_finite() && is_positive(distance_threshold)) {
        return Err(GeometryError::InvalidParameter {
            name: "distance_threshold",
            value: distance_threshold,
        });
    }
    for (len, _) in [(source.len(), "source"), (target.len(), "target")] {
        if len == 0 {
            return Err(GeometryError::TooFewCorrespondences { needed: 1, got: 0 });
        }
    }
    let src = finite3(source, "source")?;
    let tgt = finite3(target, "target")?;
    let tree = KdTree::new(&tgt);
    let bound = distance_threshold * distance_threshold;
    Ok(nearest_score(&src, &tree, transform, bound, None))
}

/// Scores `transform` as Open3D does; pushes the matched pairs into `pairs` if given.
fn nearest_score(
    source: &[DVec3],
    tree: &KdTree,
    transform: &RigidTransform,
    bound_sq: f64,
    mut pairs: Option<&mut Vec<[usize; 2]>>,
) -> Open3dScore {
    let (mut matched, mut error2) = (0usize, 0.0);
    for (i, p) in source.iter().enumerate() {
        if let Some((j, d2)) = tree.nearest_within(transform.apply(*p), bound_sq) {
            matched += 1;
            error2 += d2;
            if let Some(out) = pairs.as_deref_mut() {
                out.push([i, j]);
            }
        }
    }
    if matched == 0 {
        return Open3dScore::NONE;
    }
    Open3dScore {
        fitness: matched as f64 / source.len() as f64,
        inlier_rmse: math::sqrt(error2 / matched as f64),
    }
}

/// Open3D's iteration-bound update after a new best hypothesis whose correspondence inlier
/// ratio is `inlier_ratio`: `k = ln(1 − confidence) / ln(1 − inlier_ratioⁿ)`; a negative `k`
/// (no inliers) is ignored, and the bound becomes `⌈k⌉` only if `k` is below it. NaN (every
/// correspondence an inlier at confidence 1) and +∞ (confidence 1) leave it unchanged;
/// `−0` (every correspondence an inlier, confidence < 1) stops at once.
pub(crate) fn open3d_iteration_bound(
    confidence: f64,
    inlier_ratio: f64,
    ransac_n: usize,
    bound: usize,
) -> usize {
    let k = math::ln(1.0 - confidence) / math::ln(1.0 - libm::pow(inlier_ratio, ransac_n as f64));
    let k = if k < 0.0 { bound as f64 } else { k };
    if k < bound as f64 {
        // `k < bound` (finite, ≥ −0), so the ceiling fits.
        math::ceil(k) as usize
    } else {
        bound
    }
}

/// Rigid registration of `source[i] ↔ target[i]` exactly as Open3D's
/// `registration_ransac_based_on_correspondence` with point-to-point estimation and no
/// checkers computes it (see the module documentation for every step and its source).
///
/// It reproduces the official benchmarks' RANSAC; [`crate::rigid_ransac`] is our own estimator
/// and differs in every step that matters: it samples 3 *distinct* correspondences and skips
/// collinear samples, ranks hypotheses by the MSAC cost of the *correspondences*
/// (`‖T·sᵢ − tᵢ‖ ≤ threshold`) rather than by nearest-neighbour fitness between the clouds,
/// refits every new best on its inliers (LO-RANSAC) and returns the refitted model, stops
/// adaptively on its own inlier ratio, and sorts the correspondences canonically so that the
/// result does not depend on their order. Here the order matters, as in Open3D.
///
/// The official call is [`Open3dRansacOptions::OFFICIAL`] with `source` = the predicted
/// target-cloud points and `target` = the source-cloud queries (it estimates `tgt2src`).
/// Scoring costs a k-d-tree query per source point per hypothesis: 50 000 hypotheses on 5 000
/// correspondences is 2.5·10⁸ queries.
///
/// # Example
/// ```
/// use unicorrn_geometry::{Open3dRansacOptions, rigid_ransac_open3d};
///
/// // A cloud and the same cloud moved by t = (1, 2, 3); the last match is wrong.
/// let source = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]];
/// let mut target = source.map(|[x, y, z]| [x + 1.0, y + 2.0, z + 3.0]);
/// target[4] = [9.0, 9.0, 9.0];
///
/// let options = Open3dRansacOptions::OFFICIAL.with_max_iteration(500);
/// let estimate = rigid_ransac_open3d(&source, &target, &options)?;
/// assert_eq!(estimate.iterations, 500); // confidence 1: no early stop
/// assert_eq!(estimate.inliers, [0, 1, 2, 3]);
/// assert_eq!(estimate.score.fitness, 0.8); // 4 of 5 source points have a target within 5 cm
/// assert!((estimate.transform.translation.z - 3.0).abs() < 1e-9);
/// # Ok::<(), unicorrn_geometry::GeometryError>(())
/// ```
///
/// # Errors
/// [`GeometryError::LengthMismatch`], [`GeometryError::TooFewCorrespondences`] (fewer than
/// `ransac_n`), [`GeometryError::NonFinite`], [`GeometryError::InvalidParameter`] for bad
/// options. Open3D itself returns the identity with fitness 0 for too few correspondences;
/// the official ModelNet script can call it so (its overlap gate compares the number of
/// correspondences with itself).
pub fn rigid_ransac_open3d<P: Point3>(
    source: &[P],
    target: &[P],
    options: &Open3dRansacOptions,
) -> Result<Open3dRansacEstimate> {
    options.validate()?;
    check_pairs(
        "source",
        source.len(),
        "target",
        target.len(),
        options.ransac_n,
    )?;
    let src = finite3(source, "source")?;
    let tgt = finite3(target, "target")?;
    let n = src.len();
    let confidence = options.confidence.clamp(0.0, 1.0);
    let bound_sq = options.distance_threshold * options.distance_threshold;
    let tree = KdTree::new(&tgt);
    let mut rng = SplitMix64::new(options.seed);
    let mut sample = alloc::vec![0usize; options.ransac_n];
    let (mut best, mut best_score) = (RigidTransform::IDENTITY, Open3dScore::NONE);
    let mut bound = options.max_iteration;
    let mut iterations = 0;
    while iterations < bound {
        iterations += 1;
        for s in sample.iter_mut() {
            *s = rng.below(n);
        }
        let pairs = sample.iter().map(|&i| (src[i], tgt[i], 1.0));
        // Eigen's Umeyama always returns a transform; ours fails only if the SVD does not
        // converge, and that hypothesis is skipped (it could not be scored anyway).
        let Some(fit) = procrustes(pairs, false) else {
            continue;
        };
        let transform = fit.rigid();
        let score = nearest_score(&src, &tree, &transform, bound_sq, None);
        if score.is_better_than(&best_score) {
            (best, best_score) = (transform, score);
            let ratio =
                correspondence_inliers(&src, &tgt, &transform, bound_sq).len() as f64 / n as f64;
            bound = open3d_iteration_bound(confidence, ratio, options.ransac_n, bound);
        }
    }
    let mut correspondence_set = Vec::new();
    if best_score != Open3dScore::NONE {
        nearest_score(&src, &tree, &best, bound_sq, Some(&mut correspondence_set));
    }
    Ok(Open3dRansacEstimate {
        inliers: correspondence_inliers(&src, &tgt, &best, bound_sq),
        transform: best,
        score: best_score,
        correspondence_set,
        iterations,
    })
}

/// Correspondences with `‖T·sᵢ − tᵢ‖² < bound²` (Open3D's `EvaluateInlierCorrespondenceRatio`
/// counts these).
fn correspondence_inliers(
    src: &[DVec3],
    tgt: &[DVec3],
    transform: &RigidTransform,
    bound_sq: f64,
) -> Vec<usize> {
    (0..src.len())
        .filter(|&i| (transform.apply(src[i]) - tgt[i]).length_squared() < bound_sq)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iteration_bound_follows_open3d() {
        // ln(0.01) / ln(1 − 0.5³) = −4.60517 / −0.133531 = 34.49 → 35.
        assert_eq!(open3d_iteration_bound(0.99, 0.5, 3, 50_000), 35);
        // ln(0.001) / ln(1 − 0.2³) = −6.90776 / −0.008032 = 860.0… → 861.
        assert_eq!(open3d_iteration_bound(0.999, 0.2, 3, 50_000), 861);
        // Only lowers the bound.
        assert_eq!(open3d_iteration_bound(0.99, 0.5, 3, 20), 20);
        // Confidence 1: +∞, or NaN with every correspondence an inlier: unchanged.
        assert_eq!(open3d_iteration_bound(1.0, 0.5, 3, 50_000), 50_000);
        assert_eq!(open3d_iteration_bound(1.0, 1.0, 3, 50_000), 50_000);
        // No correspondence inlier: −∞ is ignored.
        assert_eq!(open3d_iteration_bound(0.99, 0.0, 3, 50_000), 50_000);
        // Every correspondence an inlier below confidence 1: −0 → stop now.
        assert_eq!(open3d_iteration_bound(0.99, 1.0, 3, 50_000), 0);
        // Confidence 0: ln 1 = 0 → 0.
        assert_eq!(open3d_iteration_bound(0.0, 0.3, 3, 50_000), 0);
    }

    #[test]
    fn official_options_and_validation() {
        let o = Open3dRansacOptions::OFFICIAL;
        assert_eq!(
            (
                o.distance_threshold,
                o.ransac_n,
                o.max_iteration,
                o.confidence
            ),
            (0.05, 3, 50_000, 1.0)
        );
        assert!(o.validate().is_ok());
        // The official scripts literally pass 50000 as the confidence: accepted, clipped.
        assert!(o.with_confidence(50_000.0).validate().is_ok());
        let bad = [
            (Open3dRansacOptions::new(0.0), "distance_threshold"),
            (Open3dRansacOptions::new(-1.0), "distance_threshold"),
            (Open3dRansacOptions::new(f64::NAN), "distance_threshold"),
            (o.with_ransac_n(2), "ransac_n"),
            (o.with_max_iteration(0), "max_iteration"),
            (o.with_confidence(f64::NAN), "confidence"),
        ];
        for (opts, field) in bad {
            assert!(
                matches!(opts.validate(), Err(GeometryError::InvalidParameter { name, .. }) if name == field),
                "{field}"
            );
        }
    }
}
