//! Whole-set degeneracy checks that turn "no pose is determined" into a named error, and the
//! cheap per-sample tests RANSAC uses to skip hopeless minimal sets.

use glam::{DMat2, DMat3, DVec2, DVec3};

use crate::error::{GeometryError, Result};
use crate::linalg;

/// Spread below this fraction of the coordinates' magnitude (squared) counts as "all equal".
const COINCIDENT_REL: f64 = 1e-24;
/// Second principal variance below this fraction of the first counts as "on a line".
const COLLINEAR_REL: f64 = 1e-12;

/// Errors with [`GeometryError::CoincidentPoints`] or [`GeometryError::CollinearPoints`] when
/// the points (finite, non-empty) have no 2-D spread.
pub(crate) fn check_spread3(points: &[DVec3], input: &'static str) -> Result<()> {
    let n = points.len().max(1) as f64;
    let centroid = points.iter().copied().sum::<DVec3>() / n;
    let mut cov = DMat3::ZERO;
    let mut magnitude: f64 = 0.0;
    for p in points {
        let d = *p - centroid;
        cov += DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        magnitude = magnitude.max(p.length_squared());
    }
    let cov = cov / n;
    let Some((values, _)) = linalg::sym_eigen3(&cov) else {
        return Err(GeometryError::Decomposition {
            what: "covariance eigen-decomposition",
        });
    };
    if values.z <= COINCIDENT_REL * (1.0 + magnitude) {
        return Err(GeometryError::CoincidentPoints { input });
    }
    if values.y <= COLLINEAR_REL * values.z {
        return Err(GeometryError::CollinearPoints { input });
    }
    Ok(())
}

/// 2-D twin of [`check_spread3`].
pub(crate) fn check_spread2(points: &[DVec2], input: &'static str) -> Result<()> {
    let n = points.len().max(1) as f64;
    let centroid = points.iter().copied().sum::<DVec2>() / n;
    let mut cov = DMat2::ZERO;
    let mut magnitude: f64 = 0.0;
    for p in points {
        let d = *p - centroid;
        cov += DMat2::from_cols(d * d.x, d * d.y);
        magnitude = magnitude.max(p.length_squared());
    }
    let cov = cov / n;
    // Eigenvalues of a symmetric 2×2 in closed form.
    let (a, b, c) = (cov.x_axis.x, cov.y_axis.x, cov.y_axis.y);
    let mean = 0.5 * (a + c);
    let radius = crate::math::sqrt(0.25 * (a - c) * (a - c) + b * b);
    let (large, small) = (mean + radius, mean - radius);
    if large <= COINCIDENT_REL * (1.0 + magnitude) {
        return Err(GeometryError::CoincidentPoints { input });
    }
    if small <= COLLINEAR_REL * large {
        return Err(GeometryError::CollinearPoints { input });
    }
    Ok(())
}

/// True when three points are (nearly) collinear: `sin²` of the angle at `a` below 1e-12, or
/// two points equal.
pub(crate) fn collinear3(a: DVec3, b: DVec3, c: DVec3) -> bool {
    let (u, v) = (b - a, c - a);
    let area = u.cross(v).length_squared();
    area.is_nan() || area <= 1e-12 * u.length_squared() * v.length_squared()
}

/// 2-D twin of [`collinear3`].
pub(crate) fn collinear2(a: DVec2, b: DVec2, c: DVec2) -> bool {
    collinear3(a.extend(0.0), b.extend(0.0), c.extend(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec::Vec;

    #[test]
    fn classifies_spreads() {
        let same = [DVec3::new(1e3, 2.0, -3.0); 5];
        assert_eq!(
            check_spread3(&same, "p"),
            Err(GeometryError::CoincidentPoints { input: "p" })
        );
        let line: Vec<DVec3> = (0..6)
            .map(|i| DVec3::new(1.0, 2.0, 3.0) + DVec3::new(0.3, -0.2, 0.7) * i as f64)
            .collect();
        assert_eq!(
            check_spread3(&line, "p"),
            Err(GeometryError::CollinearPoints { input: "p" })
        );
        let plane = [DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::new(1.0, 1.0, 0.0)];
        assert_eq!(check_spread3(&plane, "p"), Ok(()));
        let line2: Vec<DVec2> = (0..6)
            .map(|i| DVec2::new(5.0, 1.0) + DVec2::new(2.0, 3.0) * i as f64)
            .collect();
        assert_eq!(
            check_spread2(&line2, "q"),
            Err(GeometryError::CollinearPoints { input: "q" })
        );
        assert_eq!(
            check_spread2(&[DVec2::ONE; 3], "q"),
            Err(GeometryError::CoincidentPoints { input: "q" })
        );
        assert_eq!(
            check_spread2(&[DVec2::ZERO, DVec2::X, DVec2::Y], "q"),
            Ok(())
        );
    }

    #[test]
    fn sample_collinearity() {
        assert!(collinear3(DVec3::ZERO, DVec3::X, DVec3::X * 2.0));
        assert!(collinear3(DVec3::ZERO, DVec3::ZERO, DVec3::Y));
        assert!(!collinear3(DVec3::ZERO, DVec3::X, DVec3::Y));
    }
}
