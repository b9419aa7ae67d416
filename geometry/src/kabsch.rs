//! Weighted least-squares alignment of paired 3-D points: Kabsch (rotation + translation) and
//! Umeyama (with scale).
//!
//! Minimises `Σ wᵢ ‖s·R·pᵢ + t − qᵢ‖²`. With the weighted centroids `p̄`, `q̄` and the
//! cross-covariance `Σ = Σ wᵢ (qᵢ − q̄)(pᵢ − p̄)ᵀ = U·D·Vᵀ`, the optimum is
//! `R = U·diag(1, 1, d)·Vᵀ` with `d = sign(det U·det V)` (a rotation, never a reflection),
//! `s = (D₁ + D₂ + d·D₃) / Σ wᵢ‖pᵢ − p̄‖²` (Umeyama 1991) and `t = q̄ − s·R·p̄`.

use alloc::vec::Vec;
use glam::{DMat3, DVec3};

use crate::degeneracy::check_spread3;
use crate::error::{GeometryError, Result};
use crate::linalg::svd3;
use crate::math::is_positive;
use crate::point::{Point3, check_pairs, finite3};
use crate::transform::{RigidTransform, Similarity};

/// The rigid transform that best maps `source[i]` onto `target[i]` in the weighted
/// least-squares sense (uniform weights when `weights` is `None`).
///
/// # Errors
/// [`GeometryError::LengthMismatch`] / [`GeometryError::TooFewCorrespondences`] (< 3 pairs);
/// [`GeometryError::NonFinite`] for a NaN coordinate or weight;
/// [`GeometryError::InvalidParameter`] for a negative weight or all-zero weights;
/// [`GeometryError::CoincidentPoints`] / [`GeometryError::CollinearPoints`] when the
/// positively weighted points of either cloud do not determine a rotation.
pub fn kabsch<P: Point3>(
    source: &[P],
    target: &[P],
    weights: Option<&[f64]>,
) -> Result<RigidTransform> {
    fit_checked(source, target, weights, false).map(|s| s.rigid())
}

/// As [`kabsch`], also estimating a uniform scale: `target ≈ s·R·source + t`.
///
/// # Errors
/// As [`kabsch`].
pub fn umeyama<P: Point3>(
    source: &[P],
    target: &[P],
    weights: Option<&[f64]>,
) -> Result<Similarity> {
    fit_checked(source, target, weights, true)
}

fn fit_checked<P: Point3>(
    source: &[P],
    target: &[P],
    weights: Option<&[f64]>,
    with_scale: bool,
) -> Result<Similarity> {
    check_pairs("source", source.len(), "target", target.len(), 3)?;
    let src = finite3(source, "source")?;
    let tgt = finite3(target, "target")?;
    let w: Vec<f64> = match weights {
        None => alloc::vec![1.0; src.len()],
        Some(w) => {
            check_pairs("source", src.len(), "weights", w.len(), 3)?;
            if let Some(index) = w.iter().position(|x| !x.is_finite()) {
                return Err(GeometryError::NonFinite {
                    input: "weights",
                    index,
                });
            }
            if let Some(&value) = w.iter().find(|&&x| x < 0.0) {
                return Err(GeometryError::InvalidParameter {
                    name: "weights",
                    value,
                });
            }
            w.to_vec()
        }
    };
    let used: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 0.0).collect();
    if used.is_empty() {
        return Err(GeometryError::InvalidParameter {
            name: "weights",
            value: 0.0,
        });
    }
    let pick = |pts: &[DVec3]| used.iter().map(|&i| pts[i]).collect::<Vec<_>>();
    check_spread3(&pick(&src), "source")?;
    check_spread3(&pick(&tgt), "target")?;
    procrustes(used.iter().map(|&i| (src[i], tgt[i], w[i])), with_scale).ok_or(
        GeometryError::Decomposition {
            what: "cross-covariance SVD",
        },
    )
}

