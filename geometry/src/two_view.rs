//! Relative pose of two calibrated cameras: five-point RANSAC on the Sampson distance, then
//! `R, t` chosen among the four decompositions of `E` by cheirality (OpenCV's
//! `findEssentialMat` + `recoverPose`, the pipeline of the official MegaDepth/ScanNet
//! benchmarks).

use alloc::vec::Vec;
use glam::{DMat3, DVec2, DVec3};

use crate::error::{GeometryError, Result};
use crate::essential::{sampson_sq, solve};
use crate::intrinsics::Intrinsics;
use crate::linalg::{frobenius, skew, so3_exp, solve_spd, svd3};
use crate::math;
use crate::point::{Point2, check_pairs, finite2, planar_pairs};
use crate::ransac::{
    self, Problem, RansacEstimate, RansacOptions, canonical_order, pick, planar_key,
    to_caller_indices,
};
use crate::transform::RigidTransform;

/// An essential matrix with the pose it was decomposed into.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativePose {
    /// `E` (unit Frobenius norm) with `q₂ᵀ·E·q₁ = 0` for normalised points.
    pub essential: DMat3,
    /// Camera 1 → camera 2 (`x₂ = R·x₁ + t`), `‖t‖ = 1` (scale is unobservable).
    pub pose: RigidTransform,
    /// Inliers triangulated in front of both cameras under `pose`.
    pub in_front: usize,
}

/// Relative pose from pixel correspondences of two calibrated cameras.
///
/// `options.threshold` is in pixels and is converted as the official benchmark does:
/// `threshold / mean(fx₁, fy₁, fx₂, fy₂)` in normalised units (for zero skew this equals
/// `0.5 / (mean|K₁[:2,:2]| + mean|K₂[:2,:2]|)` at 0.5 px). Use
/// [`crate::metrics::TWO_VIEW_RANSAC`] for the official settings.
///
/// # Errors
/// Length mismatch, fewer than 5, NaN, invalid intrinsics or options; `CoincidentPoints` /
/// `CollinearPoints` for degenerate point sets; [`GeometryError::NoConsensus`];
/// [`GeometryError::NoSolution`] if no decomposition puts an inlier in front of both cameras.
pub fn essential_ransac<P: Point2>(
    pixels1: &[P],
    pixels2: &[P],
    k1: &Intrinsics,
    k2: &Intrinsics,
    options: &RansacOptions,
) -> Result<RansacEstimate<RelativePose>> {
    k1.validate()?;
    k2.validate()?;
    options.validate()?;
    check_pairs("pixels1", pixels1.len(), "pixels2", pixels2.len(), 5)?;
    let q1: Vec<DVec2> = finite2(pixels1, "pixels1")?
        .iter()
        .map(|p| k1.normalize(*p))
        .collect();
    let q2: Vec<DVec2> = finite2(pixels2, "pixels2")?
        .iter()
        .map(|p| k2.normalize(*p))
        .collect();
    let focal = 0.25 * (k1.fx + k1.fy + k2.fx + k2.fy);
    let normalized = RansacOptions {
        threshold: options.threshold / focal,
        ..*options
    };
    essential_ransac_normalized(&q1, &q2, &normalized)
}

/// As [`essential_ransac`] on normalised image coordinates (`K⁻¹·pixel`), the threshold
/// in normalised units.
///
/// # Errors
/// As [`essential_ransac`].
pub fn essential_ransac_normalized<P: Point2>(
    points1: &[P],
    points2: &[P],
    options: &RansacOptions,
) -> Result<RansacEstimate<RelativePose>> {
    options.validate()?;
    let (q1, q2) = planar_pairs(("points1", points1), ("points2", points2), 5)?;
    let order = canonical_order(q1.len(), |i| planar_key(&q1, &q2, i));
    let problem = EssentialProblem {
        q1: pick(&q1, &order),
        q2: pick(&q2, &order),
    };
    let est = ransac::run(&problem, options)?;
    let (pose, in_front) = best_decomposition(&est.model, &problem.q1, &problem.q2, &est.inliers)
        .ok_or(GeometryError::NoSolution {
        solver: "cheirality",
    })?;
    Ok(RansacEstimate {
        model: RelativePose {
            essential: est.model,
            pose,
            in_front,
        },
        inliers: to_caller_indices(&order, &est.inliers),
        iterations: est.iterations,
    })
}

