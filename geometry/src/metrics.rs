//! The benchmark metrics exactly as the official UniCorrn evaluation scripts define them
//! (`benchmarks/evaluate_3d3d.py`, `evaluate_3d3d_modelnet.py`,
//! `evaluate_2d3d_{7Scenes,rgbdscenes}.py`, `{megadepth,scannet}_benchmark.py`,
//! `benchmarks/utils.py`), with one documented fix.
//!
//! ModelNet ([`modelnet_chamfer_distance`], [`ModelNetErrors`], [`summarize_modelnet`]) uses
//! the same RRE/RTE formulas as 3DMatch, against `tgt2src`, but averages them over every
//! registered pair, with no registration recall and no success filter.
//!
//! # The RRE/RTE difference
//! The official 3DMatch script reports `mean(relative_re[bool(success_registration)])`, where
//! `relative_re` is a Python *list* and `success_registration` the flag of the *last* pair:
//! the "mean" is the error of pair 0 or pair 1. [`summarize_3d3d`] reports what the script
//! intends, the mean over pairs whose registration succeeded (RMSE below the threshold);
//! [`official_3dmatch_rre_rte`] reproduces the buggy value for comparison with published
//! numbers.

use alloc::collections::BTreeMap;
use alloc::vec::Vec;
use glam::{DMat3, DVec3};

use crate::error::{GeometryError, Result};
use crate::math::{acos, degrees, is_positive};
use crate::point::{Point3, check_pairs, finite3};
use crate::ransac::RansacOptions;
use crate::transform::RigidTransform;

/// Isotropic relative rotation error in degrees: `arccos(clip((tr(R_estᵀ·R_gt) − 1)/2, −1, 1))`.
pub fn rotation_error_deg(r_gt: &DMat3, r_est: &DMat3) -> f64 {
    let m = r_est.transpose() * *r_gt;
    let cos = (0.5 * (m.x_axis.x + m.y_axis.y + m.z_axis.z - 1.0)).clamp(-1.0, 1.0);
    degrees(acos(cos))
}

/// Relative translation error `‖t_gt − t_est‖₂`.
pub fn translation_error(t_gt: DVec3, t_est: DVec3) -> f64 {
    (t_gt - t_est).length()
}

/// Angle between two vectors in degrees (official `angle_error_vec`); NaN if either is zero.
pub fn angle_between_deg(a: DVec3, b: DVec3) -> f64 {
    let norms = a.length() * b.length();
    degrees(acos((a.dot(b) / norms).clamp(-1.0, 1.0)))
}

/// Errors of an estimated relative pose against the ground truth (2-D↔2-D protocol).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// Rotation angle error in degrees.
    pub rotation_deg: f64,
    /// Angle between the translation directions in degrees, folded as `min(e, 180 − e)`
    /// (the sign of an essential matrix's translation is ambiguous).
    pub translation_deg: f64,
}

impl PoseError {
    /// `max(e_t, e_R)`, the per-pair value the pose AUC is computed from.
    pub fn max(&self) -> f64 {
        self.translation_deg.max(self.rotation_deg)
    }
}

/// Official `compute_pose_error`: rotation angle error and folded translation-direction error.
pub fn relative_pose_error(gt: &RigidTransform, est: &RigidTransform) -> PoseError {
    let e_t = angle_between_deg(est.translation, gt.translation);
    PoseError {
        rotation_deg: rotation_error_deg(&gt.rotation, &est.rotation),
        translation_deg: e_t.min(180.0 - e_t),
    }
}

