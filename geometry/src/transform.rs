//! Rigid and similarity transforms, `p ↦ s·R·p + t`.

use glam::{DMat3, DVec3};

use crate::error::{GeometryError, Result};
use crate::linalg;

/// A rotation followed by a translation: `p ↦ R·p + t`.
///
/// Conventions used across the crate: for registration it maps `source` points onto
/// `target` points; for camera pose it maps world points into the camera frame
/// (`x_cam = R·X + t`, OpenCV's `solvePnP` convention); for two views it maps camera-1
/// coordinates to camera-2 coordinates (OpenCV's `recoverPose`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransform {
    /// The rotation `R` (orthonormal, det +1).
    pub rotation: DMat3,
    /// The translation `t`.
    pub translation: DVec3,
}

impl Default for RigidTransform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl RigidTransform {
    /// The identity transform.
    pub const IDENTITY: Self = Self {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// A transform from its parts (not checked for orthonormality).
    pub fn new(rotation: DMat3, translation: DVec3) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// `R·p + t`.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// The inverse transform `p ↦ Rᵀ·(p − t)`.
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// `self ∘ other`: apply `other` first.
    pub fn compose(&self, other: &Self) -> Self {
        Self {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// Row-major `R` (what a CSV writer or NumPy expects).
    pub fn rotation_rows(&self) -> [[f64; 3]; 3] {
        linalg::rows(&self.rotation)
    }

    /// The homogeneous 4×4 matrix `[[R, t], [0, 1]]`, row-major.
    pub fn to_matrix4(&self) -> [[f64; 4]; 4] {
        let r = self.rotation_rows();
        let t = self.translation;
        [
            [r[0][0], r[0][1], r[0][2], t.x],
            [r[1][0], r[1][1], r[1][2], t.y],
            [r[2][0], r[2][1], r[2][2], t.z],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// Reads a row-major homogeneous 4×4 matrix (the last row is ignored).
    ///
    /// # Errors
    /// [`GeometryError::NonFinite`] if an entry of the top 3×4 block is NaN or infinite.
    pub fn from_matrix4(m: &[[f64; 4]; 4]) -> Result<Self> {
        if let Some(index) = m[..3].iter().flatten().position(|x| !x.is_finite()) {
            return Err(GeometryError::NonFinite {
                input: "matrix4",
                index,
            });
        }
        let rows = [
            [m[0][0], m[0][1], m[0][2]],
            [m[1][0], m[1][1], m[1][2]],
            [m[2][0], m[2][1], m[2][2]],
        ];
        Ok(Self {
            rotation: linalg::from_rows(&rows),
            translation: DVec3::new(m[0][3], m[1][3], m[2][3]),
        })
    }
}

/// A similarity `p ↦ s·R·p + t` (Umeyama's estimate with scale).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// The scale `s > 0`.
    pub scale: f64,
    /// The rotation `R`.
    pub rotation: DMat3,
    /// The translation `t`.
    pub translation: DVec3,
}

impl Similarity {
    /// `s·R·p + t`.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.translation
    }

    /// The rigid part, dropping the scale.
    pub fn rigid(&self) -> RigidTransform {
        RigidTransform {
            rotation: self.rotation,
            translation: self.translation,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_and_compose_round_trip() {
        let t = RigidTransform::new(
            linalg::so3_exp(DVec3::new(0.2, -0.1, 0.4)),
            DVec3::new(1.0, -2.0, 0.5),
        );
        let p = DVec3::new(0.3, 0.7, -1.1);
        assert!((t.inverse().apply(t.apply(p)) - p).length() < 1e-12);
        let id = t.compose(&t.inverse());
        assert!((id.apply(p) - p).length() < 1e-12);
        let back = RigidTransform::from_matrix4(&t.to_matrix4()).expect("finite");
        assert!((back.apply(p) - t.apply(p)).length() < 1e-15);
        assert_eq!(t.rotation_rows()[0][1], t.rotation.y_axis.x);
    }

    #[test]
    fn from_matrix4_rejects_nan() {
        let mut m = RigidTransform::IDENTITY.to_matrix4();
        m[1][3] = f64::NAN;
        assert_eq!(
            RigidTransform::from_matrix4(&m),
            Err(GeometryError::NonFinite {
                input: "matrix4",
                index: 7
            })
        );
    }
}