/// The unchecked core shared with RANSAC: `None` only if the SVD fails or the total weight
/// is zero. The iterator is walked twice (centroids first, for accuracy).
pub(crate) fn procrustes<I>(pairs: I, with_scale: bool) -> Option<Similarity>
where
    I: Iterator<Item = (DVec3, DVec3, f64)> + Clone,
{
    let (mut total, mut sum_p, mut sum_q) = (0.0, DVec3::ZERO, DVec3::ZERO);
    for (p, q, w) in pairs.clone() {
        total += w;
        sum_p += w * p;
        sum_q += w * q;
    }
    if !is_positive(total) {
        return None;
    }
    let (p_bar, q_bar) = (sum_p / total, sum_q / total);
    let mut sigma = DMat3::ZERO;
    let mut var_p = 0.0;
    for (p, q, w) in pairs {
        let (dp, dq) = (p - p_bar, q - q_bar);
        // Column j of the outer product dq·dpᵀ is dq·dp_j.
        sigma += DMat3::from_cols(dq * (w * dp.x), dq * (w * dp.y), dq * (w * dp.z));
        var_p += w * dp.length_squared();
    }
    let svd = svd3(&sigma)?;
    let d = if svd.u.determinant() * svd.v.determinant() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let rotation = svd.u * DMat3::from_diagonal(DVec3::new(1.0, 1.0, d)) * svd.v.transpose();
    let scale = if with_scale {
        if !is_positive(var_p) {
            return None;
        }
        (svd.s.x + svd.s.y + d * svd.s.z) / var_p
    } else {
        1.0
    };
    Some(Similarity {
        scale,
        rotation,
        translation: q_bar - scale * (rotation * p_bar),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::so3_exp;

    fn cloud() -> Vec<DVec3> {
        (0..7)
            .map(|i| {
                let f = i as f64;
                DVec3::new(libm::sin(f) * 2.0, libm::cos(1.3 * f), 0.5 * f - 1.0)
            })
            .collect()
    }

    #[test]
    fn recovers_an_exact_similarity() {
        let r = so3_exp(DVec3::new(0.4, -1.2, 2.5));
        let t = DVec3::new(3.0, -1.0, 0.25);
        let src = cloud();
        let tgt: Vec<DVec3> = src.iter().map(|p| 1.7 * (r * *p) + t).collect();
        let sim = umeyama(&src, &tgt, None).expect("fit");
        assert!((sim.scale - 1.7).abs() < 1e-12);
        assert!(
            (sim.rotation - r)
                .abs()
                .to_cols_array()
                .iter()
                .all(|&e| e < 1e-12)
        );
        assert!((sim.translation - t).length() < 1e-12);
    }

    #[test]
    fn zero_weights_ignore_outliers() {
        let r = so3_exp(DVec3::new(0.1, 0.2, -0.3));
        let src = cloud();
        let mut tgt: Vec<DVec3> = src.iter().map(|p| r * *p).collect();
        tgt[6] = DVec3::splat(100.0);
        let mut w = alloc::vec![1.0; 7];
        w[6] = 0.0;
        let fit = kabsch(&src, &tgt, Some(&w)).expect("fit");
        assert!(
            (fit.rotation - r)
                .abs()
                .to_cols_array()
                .iter()
                .all(|&e| e < 1e-12)
        );
        assert!(fit.translation.length() < 1e-12);
    }

    #[test]
    fn reflection_is_never_returned() {
        // A mirrored target: the best proper rotation still has det +1.
        let src = cloud();
        let tgt: Vec<DVec3> = src.iter().map(|p| DVec3::new(-p.x, p.y, p.z)).collect();
        let fit = kabsch(&src, &tgt, None).expect("fit");
        assert!((fit.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn named_errors() {
        let src = cloud();
        assert!(matches!(
            kabsch(&src[..2], &src[..2], None),
            Err(GeometryError::TooFewCorrespondences { needed: 3, got: 2 })
        ));
        assert!(matches!(
            kabsch(&src, &src[..5], None),
            Err(GeometryError::LengthMismatch { .. })
        ));
        let mut nan = src.clone();
        nan[3].y = f64::NAN;
        assert_eq!(
            kabsch(&src, &nan, None),
            Err(GeometryError::NonFinite {
                input: "target",
                index: 3
            })
        );
        let line: Vec<DVec3> = (0..5).map(|i| DVec3::X * i as f64).collect();
        assert_eq!(
            kabsch(&line, &src[..5], None),
            Err(GeometryError::CollinearPoints { input: "source" })
        );
        assert_eq!(
            kabsch(&src[..4], &[DVec3::ONE; 4], None),
            Err(GeometryError::CoincidentPoints { input: "target" })
        );
        let w = [1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        assert!(matches!(
            kabsch(&src, &src, Some(&w)),
            Err(GeometryError::InvalidParameter {
                name: "weights",
                ..
            })
        ));
        assert!(matches!(
            kabsch(&src, &src, Some(&[0.0; 7])),
            Err(GeometryError::InvalidParameter {
                name: "weights",
                ..
            })
        ));
    }
}