/// Area under the recall-vs-error curve up to each threshold, divided by the threshold
/// (official `pose_auc`: trapezoid rule on the sorted errors, the curve starting at (0, 0)
/// and closed at the threshold). NaN errors count as failures (larger than any threshold).
///
/// # Errors
/// [`GeometryError::TooFewCorrespondences`] for no errors; [`GeometryError::InvalidParameter`]
/// for a threshold that is not finite and positive.
pub fn pose_auc(errors: &[f64], thresholds: &[f64]) -> Result<Vec<f64>> {
    if errors.is_empty() {
        return Err(GeometryError::TooFewCorrespondences { needed: 1, got: 0 });
    }
    if let Some(&value) = thresholds
        .iter()
        .find(|t| !(t.is_finite() && is_positive(**t)))
    {
        return Err(GeometryError::InvalidParameter {
            name: "thresholds",
            value,
        });
    }
    let mut sorted: Vec<f64> = errors
        .iter()
        .map(|e| if e.is_nan() { f64::INFINITY } else { *e })
        .collect();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len() as f64;
    // Curve points (e_k, r_k) with (0, 0) prepended.
    let e: Vec<f64> = core::iter::once(0.0)
        .chain(sorted.iter().copied())
        .collect();
    let r: Vec<f64> = (0..=sorted.len()).map(|k| k as f64 / n).collect();
    Ok(thresholds
        .iter()
        .map(|&t| {
            // searchsorted(left): the first index whose error is ≥ t.
            let last = e.partition_point(|&x| x < t);
            let mut area = 0.0;
            for k in 1..last {
                area += 0.5 * (r[k] + r[k - 1]) * (e[k] - e[k - 1]);
            }
            // Close the curve at the threshold with the last recall reached below it.
            area += r[last - 1] * (t - e[last - 1]);
            area / t
        })
        .collect())
}

/// Fraction of errors strictly below `threshold` (the official `acc_5`, … used by mAP).
pub fn pose_accuracy(errors: &[f64], threshold: f64) -> f64 {
    fraction(errors.iter().map(|&e| e < threshold))
}

/// Inlier ratio of predicted correspondences: `mean(‖T·predicted[i] − ground_truth[i]‖ <
/// radius)` (official `registration_inlier_ratio`; the 3D-3D benchmark passes the identity
/// because both sides are target-cloud points).
///
/// # Errors
/// Length mismatch, no correspondences, or NaN coordinates.
pub fn inlier_ratio<P: Point3>(
    predicted: &[P],
    ground_truth: &[P],
    transform: &RigidTransform,
    radius: f64,
) -> Result<f64> {
    check_pairs(
        "predicted",
        predicted.len(),
        "ground_truth",
        ground_truth.len(),
        1,
    )?;
    let p = finite3(predicted, "predicted")?;
    let g = finite3(ground_truth, "ground_truth")?;
    Ok(fraction(p.iter().zip(&g).map(|(p, g)| {
        (transform.apply(*p) - *g).length() < radius
    })))
}

/// Feature-matching recall: the fraction of pairs whose inlier ratio is `≥ min_inlier_ratio`.
pub fn feature_matching_recall(inlier_ratios: &[f64], min_inlier_ratio: f64) -> f64 {
    fraction(inlier_ratios.iter().map(|&r| r >= min_inlier_ratio))
}

/// Registration RMSE of a cloud: `sqrt(mean ‖T_gt·p − T_est·p‖²)` (official
/// `registration_rmse`, over the target cloud for 3D-3D and the point cloud for 2D-3D).
///
/// # Errors
/// No points, or NaN coordinates.
pub fn registration_rmse<P: Point3>(
    points: &[P],
    gt: &RigidTransform,
    est: &RigidTransform,
) -> Result<f64> {
    if points.is_empty() {
        return Err(GeometryError::TooFewCorrespondences { needed: 1, got: 0 });
    }
    let pts = finite3(points, "points")?;
    let sum: f64 = pts
        .iter()
        .map(|p| (gt.apply(*p) - est.apply(*p)).length_squared())
        .sum();
    Ok(crate::math::sqrt(sum / pts.len() as f64))
}

/// Registration recall: the fraction of RMSEs strictly below `max_rmse`.
pub fn registration_recall(rmses: &[f64], max_rmse: f64) -> f64 {
    fraction(rmses.iter().map(|&r| r < max_rmse))
}

fn fraction(flags: impl Iterator<Item = bool>) -> f64 {
    let (mut hits, mut n) = (0usize, 0usize);
    for f in flags {
        hits += usize::from(f);
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        hits as f64 / n as f64
    }
}

/// Thresholds of a registration benchmark: [`THREEDMATCH`] or [`TWO_D_THREE_D`], whose
/// public fields can be changed. `#[non_exhaustive]`: not constructible as a literal outside
/// this crate.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct RegistrationProtocol {
    /// Radius for a predicted correspondence to count as an inlier (metres).
    pub inlier_radius: f64,
    /// Inlier ratio a pair needs to count towards the feature-matching recall.
    pub min_inlier_ratio: f64,
    /// The robust estimator's settings (metres for 3D-3D, pixels for 2D-3D).
    pub ransac: RansacOptions,
    /// RMSE below which a registration counts as successful (metres).
    pub max_rmse: f64,
}

