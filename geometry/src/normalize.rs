//! Unit-sphere normalisation of a point cloud, as the official `normalize_coord`
//! (spec §8.6), and its inverse.

use alloc::vec::Vec;

use crate::error::{GeometryError, Result};
use crate::math;

/// The official epsilon added to the radius before dividing.
pub const NORMALIZE_EPS: f64 = 1e-8;

/// The largest coordinate magnitude [`normalize_coord`] accepts, in the cloud's own units.
///
/// The radius is an f32 square root of an f32 sum of three squares: with every coordinate
/// within ±1e18 a centred difference is within ±2e18 and the sum of squares within 1.2e37,
/// well inside f32 (3.4e38). Beyond some ±1.8e19 it overflows to infinity and the whole cloud
/// normalises to zeros or NaN. A million kilometres in metres is 1e9: real scans are far
/// inside this.
pub const MAX_COORDINATE: f64 = 1e18;

/// What [`normalize_coord`] removed: `p = p_n·length + centroid`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormMeta {
    /// The mean of the points (f32 accumulation, as the official code).
    pub centroid: [f32; 3],
    /// The largest distance of a point from the centroid (without the epsilon).
    pub length: f32,
}

/// Maps a cloud into the unit ball: `c = mean(p)`, `m = max ‖p − c‖`,
/// `p_n = (p − c) / (m + 1e-8)`.
///
/// Arithmetic follows NumPy on a float32 array: the mean is a sequential f32 sum over the rows
/// divided by `N` in f32 (an axis-0 reduction, so no pairwise summation); the radius is an f32
/// square root of the f32 sum of squares; the divisor `m + 1e-8` is rounded to f32.
///
/// # Errors
/// [`GeometryError::TooFewCorrespondences`] for an empty cloud; [`GeometryError::NonFinite`];
/// [`GeometryError::CoordinateTooLarge`] for a coordinate beyond ±[`MAX_COORDINATE`].
/// A cloud whose points all coincide is valid (it maps to the origin, `length = 0`).
pub fn normalize_coord(points: &[[f32; 3]]) -> Result<(Vec<[f32; 3]>, NormMeta)> {
    if points.is_empty() {
        return Err(GeometryError::TooFewCorrespondences { needed: 1, got: 0 });
    }
    if let Some(index) = points.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        return Err(GeometryError::NonFinite {
            input: "points",
            index,
        });
    }
    if let Some((index, value)) = first_too_large(points) {
        return Err(GeometryError::CoordinateTooLarge {
            input: "points",
            index,
            value: f64::from(value),
            bound: MAX_COORDINATE,
        });
    }
    let mut sum = [0f32; 3];
    for p in points {
        for axis in 0..3 {
            sum[axis] += p[axis];
        }
    }
    let n = points.len() as f32;
    let centroid = sum.map(|s| s / n);
    let centred: Vec<[f32; 3]> = points
        .iter()
        .map(|p| [p[0] - centroid[0], p[1] - centroid[1], p[2] - centroid[2]])
        .collect();
    let length = centred
        .iter()
        .map(|d| math::sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]))
        .fold(0f32, f32::max);
    let divisor = (f64::from(length) + NORMALIZE_EPS) as f32;
    let normalized = centred.iter().map(|d| d.map(|x| x / divisor)).collect();
    Ok((normalized, NormMeta { centroid, length }))
}

/// The first point with a coordinate beyond ±[`MAX_COORDINATE`], and that coordinate.
pub fn first_too_large(points: &[[f32; 3]]) -> Option<(usize, f32)> {
    points.iter().enumerate().find_map(|(i, p)| {
        p.iter()
            .find(|&&v| f64::from(v).abs() > MAX_COORDINATE)
            .map(|&v| (i, v))
    })
}

/// The inverse map `p_n·length + centroid` (official `denormalize_points_meta`, in f32).
pub fn denormalize(points: &[[f32; 3]], meta: &NormMeta) -> Vec<[f32; 3]> {
    points
        .iter()
        .map(|p| core::array::from_fn(|axis| p[axis] * meta.length + meta.centroid[axis]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_into_the_unit_ball_and_back() {
        let pts = [
            [1.0f32, 2.0, 3.0],
            [3.0, 2.0, 3.0],
            [2.0, 4.0, 3.0],
            [2.0, 0.0, 3.0],
        ];
        let (norm, meta) = normalize_coord(&pts).expect("normalize");
        assert_eq!(meta.centroid, [2.0, 2.0, 3.0]);
        assert_eq!(meta.length, 2.0);
        assert_eq!(norm[0], [-0.5, 0.0, 0.0]);
        assert_eq!(norm[2], [0.0, 1.0, 0.0]);
        let back = denormalize(&norm, &meta);
        for (a, b) in back.iter().zip(&pts) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn coincident_cloud_goes_to_the_origin() {
        let (norm, meta) = normalize_coord(&[[5.0f32, 5.0, 5.0]; 3]).expect("normalize");
        assert_eq!(meta.length, 0.0);
        assert!(norm.iter().all(|p| *p == [0.0; 3]));
    }

    #[test]
    fn coordinates_beyond_the_bound_are_refused_by_index() {
        // 1e20 used to normalise to zeros with an infinite length.
        let far = [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [1e20, 0.0, 0.0]];
        assert_eq!(
            normalize_coord(&far),
            Err(GeometryError::CoordinateTooLarge {
                input: "points",
                index: 2,
                value: 1e20f32.into(),
                bound: 1e18,
            })
        );
        assert_eq!(first_too_large(&[[0.0, -2e18, 0.0]]), Some((0, -2e18)));
        // At the bound itself, on every axis and of both signs, all stays finite.
        // The f32 nearest 1e18 is just below it.
        let m = MAX_COORDINATE as f32;
        assert!(f64::from(m) <= MAX_COORDINATE);
        let edge = [[m, m, m], [-m, -m, -m]];
        let (norm, meta) = normalize_coord(&edge).expect("at the bound");
        assert!(meta.length.is_finite() && meta.length > 0.0);
        assert!(norm.iter().flatten().all(|v| v.is_finite()));
        let edge_one_side = [[m; 3], [m, 0.0, -m], [-m, -m, m]];
        let (norm, meta) = normalize_coord(&edge_one_side).expect("at the bound");
        assert!(meta.length.is_finite());
        assert!(norm.iter().flatten().all(|v| v.is_finite()));
    }

    #[test]
    fn named_errors() {
        assert!(matches!(
            normalize_coord(&[]),
            Err(GeometryError::TooFewCorrespondences { .. })
        ));
        assert_eq!(
            normalize_coord(&[[0.0, 0.0, 0.0], [f32::INFINITY, 0.0, 0.0]]),
            Err(GeometryError::NonFinite {
                input: "points",
                index: 1
            })
        );
    }
}
