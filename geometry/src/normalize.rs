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
    check_cloud(points.iter().map(|p| p.map(f64::from)))?;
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

/// [`normalize_coord`] of an f64 cloud, as NumPy computes it on a float64 array: the
/// centroid is still f32 (`np.mean(…, dtype=float32)`: the f32 casts of the points summed
/// as for an f32 cloud), and so is the radius (`np.sqrt(…, dtype=float32)` of the f64 sums of
/// squares); the centred points and their quotient by the f32 divisor stay f64, so the
/// normalised cloud keeps what f32 would lose of a cloud far from the origin (georeferenced
/// scans). Same `NormMeta` and errors as [`normalize_coord`].
///
/// # Errors
/// As [`normalize_coord`].
pub fn normalize_coord_f64(points: &[[f64; 3]]) -> Result<(Vec<[f64; 3]>, NormMeta)> {
    check_cloud(points.iter().copied())?;
    let mut sum = [0f32; 3];
    for p in points {
        for axis in 0..3 {
            sum[axis] += p[axis] as f32;
        }
    }
    let n = points.len() as f32;
    let centroid = sum.map(|s| s / n);
    let c = centroid.map(f64::from);
    let centred: Vec<[f64; 3]> = points
        .iter()
        .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
        .collect();
    let length = centred
        .iter()
        .map(|d| math::sqrtf((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f32))
        .fold(0f32, f32::max);
    let divisor = f64::from((f64::from(length) + NORMALIZE_EPS) as f32);
    let normalized = centred.iter().map(|d| d.map(|x| x / divisor)).collect();
    Ok((normalized, NormMeta { centroid, length }))
}

/// [`denormalize`] in f64 arithmetic, for a cloud normalised by [`normalize_coord_f64`]:
/// `f64(p_n)·length + centroid`, so that a match far from the origin is not rounded to the
/// f32 spacing there (3 cm at 500 km).
pub fn denormalize_f64(points: &[[f32; 3]], meta: &NormMeta) -> Vec<[f64; 3]> {
    let (length, centroid) = (f64::from(meta.length), meta.centroid.map(f64::from));
    points
        .iter()
        .map(|p| core::array::from_fn(|axis| f64::from(p[axis]) * length + centroid[axis]))
        .collect()
}

/// The input rules of both normalisations: at least one point, every coordinate finite and
/// within ±[`MAX_COORDINATE`] (the first offender named).
fn check_cloud(points: impl Iterator<Item = [f64; 3]> + Clone) -> Result<()> {
    let mut n = 0;
    for (index, p) in points.clone().enumerate() {
        n += 1;
        if p.iter().any(|x| !x.is_finite()) {
            return Err(GeometryError::NonFinite {
                input: "points",
                index,
            });
        }
    }
    if n == 0 {
        return Err(GeometryError::TooFewCorrespondences { needed: 1, got: 0 });
    }
    let too_large = points.enumerate().find_map(|(i, p)| {
        p.into_iter()
            .find(|v| v.abs() > MAX_COORDINATE)
            .map(|v| (i, v))
    });
    match too_large {
        Some((index, value)) => Err(GeometryError::CoordinateTooLarge {
            input: "points",
            index,
            value,
            bound: MAX_COORDINATE,
        }),
        None => Ok(()),
    }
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
    fn an_f64_cloud_far_from_the_origin_keeps_its_shape() {
        // A 10 m scan 500 km out: f32 spacing there is 3 cm, f64's far below a micron.
        let base = [500_000.0, 4_000_000.0, 120.0];
        let pts: Vec<[f64; 3]> = (0..50)
            .map(|i| {
                let t = f64::from(i) * 0.2;
                [
                    base[0] + t,
                    base[1] + 0.013 * t * t,
                    base[2] + 0.5 * t.sin(),
                ]
            })
            .collect();
        let (norm, meta) = normalize_coord_f64(&pts).unwrap();
        let narrow: Vec<[f32; 3]> = norm.iter().map(|p| p.map(|v| v as f32)).collect();
        let back = denormalize_f64(&narrow, &meta);
        for (a, b) in back.iter().zip(&pts) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-5, "{a:?} vs {b:?}");
            }
        }
        // The f32 path loses the shape: points 0.2 m apart collapse onto the 3 cm lattice
        // (x's ulp is 0.03125 m at 500 km, y's 0.25 m at 4000 km).
        let (n32, meta32) =
            normalize_coord(&pts.iter().map(|p| p.map(|v| v as f32)).collect::<Vec<_>>()).unwrap();
        let worst32 = denormalize(&n32, &meta32)
            .iter()
            .zip(&pts)
            .map(|(a, b)| {
                (0..3)
                    .map(|k| (f64::from(a[k]) - b[k]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        assert!(worst32 > 0.01, "{worst32}");
        assert_eq!(meta.centroid, meta32.centroid);
        // Still the official f32 centroid and radius.
        assert!(meta.length > 4.9 && meta.length < 5.2, "{}", meta.length);
    }

    #[test]
    fn an_f64_cloud_of_f32_values_normalises_as_the_f32_cloud_up_to_the_last_f32_bit() {
        let pts = [
            [1.0f32, 2.0, 3.0],
            [3.5, 2.25, 3.0],
            [2.0, 4.0, 3.125],
            [2.0, 0.0, 3.0],
        ];
        let wide: Vec<[f64; 3]> = pts.iter().map(|p| p.map(f64::from)).collect();
        let (n32, m32) = normalize_coord(&pts).unwrap();
        let (n64, m64) = normalize_coord_f64(&wide).unwrap();
        assert_eq!(m32, m64);
        for (a, b) in n32.iter().zip(&n64) {
            for k in 0..3 {
                assert!((f64::from(a[k]) - b[k]).abs() <= 1e-7, "{a:?} vs {b:?}");
            }
        }
        assert!(normalize_coord_f64(&[[f64::NAN, 0.0, 0.0]]).is_err());
        assert!(normalize_coord_f64(&[[1e19, 0.0, 0.0]]).is_err());
        assert!(normalize_coord_f64(&[]).is_err());
    }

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