/// 3DMatch / 3DLoMatch (`evaluate_3d3d.py`): IR at 10 cm, FMR at IR ≥ 5 %, Open3D RANSAC at
/// 5 cm running all 50 000 iterations, RR at RMSE < 0.2 m. `ransac` holds those settings for
/// our [`crate::rigid_ransac`]; Open3D's estimator itself is [`crate::rigid_ransac_open3d`]
/// with [`crate::Open3dRansacOptions::OFFICIAL`] (also the ModelNet benchmark's).
pub const THREEDMATCH: RegistrationProtocol = RegistrationProtocol {
    inlier_radius: 0.10,
    min_inlier_ratio: 0.05,
    ransac: RansacOptions {
        threshold: 0.05,
        confidence: 1.0,
        max_iterations: 50_000,
        seed: 0,
    },
    max_rmse: 0.2,
};

/// 7-Scenes and RGB-D Scenes v2 (`evaluate_2d3d_*.py`): IR at 5 cm, FMR at IR ≥ 10 %, P3P
/// RANSAC at 8 px with at most 50 000 iterations, RR at RMSE < 0.1 m. `ransac` runs our
/// [`crate::pnp_ransac`] for all 50 000 (confidence 1); the official OpenCV call keeps its
/// default confidence 0.99 and stops adaptively, as [`crate::pnp_ransac_opencv`] with
/// [`crate::OpencvPnpOptions::OFFICIAL`] does.
pub const TWO_D_THREE_D: RegistrationProtocol = RegistrationProtocol {
    inlier_radius: 0.05,
    min_inlier_ratio: 0.10,
    ransac: RansacOptions {
        threshold: 8.0,
        confidence: 1.0,
        max_iterations: 50_000,
        seed: 0,
    },
    max_rmse: 0.1,
};

/// MegaDepth-1500 / ScanNet-1500 relative pose: essential-matrix RANSAC at 0.5 px (converted
/// to normalised units by the mean focal length), confidence 0.99999, OpenCV's default of
/// 1000 iterations; AUC at 5°, 10°, 20°; each pair is estimated 5 times on shuffled matches.
pub const TWO_VIEW_RANSAC: RansacOptions = RansacOptions {
    threshold: 0.5,
    confidence: 0.99999,
    max_iterations: 1000,
    seed: 0,
};

/// The pose-AUC thresholds of the 2-D↔2-D protocol, in degrees.
pub const POSE_AUC_THRESHOLDS_DEG: [f64; 3] = [5.0, 10.0, 20.0];

/// One 3-D↔3-D pair's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairOutcome3d {
    /// Inlier ratio, `None` when the pair had no correspondences (the official script skips
    /// it for IR and FMR).
    pub inlier_ratio: Option<f64>,
    /// Registration errors, `None` when the pair had fewer than 4 correspondences (skipped
    /// for RR, RRE and RTE).
    pub registration: Option<RegistrationErrors>,
}

/// Errors of one estimated registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationErrors {
    /// Relative rotation error, degrees.
    pub rre_deg: f64,
    /// Relative translation error, metres.
    pub rte: f64,
    /// Registration RMSE over the cloud, metres.
    pub rmse: f64,
}

impl RegistrationErrors {
    /// Errors of `est` against `gt`, the RMSE taken over `cloud`.
    ///
    /// # Errors
    /// As [`registration_rmse`].
    pub fn new<P: Point3>(cloud: &[P], gt: &RigidTransform, est: &RigidTransform) -> Result<Self> {
        Ok(Self {
            rre_deg: rotation_error_deg(&gt.rotation, &est.rotation),
            rte: translation_error(gt.translation, est.translation),
            rmse: registration_rmse(cloud, gt, est)?,
        })
    }
}

/// Benchmark-level 3-D↔3-D numbers (fractions in `[0, 1]`, not percent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary3d {
    /// Mean inlier ratio.
    pub inlier_ratio: f64,
    /// Feature-matching recall.
    pub feature_matching_recall: f64,
    /// Registration recall.
    pub registration_recall: f64,
    /// Mean RRE (degrees) over successful registrations; NaN if none succeeded.
    pub rre_deg: f64,
    /// Mean RTE (metres) over successful registrations; NaN if none succeeded.
    pub rte: f64,
}