/// The decomposition of `essential` that puts the most correspondences (normalised
/// coordinates) in front of both cameras, and that count (OpenCV's `recoverPose`).
///
/// # Errors
/// Length mismatch, no correspondences, NaN; [`GeometryError::NonFinite`] for a non-finite
/// `essential`; [`GeometryError::NoSolution`] if no point is in front of both cameras.
pub fn recover_pose<P: Point2>(
    essential: &DMat3,
    points1: &[P],
    points2: &[P],
) -> Result<(RigidTransform, usize)> {
    if !essential.is_finite() {
        return Err(GeometryError::NonFinite {
            input: "essential",
            index: 0,
        });
    }
    check_pairs("points1", points1.len(), "points2", points2.len(), 1)?;
    let q1 = finite2(points1, "points1")?;
    let q2 = finite2(points2, "points2")?;
    let idx: Vec<usize> = (0..q1.len()).collect();
    best_decomposition(essential, &q1, &q2, &idx).ok_or(GeometryError::NoSolution {
        solver: "cheirality",
    })
}

/// The four `(R, t)` with `[t]×·R ∝ E`: `R = U·W·Vᵀ` or `U·Wᵀ·Vᵀ`, `t = ±u₃`.
pub(crate) fn decompositions(e: &DMat3) -> Option<[RigidTransform; 4]> {
    let svd = svd3(e)?;
    // E's sign is free, so U and V can be made proper rotations.
    let fix = |m: DMat3| if m.determinant() < 0.0 { -m } else { m };
    let (u, v) = (fix(svd.u), fix(svd.v));
    let w = DMat3::from_cols(
        DVec3::new(0.0, 1.0, 0.0),
        DVec3::new(-1.0, 0.0, 0.0),
        DVec3::Z,
    );
    let r1 = u * w * v.transpose();
    let r2 = u * w.transpose() * v.transpose();
    let t = u.z_axis;
    Some([
        RigidTransform::new(r1, t),
        RigidTransform::new(r1, -t),
        RigidTransform::new(r2, t),
        RigidTransform::new(r2, -t),
    ])
}

/// Whether the midpoint triangulation of `q1 ↔ q2` under `pose` has positive depth in both
/// cameras.
fn in_front(pose: &RigidTransform, q1: DVec2, q2: DVec2) -> bool {
    // Least squares for λ₁·a + t ≈ λ₂·b with a = R·q₁ₕ, b = q₂ₕ; the depths are λ₁, λ₂.
    let a = pose.rotation * q1.extend(1.0);
    let b = q2.extend(1.0);
    let t = pose.translation;
    let (aa, ab, bb, at, bt) = (a.dot(a), a.dot(b), b.dot(b), a.dot(t), b.dot(t));
    let det = aa * bb - ab * ab;
    if det.is_nan() || det <= 1e-14 * aa * bb {
        return false; // parallel rays: a point at infinity decides nothing
    }
    let l1 = (-at * bb + ab * bt) / det;
    let l2 = (aa * bt - ab * at) / det;
    l1 > 0.0 && l2 > 0.0
}

fn best_decomposition(
    e: &DMat3,
    q1: &[DVec2],
    q2: &[DVec2],
    idx: &[usize],
) -> Option<(RigidTransform, usize)> {
    let candidates = decompositions(e)?;
    let mut best: Option<(RigidTransform, usize)> = None;
    for pose in candidates {
        let count = idx
            .iter()
            .filter(|&&i| in_front(&pose, q1[i], q2[i]))
            .count();
        if best.as_ref().is_none_or(|(_, c)| count > *c) {
            best = Some((pose, count));
        }
    }
    best.filter(|(_, c)| *c > 0)
}

/// `E = [t]×·R`, scaled to unit Frobenius norm.
fn essential_from_pose(pose: &RigidTransform) -> DMat3 {
    let e = skew(pose.translation) * pose.rotation;
    let norm = frobenius(&e);
    if norm > 0.0 { e * (1.0 / norm) } else { e }
}

