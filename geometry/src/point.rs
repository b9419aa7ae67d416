//! Input point types: the solvers accept f32 or f64 arrays and glam vectors alike.

use alloc::vec::Vec;
use glam::{DVec2, DVec3, Vec2, Vec3};

use crate::error::{GeometryError, Result};

/// A 3-D point or vector the solvers can read (converted to f64 on entry).
pub trait Point3: Copy {
    /// The point in f64.
    fn to_dvec3(self) -> DVec3;
}

/// A 2-D point (pixel or normalised image coordinate) the solvers can read.
pub trait Point2: Copy {
    /// The point in f64.
    fn to_dvec2(self) -> DVec2;
}

impl Point3 for [f64; 3] {
    fn to_dvec3(self) -> DVec3 {
        DVec3::from_array(self)
    }
}
impl Point3 for [f32; 3] {
    fn to_dvec3(self) -> DVec3 {
        DVec3::new(f64::from(self[0]), f64::from(self[1]), f64::from(self[2]))
    }
}
impl Point3 for DVec3 {
    fn to_dvec3(self) -> DVec3 {
        self
    }
}
impl Point3 for Vec3 {
    fn to_dvec3(self) -> DVec3 {
        self.as_dvec3()
    }
}
impl Point2 for [f64; 2] {
    fn to_dvec2(self) -> DVec2 {
        DVec2::from_array(self)
    }
}
impl Point2 for [f32; 2] {
    fn to_dvec2(self) -> DVec2 {
        DVec2::new(f64::from(self[0]), f64::from(self[1]))
    }
}
impl Point2 for DVec2 {
    fn to_dvec2(self) -> DVec2 {
        self
    }
}
impl Point2 for Vec2 {
    fn to_dvec2(self) -> DVec2 {
        self.as_dvec2()
    }
}

/// Converts to f64, rejecting NaN and infinities with the input's name and the index.
pub(crate) fn finite3<P: Point3>(points: &[P], input: &'static str) -> Result<Vec<DVec3>> {
    points
        .iter()
        .enumerate()
        .map(|(index, p)| {
            let v = p.to_dvec3();
            if v.is_finite() {
                Ok(v)
            } else {
                Err(GeometryError::NonFinite { input, index })
            }
        })
        .collect()
}

/// 2-D twin of [`finite3`].
pub(crate) fn finite2<P: Point2>(points: &[P], input: &'static str) -> Result<Vec<DVec2>> {
    points
        .iter()
        .enumerate()
        .map(|(index, p)| {
            let v = p.to_dvec2();
            if v.is_finite() {
                Ok(v)
            } else {
                Err(GeometryError::NonFinite { input, index })
            }
        })
        .collect()
}

/// Two paired 2-D inputs as the planar solvers take them, each named `(name, points)`: the
/// same length, at least `needed` pairs, finite, and each spread out (not all on one point
/// or one line), checked in that order.
pub(crate) fn planar_pairs<P: Point2>(
    (name1, points1): (&'static str, &[P]),
    (name2, points2): (&'static str, &[P]),
    needed: usize,
) -> Result<(Vec<DVec2>, Vec<DVec2>)> {
    check_pairs(name1, points1.len(), name2, points2.len(), needed)?;
    let p1 = finite2(points1, name1)?;
    let p2 = finite2(points2, name2)?;
    crate::degeneracy::check_spread2(&p1, name1)?;
    crate::degeneracy::check_spread2(&p2, name2)?;
    Ok((p1, p2))
}

/// Checks that two paired inputs have the same length and at least `needed` elements.
pub(crate) fn check_pairs(
    left: &'static str,
    left_len: usize,
    right: &'static str,
    right_len: usize,
    needed: usize,
) -> Result<()> {
    if left_len != right_len {
        return Err(GeometryError::LengthMismatch {
            left,
            left_len,
            right,
            right_len,
        });
    }
    if left_len < needed {
        return Err(GeometryError::TooFewCorrespondences {
            needed,
            got: left_len,
        });
    }
    Ok(())
}