/// Aggregates per-pair outcomes as `evaluate_3d3d.py`, except that RRE/RTE are averaged over
/// the successful pairs (see the module docs). Quantities with no contributing pair are NaN.
pub fn summarize_3d3d(pairs: &[PairOutcome3d], protocol: &RegistrationProtocol) -> Summary3d {
    let irs: Vec<f64> = pairs.iter().filter_map(|p| p.inlier_ratio).collect();
    let regs: Vec<RegistrationErrors> = pairs.iter().filter_map(|p| p.registration).collect();
    let ok: Vec<&RegistrationErrors> = regs.iter().filter(|r| r.rmse < protocol.max_rmse).collect();
    let mean = |v: &mut dyn Iterator<Item = f64>| {
        let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
        if n == 0 { f64::NAN } else { s / n as f64 }
    };
    Summary3d {
        inlier_ratio: mean(&mut irs.iter().copied()),
        feature_matching_recall: feature_matching_recall(&irs, protocol.min_inlier_ratio),
        registration_recall: fraction(regs.iter().map(|r| r.rmse < protocol.max_rmse)),
        rre_deg: mean(&mut ok.iter().map(|r| r.rre_deg)),
        rte: mean(&mut ok.iter().map(|r| r.rte)),
    }
}

/// The RRE/RTE the official 3DMatch script actually prints: the errors of registered pair
/// 0 if the last registered pair failed, of pair 1 if it succeeded. `None` when that pair
/// does not exist (the script would raise).
pub fn official_3dmatch_rre_rte(
    pairs: &[PairOutcome3d],
    protocol: &RegistrationProtocol,
) -> Option<(f64, f64)> {
    let regs: Vec<&RegistrationErrors> = pairs
        .iter()
        .filter_map(|p| p.registration.as_ref())
        .collect();
    let last_ok = regs.last()?.rmse < protocol.max_rmse;
    regs.get(usize::from(last_ok)).map(|r| (r.rre_deg, r.rte))
}

/// One 2-D↔3-D pair's outcome, tagged with its scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairOutcome2d3d<K> {
    /// Scene the pair belongs to (metrics are averaged per scene first).
    pub scene: K,
    /// Inlier ratio (the official script uses 0 when a pair has at most 4 correspondences).
    pub inlier_ratio: f64,
    /// Registration RMSE, `None` when the pair had fewer than 4 correspondences (it then
    /// counts as a failed registration).
    pub rmse: Option<f64>,
}

/// Benchmark-level 2-D↔3-D numbers: means over scenes of the per-scene means.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary2d3d {
    /// Inlier ratio.
    pub inlier_ratio: f64,
    /// Feature-matching recall.
    pub feature_matching_recall: f64,
    /// Registration recall.
    pub registration_recall: f64,
}

/// Aggregates as `evaluate_2d3d_7Scenes.py`: per scene, the means of IR, `[IR ≥ τ]` and
/// `[RMSE < max_rmse]` (a missing RMSE counts 0); then the unweighted mean over scenes.
/// NaN for no pairs.
pub fn summarize_2d3d<K: Ord>(
    pairs: &[PairOutcome2d3d<K>],
    protocol: &RegistrationProtocol,
) -> Summary2d3d {
    let mut scenes: BTreeMap<&K, ([f64; 3], usize)> = BTreeMap::new();
    for p in pairs {
        let entry = scenes.entry(&p.scene).or_insert(([0.0; 3], 0));
        entry.0[0] += p.inlier_ratio;
        entry.0[1] += f64::from(u8::from(p.inlier_ratio >= protocol.min_inlier_ratio));
        entry.0[2] += f64::from(u8::from(p.rmse.is_some_and(|r| r < protocol.max_rmse)));
        entry.1 += 1;
    }
    let mut total = [0.0; 3];
    for (sums, n) in scenes.values() {
        for k in 0..3 {
            total[k] += sums[k] / *n as f64;
        }
    }
    let m = scenes.len() as f64;
    let [ir, fmr, rr] = total.map(|t| if scenes.is_empty() { f64::NAN } else { t / m });
    Summary2d3d {
        inlier_ratio: ir,
        feature_matching_recall: fmr,
        registration_recall: rr,
    }
}