/// Signed Sampson residuals of `pose` on `idx`.
fn sampson_residuals(
    q1: &[DVec2],
    q2: &[DVec2],
    idx: &[usize],
    pose: &RigidTransform,
    out: &mut Vec<f64>,
) {
    let e = skew(pose.translation) * pose.rotation;
    out.clear();
    for &i in idx {
        let (x1, x2) = (q1[i].extend(1.0), q2[i].extend(1.0));
        let (ex1, etx2) = (e * x1, e.transpose() * x2);
        let den = ex1.x * ex1.x + ex1.y * ex1.y + etx2.x * etx2.x + etx2.y * etx2.y;
        out.push(if den > 0.0 {
            x2.dot(ex1) / math::sqrt(den)
        } else {
            0.0
        });
    }
}

/// The pose moved by `δ = (δω, δa, δb)`: `R ← exp([δω]×)·R`, `t ← normalize(t + δa·b₁ + δb·b₂)`
/// with `b₁, b₂ ⊥ t` (five degrees of freedom: the scale of `t` is not observable).
fn perturb(pose: &RigidTransform, d: &[f64; 5]) -> RigidTransform {
    let t = pose.translation.normalize_or_zero();
    let b1 = t.any_orthonormal_vector();
    let b2 = t.cross(b1);
    let rotation = so3_exp(DVec3::new(d[0], d[1], d[2])) * pose.rotation;
    RigidTransform::new(rotation, (t + b1 * d[3] + b2 * d[4]).normalize_or_zero())
}

/// Minimises the squared Sampson error `Σ d(qᵢ, E)²` of normalised correspondences over the
/// relative pose (`E = [t]×·R`, five degrees of freedom, `‖t‖ = 1`) by Gauss-Newton from
/// `initial`.
///
/// # Errors
/// Length mismatch, fewer than 5, NaN; `NonFinite` if `initial` is not finite or has a zero
/// translation.
pub fn refine_relative_pose<P: Point2>(
    points1: &[P],
    points2: &[P],
    initial: &RigidTransform,
) -> Result<RigidTransform> {
    check_pairs("points1", points1.len(), "points2", points2.len(), 5)?;
    let q1 = finite2(points1, "points1")?;
    let q2 = finite2(points2, "points2")?;
    let valid = initial.rotation.is_finite()
        && initial.translation.is_finite()
        && initial.translation.length() > 0.0;
    if !valid {
        return Err(GeometryError::NonFinite {
            input: "initial",
            index: 0,
        });
    }
    let idx: Vec<usize> = (0..q1.len()).collect();
    Ok(gauss_newton_sampson(&q1, &q2, &idx, initial))
}

/// Gauss-Newton on the Sampson error of the inliers `idx` (central-difference Jacobian: the
/// analytic one of the Sampson ratio is long and this runs once per local optimisation).
fn gauss_newton_sampson(
    q1: &[DVec2],
    q2: &[DVec2],
    idx: &[usize],
    initial: &RigidTransform,
) -> RigidTransform {
    const STEP: f64 = 1e-6;
    let mut pose = RigidTransform::new(initial.rotation, initial.translation.normalize_or_zero());
    let (mut r, mut rp, mut rm) = (Vec::new(), Vec::new(), Vec::new());
    sampson_residuals(q1, q2, idx, &pose, &mut r);
    let mut cost: f64 = r.iter().map(|v| v * v).sum();
    for _ in 0..10 {
        let mut jac = alloc::vec![[0.0; 5]; idx.len()];
        for k in 0..5 {
            let mut d = [0.0; 5];
            d[k] = STEP;
            sampson_residuals(q1, q2, idx, &perturb(&pose, &d), &mut rp);
            d[k] = -STEP;
            sampson_residuals(q1, q2, idx, &perturb(&pose, &d), &mut rm);
            for (row, (p, m)) in jac.iter_mut().zip(rp.iter().zip(&rm)) {
                row[k] = (p - m) / (2.0 * STEP);
            }
        }
        let mut jtj = [0.0; 25];
        let mut jtr = [0.0; 5];
        for (row, res) in jac.iter().zip(&r) {
            for a in 0..5 {
                jtr[a] -= row[a] * res;
                for b in 0..5 {
                    jtj[a * 5 + b] += row[a] * row[b];
                }
            }
        }
        let trace: f64 = (0..5).map(|a| jtj[a * 6]).sum();
        for a in 0..5 {
            jtj[a * 6] += 1e-12 * trace + 1e-300;
        }
        let Some(step) = solve_spd(&jtj, &jtr) else {
            break;
        };
        let mut scale = 1.0;
        let mut accepted = false;
        for _ in 0..8 {
            let d: [f64; 5] = core::array::from_fn(|k| step[k] * scale);
            let candidate = perturb(&pose, &d);
            sampson_residuals(q1, q2, idx, &candidate, &mut rp);
            let c: f64 = rp.iter().map(|v| v * v).sum();
            if c < cost {
                (pose, cost, accepted) = (candidate, c, true);
                core::mem::swap(&mut r, &mut rp);
                break;
            }
            scale *= 0.5;
        }
        if !accepted || step.iter().map(|s| s * s).sum::<f64>() < 1e-24 {
            break;
        }
    }
    pose
}

