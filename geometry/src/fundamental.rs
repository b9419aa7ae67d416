//! The normalised eight-point algorithm for the fundamental matrix (Hartley 1997), and a
//! RANSAC around it scored by the Sampson distance in pixels.

use alloc::vec::Vec;
use glam::{DMat3, DVec2, DVec3};

use crate::error::{GeometryError, Result};
use crate::essential::{epipolar_row, mat_from_row_major, sampson_sq};
use crate::linalg::{frobenius, smallest_right_singular_vectors, svd3};
use crate::math::is_positive;
use crate::point::{Point2, planar_pairs};
use crate::ransac::{self, Problem, RansacEstimate, RansacOptions, pick, planar_key};

/// Hartley's conditioning: the similarity `T` moving the centroid to the origin and the mean
/// distance to √2, and the transformed points (`None` if all points coincide).
pub(crate) fn hartley(points: impl Iterator<Item = DVec2> + Clone) -> Option<(DMat3, Vec<DVec2>)> {
    let (mut sum, mut n) = (DVec2::ZERO, 0usize);
    for p in points.clone() {
        sum += p;
        n += 1;
    }
    if n == 0 {
        return None;
    }
    let c = sum / n as f64;
    let mean_dist = points.clone().map(|p| (p - c).length()).sum::<f64>() / n as f64;
    if !is_positive(mean_dist) {
        return None;
    }
    let s = core::f64::consts::SQRT_2 / mean_dist;
    let t = DMat3::from_cols(
        DVec3::new(s, 0.0, 0.0),
        DVec3::new(0.0, s, 0.0),
        DVec3::new(-s * c.x, -s * c.y, 1.0),
    );
    Some((t, points.map(|p| (p - c) * s).collect()))
}

/// The fundamental matrix (rank 2, unit Frobenius norm) with `p₂ᵀ·F·p₁ = 0` for eight or
/// more pixel correspondences, by the normalised eight-point algorithm.
///
/// # Errors
/// Length mismatch, fewer than 8, NaN; `CoincidentPoints` / `CollinearPoints` for a
/// degenerate image; [`GeometryError::Decomposition`] if an SVD fails.
pub fn fundamental_eight_point<P: Point2>(pixels1: &[P], pixels2: &[P]) -> Result<DMat3> {
    let (p1, p2) = planar_pairs(("pixels1", pixels1), ("pixels2", pixels2), 8)?;
    let idx: Vec<usize> = (0..p1.len()).collect();
    eight_point(&p1, &p2, &idx).ok_or(GeometryError::Decomposition {
        what: "eight-point SVD",
    })
}

pub(crate) fn eight_point(p1: &[DVec2], p2: &[DVec2], idx: &[usize]) -> Option<DMat3> {
    let (t1, n1) = hartley(idx.iter().map(|&i| p1[i]))?;
    let (t2, n2) = hartley(idx.iter().map(|&i| p2[i]))?;
    let rows: Vec<f64> = n1
        .iter()
        .zip(&n2)
        .flat_map(|(a, b)| epipolar_row(*a, *b))
        .collect();
    let f = smallest_right_singular_vectors(&rows, 9, 1)?;
    // Enforce rank 2 by dropping the smallest singular value.
    let svd = svd3(&mat_from_row_major(&f[0]))?;
    let f_rank2 =
        svd.u * DMat3::from_diagonal(DVec3::new(svd.s.x, svd.s.y, 0.0)) * svd.v.transpose();
    let f = t2.transpose() * f_rank2 * t1;
    let norm = frobenius(&f);
    (norm > 0.0 && norm.is_finite()).then(|| f * (1.0 / norm))
}

/// RANSAC over eight-point samples; inliers have a Sampson distance ≤ `options.threshold`
/// pixels. The model is refit on all inliers.
///
/// # Errors
/// As [`fundamental_eight_point`], plus invalid options and [`GeometryError::NoConsensus`].
pub fn fundamental_ransac<P: Point2>(
    pixels1: &[P],
    pixels2: &[P],
    options: &RansacOptions,
) -> Result<RansacEstimate<DMat3>> {
    options.validate()?;
    let (p1, p2) = planar_pairs(("pixels1", pixels1), ("pixels2", pixels2), 8)?;
    let build = |order: &[usize]| FundamentalProblem {
        p1: pick(&p1, order),
        p2: pick(&p2, order),
    };
    ransac::run_canonical(p1.len(), |i| planar_key(&p1, &p2, i), build, options)
}

struct FundamentalProblem {
    p1: Vec<DVec2>,
    p2: Vec<DVec2>,
}

impl Problem for FundamentalProblem {
    type Model = DMat3;
    const SAMPLE_SIZE: usize = 8;

    fn len(&self) -> usize {
        self.p1.len()
    }

    fn fit_sample(&self, sample: &[usize], out: &mut Vec<DMat3>) {
        out.extend(eight_point(&self.p1, &self.p2, sample));
    }

    fn residual_sq(&self, model: &DMat3, i: usize) -> f64 {
        sampson_sq(model, self.p1[i], self.p2[i])
    }
}