/// The official ModelNet chamfer distance (`chamfer_distance` in
/// `benchmarks/evaluate_3d3d_modelnet.py`) of an estimated `tgt2src` transform.
///
/// `raw` is the complete model cloud, in the source frame (the source cloud is a crop of it;
/// the target a crop moved by the inverse of `tgt2src_gt`). Both crops are mapped into that
/// frame by the estimate — the source by `pred ∘ tgt2src_gt⁻¹`, the target by `pred` — and
///
/// `CD = mean_{s ∈ source} min_{r ∈ raw} ‖s′ − r‖² + mean_{t ∈ target} min_{r ∈ raw} ‖t′ − r‖²`:
///
/// *squared* distances, one direction each (crop → raw, never raw → crop), each averaged
/// over its crop, the two means summed. A perfect estimate leaves only the sampling distance
/// between the crops and the raw cloud (0 when they are subsets of it, as in ModelNet).
///
/// Nearest neighbours are found by brute force in f64: the ModelNet clouds have ~700–1 000
/// points, so a pair costs ~2·10⁶ distances.
///
/// # Errors
/// [`GeometryError::TooFewCorrespondences`] for an empty cloud; [`GeometryError::NonFinite`].
pub fn modelnet_chamfer_distance<P: Point3>(
    source: &[P],
    target: &[P],
    raw: &[P],
    tgt2src_gt: &RigidTransform,
    pred: &RigidTransform,
) -> Result<f64> {
    for len in [source.len(), target.len(), raw.len()] {
        if len == 0 {
            return Err(GeometryError::TooFewCorrespondences { needed: 1, got: 0 });
        }
    }
    let src = finite3(source, "source")?;
    let tgt = finite3(target, "target")?;
    let raw = finite3(raw, "raw")?;
    let src_to_raw = pred.compose(&tgt2src_gt.inverse());
    let mean_nearest_sq = |cloud: &[DVec3], t: &RigidTransform| {
        let sum: f64 = cloud
            .iter()
            .map(|p| {
                let q = t.apply(*p);
                raw.iter()
                    .map(|r| (q - *r).length_squared())
                    .fold(f64::INFINITY, f64::min)
            })
            .sum();
        sum / cloud.len() as f64
    };
    Ok(mean_nearest_sq(&src, &src_to_raw) + mean_nearest_sq(&tgt, pred))
}

/// One ModelNet / ModelLoNet pair's errors, as `evaluate_3d3d_modelnet.py` records them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelNetErrors {
    /// Relative rotation error against `tgt2src`, degrees (the same formula as 3DMatch).
    pub rre_deg: f64,
    /// Relative translation error against `tgt2src`, in the clouds' units.
    pub rte: f64,
    /// [`modelnet_chamfer_distance`].
    pub chamfer: f64,
}

impl ModelNetErrors {
    /// The errors of the estimated `tgt2src` transform `pred`.
    ///
    /// # Errors
    /// As [`modelnet_chamfer_distance`].
    pub fn new<P: Point3>(
        source: &[P],
        target: &[P],
        raw: &[P],
        tgt2src_gt: &RigidTransform,
        pred: &RigidTransform,
    ) -> Result<Self> {
        Ok(Self {
            rre_deg: rotation_error_deg(&tgt2src_gt.rotation, &pred.rotation),
            rte: translation_error(tgt2src_gt.translation, pred.translation),
            chamfer: modelnet_chamfer_distance(source, target, raw, tgt2src_gt, pred)?,
        })
    }
}

/// Benchmark-level ModelNet numbers: plain means over the registered pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SummaryModelNet {
    /// Mean RRE, degrees.
    pub rre_deg: f64,
    /// Mean RTE.
    pub rte: f64,
    /// Mean chamfer distance.
    pub chamfer: f64,
}