struct EssentialProblem {
    q1: Vec<DVec2>,
    q2: Vec<DVec2>,
}

impl Problem for EssentialProblem {
    type Model = DMat3;
    const SAMPLE_SIZE: usize = 5;

    fn len(&self) -> usize {
        self.q1.len()
    }

    fn fit_sample(&self, sample: &[usize], out: &mut Vec<DMat3>) {
        solve(&self.q1, &self.q2, sample, out);
    }

    fn refine(&self, inliers: &[usize], current: &DMat3, out: &mut Vec<DMat3>) {
        // Gauss-Newton on the Sampson error from two starts: the current model, and the
        // best algebraic least-squares solution on all inliers. The cost has shallow local
        // minima along the rotation–translation ambiguity of narrow fields of view; the
        // linear all-inlier estimate usually starts in the right basin when a model from a
        // noisy minimal sample does not. The driver keeps whichever scores best.
        let mut algebraic = Vec::new();
        solve(&self.q1, &self.q2, inliers, &mut algebraic);
        let sse = |e: &DMat3| {
            inliers
                .iter()
                .map(|&i| sampson_sq(e, self.q1[i], self.q2[i]))
                .sum::<f64>()
        };
        let best_algebraic = algebraic
            .iter()
            .min_by(|a, b| sse(a).total_cmp(&sse(b)))
            .copied();
        out.extend_from_slice(&algebraic);
        for start in core::iter::once(*current).chain(best_algebraic) {
            if let Some((pose, _)) = best_decomposition(&start, &self.q1, &self.q2, inliers) {
                let polished = gauss_newton_sampson(&self.q1, &self.q2, inliers, &pose);
                out.push(essential_from_pose(&polished));
            }
        }
    }

    fn residual_sq(&self, model: &DMat3, i: usize) -> f64 {
        sampson_sq(model, self.q1[i], self.q2[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recover_pose_picks_the_physical_decomposition() {
        let r = so3_exp(DVec3::new(0.05, 0.3, -0.1));
        let t = DVec3::new(-1.0, 0.2, 0.1).normalize();
        let e = skew(t) * r;
        let pts: Vec<DVec3> = (0..12)
            .map(|i| {
                let f = i as f64;
                DVec3::new(
                    libm::sin(f * 0.7),
                    libm::cos(f * 1.3) * 0.8,
                    4.0 + libm::sin(f * 0.37),
                )
            })
            .collect();
        let (q1, q2) = crate::essential::two_views(r, t, &pts);
        let (pose, n) = recover_pose(&e, &q1, &q2).expect("pose");
        assert_eq!(n, 12);
        assert!(
            (pose.rotation - r)
                .abs()
                .to_cols_array()
                .iter()
                .all(|&v| v < 1e-10)
        );
        assert!((pose.translation - t).length() < 1e-10);
        // Scaling or negating E changes nothing.
        let (pose2, _) = recover_pose(&(e * -3.0), &q1, &q2).expect("pose");
        assert!((pose2.translation - t).length() < 1e-10);
    }
}