/// Aggregates as `evaluate_3d3d_modelnet.py`: the unweighted means of RRE, RTE and CD over
/// every pair that was registered; NaN for no pairs.
///
/// Unlike 3DMatch ([`summarize_3d3d`]) there is no registration recall and no success filter:
/// failed registrations count with their full error. The script's gate
/// (`num_correspondences >= queries_raw.shape[0] * 0.2`) compares the number of cycle-matched
/// correspondences with itself (`queries_raw` holds only the matched queries), so it always
/// passes and every pair is registered — with fewer than 3 correspondences Open3D returns the
/// identity, which is then scored.
pub fn summarize_modelnet(pairs: &[ModelNetErrors]) -> SummaryModelNet {
    let n = pairs.len() as f64;
    let mean = |f: fn(&ModelNetErrors) -> f64| {
        if pairs.is_empty() {
            f64::NAN
        } else {
            pairs.iter().map(f).sum::<f64>() / n
        }
    };
    SummaryModelNet {
        rre_deg: mean(|p| p.rre_deg),
        rte: mean(|p| p.rte),
        chamfer: mean(|p| p.chamfer),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::so3_exp;

    #[test]
    fn rotation_error_of_a_known_angle() {
        let r = so3_exp(DVec3::new(0.0, 0.0, 10f64.to_radians()));
        assert!((rotation_error_deg(&DMat3::IDENTITY, &r) - 10.0).abs() < 1e-10);
        assert_eq!(rotation_error_deg(&r, &r), 0.0);
    }

    #[test]
    fn pose_error_folds_the_translation_sign() {
        let gt = RigidTransform::new(DMat3::IDENTITY, DVec3::X);
        let est = RigidTransform::new(DMat3::IDENTITY, -DVec3::X * 3.0);
        let e = relative_pose_error(&gt, &est);
        assert!(e.translation_deg.abs() < 1e-12 && e.rotation_deg == 0.0);
        let est = RigidTransform::new(DMat3::IDENTITY, DVec3::new(1.0, 1.0, 0.0));
        assert!((relative_pose_error(&gt, &est).max() - 45.0).abs() < 1e-10);
    }

    #[test]
    fn pose_auc_matches_a_hand_computed_trapezoid() {
        // Errors 1, 3, 30 (one failure). Curve (0,0) (1,1/3) (3,2/3), closed at t with 2/3.
        // t = 5: 0.5·(1/3)·1 + 0.5·(1/3 + 2/3)·2 + (2/3)·2 = 1/6 + 1 + 4/3 = 2.5 → 0.5.
        let auc = pose_auc(&[30.0, 1.0, 3.0], &[5.0, 2.0]).expect("auc");
        assert!((auc[0] - 0.5).abs() < 1e-12, "{auc:?}");
        // t = 2: 1/6 + (1/3)·1 = 0.5 → 0.25.
        assert!((auc[1] - 0.25).abs() < 1e-12);
        // All perfect → AUC 1; NaN counts as failure.
        assert_eq!(pose_auc(&[0.0, 0.0], &[5.0]).expect("auc"), [1.0]);
        assert_eq!(pose_auc(&[0.0, f64::NAN], &[5.0]).expect("auc"), [0.5]);
        assert!(pose_auc(&[], &[5.0]).is_err());
        assert!(pose_auc(&[1.0], &[0.0]).is_err());
    }

    #[test]
    fn ratios_and_recalls() {
        let pred = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [5.0, 5.0, 5.0],
        ];
        let gt = [
            [0.05, 0.0, 0.0],
            [1.0, 0.0, 0.099],
            [0.0, 2.1, 0.0],
            [0.0, 0.0, 0.0],
        ];
        let ir = inlier_ratio(&pred, &gt, &RigidTransform::IDENTITY, 0.1).expect("ir");
        assert_eq!(ir, 0.5);
        assert_eq!(feature_matching_recall(&[0.04, 0.05, 0.5], 0.05), 2.0 / 3.0);
        assert_eq!(registration_recall(&[0.1, 0.2, 0.3], 0.2), 1.0 / 3.0);
        let shift = RigidTransform::new(DMat3::IDENTITY, DVec3::new(0.0, 3.0, 4.0));
        let rmse = registration_rmse(&pred, &RigidTransform::IDENTITY, &shift).expect("rmse");
        assert!((rmse - 5.0).abs() < 1e-12);
        assert_eq!(pose_accuracy(&[1.0, 5.0, 9.0], 5.0), 1.0 / 3.0);
    }

    #[test]
    fn summaries_average_over_successes_and_scenes() {
        let reg = |rre_deg, rmse| {
            Some(RegistrationErrors {
                rre_deg,
                rte: rre_deg / 10.0,
                rmse,
            })
        };
        let pairs = [
            PairOutcome3d {
                inlier_ratio: Some(0.5),
                registration: reg(2.0, 0.1),
            },
            PairOutcome3d {
                inlier_ratio: Some(0.01),
                registration: reg(90.0, 1.5),
            },
            PairOutcome3d {
                inlier_ratio: Some(0.3),
                registration: reg(4.0, 0.15),
            },
            PairOutcome3d {
                inlier_ratio: None,
                registration: None,
            },
        ];
        let s = summarize_3d3d(&pairs, &THREEDMATCH);
        assert!((s.inlier_ratio - 0.27).abs() < 1e-12);
        assert!((s.feature_matching_recall - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.registration_recall - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.rre_deg - 3.0).abs() < 1e-12 && (s.rte - 0.3).abs() < 1e-12);
        // The official script: the last registered pair succeeded → element 1 (the failure).
        assert_eq!(
            official_3dmatch_rre_rte(&pairs, &THREEDMATCH),
            Some((90.0, 9.0))
        );

        let p = |scene, inlier_ratio, rmse| PairOutcome2d3d {
            scene,
            inlier_ratio,
            rmse,
        };
        let pairs = [
            p("a", 0.2, Some(0.05)),
            p("a", 0.0, None),
            p("b", 0.5, Some(0.5)),
        ];
        let s = summarize_2d3d(&pairs, &TWO_D_THREE_D);
        assert!((s.inlier_ratio - 0.3).abs() < 1e-12); // (0.1 + 0.5) / 2
        assert!((s.feature_matching_recall - 0.75).abs() < 1e-12); // (0.5 + 1) / 2
        assert!((s.registration_recall - 0.25).abs() < 1e-12); // (0.5 + 0) / 2
    }
    #[test]
    fn modelnet_chamfer_matches_a_hand_computed_case() {
        // gt tgt2src: a quarter turn about z; the target crop is the raw crop turned back.
        let gt = RigidTransform::new(
            DMat3::from_rotation_z(core::f64::consts::FRAC_PI_2),
            DVec3::ZERO,
        );
        let raw = [
            [0.0, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.1, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [5.0, 5.0, 5.0], // in no crop: raw → crop distances are not part of the CD
        ];
        let source = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let target = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]; // gt⁻¹ of (0,0,0), (0,1,0)
        let cd = |pred: &RigidTransform| {
            modelnet_chamfer_distance(&source, &target, &raw, &gt, pred).expect("cd")
        };
        assert!(cd(&gt).abs() < 1e-24);
        // pred = shift by d = (0.1, 0, 0) after gt. Source: s + d lands on raw points (0).
        // Target: (0.1, 0, 0) on raw, (0.1, 1, 0) at squared distance 0.01 from (0, 1, 0):
        // mean 0.005. CD = 0 + 0.005 (squared: unsquared distances would give 0.05).
        let shift = RigidTransform::new(DMat3::IDENTITY, DVec3::new(0.1, 0.0, 0.0));
        let pred = shift.compose(&gt);
        assert!((cd(&pred) - 0.005).abs() < 1e-12, "{}", cd(&pred));
        // Composing gt⁻¹ on the other side would move the source by R⁻¹·d = (0, −0.1, 0)
        // and give 0.015: the order is pred ∘ gt⁻¹.
        let e = ModelNetErrors::new(&source, &target, &raw, &gt, &pred).expect("errors");
        assert!(e.rre_deg.abs() < 1e-6 && (e.rte - 0.1).abs() < 1e-12);
        assert!(matches!(
            modelnet_chamfer_distance(&source, &target, &raw[..0], &gt, &pred),
            Err(GeometryError::TooFewCorrespondences { .. })
        ));
        let mut nan = raw;
        nan[2][1] = f64::NAN;
        assert_eq!(
            modelnet_chamfer_distance(&source, &target, &nan, &gt, &pred),
            Err(GeometryError::NonFinite {
                input: "raw",
                index: 2
            })
        );
    }

    #[test]
    fn modelnet_summary_is_a_plain_mean() {
        let e = |rre_deg, rte, chamfer| ModelNetErrors {
            rre_deg,
            rte,
            chamfer,
        };
        let s = summarize_modelnet(&[e(1.0, 0.1, 0.01), e(179.0, 2.0, 0.5)]);
        assert_eq!(s.rre_deg, 90.0);
        assert!((s.rte - 1.05).abs() < 1e-15 && (s.chamfer - 0.255).abs() < 1e-15);
        assert!(summarize_modelnet(&[]).chamfer.is_nan());
    }
}
