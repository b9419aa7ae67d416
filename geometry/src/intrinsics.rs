//! Pinhole camera intrinsics, and the one parser of their `fx,fy,cx,cy` text.

use core::str::FromStr;

use glam::{DVec2, DVec3};

use crate::error::{GeometryError, Result};
use crate::math::is_positive;

/// A pinhole camera without skew or distortion: `u = fx·x/z + cx`, `v = fy·y/z + cy`, pixels
/// as `(x, y)` = (column, row), the convention of the official benchmarks and OpenCV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x, in pixels.
    pub fx: f64,
    /// Focal length along y, in pixels.
    pub fy: f64,
    /// Principal point x, in pixels.
    pub cx: f64,
    /// Principal point y, in pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// Intrinsics from the four parameters.
    ///
    /// # Errors
    /// [`GeometryError::InvalidParameter`] if a value is not finite or a focal length is not
    /// positive.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self> {
        let k = Self { fx, fy, cx, cy };
        k.validate()?;
        Ok(k)
    }

    /// Reads a row-major 3×3 `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`; the skew and the
    /// last row are ignored.
    ///
    /// # Errors
    /// As [`Intrinsics::new`].
    pub fn from_matrix(k: &[[f64; 3]; 3]) -> Result<Self> {
        Self::new(k[0][0], k[1][1], k[0][2], k[1][2])
    }

    /// Checks the parameters (the fields are public, so solvers call this on entry).
    ///
    /// # Errors
    /// As [`Intrinsics::new`].
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("fx", self.fx),
            ("fy", self.fy),
            ("cx", self.cx),
            ("cy", self.cy),
        ] {
            if !value.is_finite() {
                return Err(GeometryError::InvalidParameter { name, value });
            }
        }
        for (name, value) in [("fx", self.fx), ("fy", self.fy)] {
            if !is_positive(value) {
                return Err(GeometryError::InvalidParameter { name, value });
            }
        }
        Ok(())
    }

    /// Projects a camera-frame point to pixels; `None` if it is not in front of the camera.
    pub fn project(&self, p_cam: DVec3) -> Option<DVec2> {
        if !is_positive(p_cam.z) {
            return None;
        }
        Some(DVec2::new(
            self.fx * p_cam.x / p_cam.z + self.cx,
            self.fy * p_cam.y / p_cam.z + self.cy,
        ))
    }

    /// Pixel → normalised image coordinates `K⁻¹·(u, v, 1)` (the `z = 1` plane).
    pub fn normalize(&self, pixel: DVec2) -> DVec2 {
        DVec2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy)
    }

    /// Normalised image coordinates → pixel.
    pub fn denormalize(&self, xy: DVec2) -> DVec2 {
        DVec2::new(xy.x * self.fx + self.cx, xy.y * self.fy + self.cy)
    }

    /// The unit bearing vector of a pixel's ray.
    pub fn bearing(&self, pixel: DVec2) -> DVec3 {
        self.normalize(pixel).extend(1.0).normalize()
    }

    /// The mean focal length `(fx + fy)/2`.
    pub fn mean_focal(&self) -> f64 {
        0.5 * (self.fx + self.fy)
    }
}

/// The four parameters' names, in the order `fx,fy,cx,cy` text gives them.
const NAMES: [&str; 4] = ["fx", "fy", "cx", "cy"];

impl FromStr for Intrinsics {
    type Err = GeometryError;

    /// `fx,fy,cx,cy`: four comma-separated numbers (spaces around each allowed), checked as
    /// [`Intrinsics::new`] checks them.
    ///
    /// # Errors
    /// [`GeometryError::IntrinsicsText`] for another field count or a field that is not a
    /// number; [`GeometryError::InvalidParameter`] as [`Intrinsics::new`].
    fn from_str(text: &str) -> Result<Self> {
        let fields = text.split(',').count();
        let mut values = [0.0; 4];
        if fields != values.len() {
            return Err(GeometryError::IntrinsicsText {
                fields,
                not_a_number: None,
            });
        }
        for ((value, field), name) in values.iter_mut().zip(text.split(',')).zip(NAMES) {
            *value = field
                .trim()
                .parse()
                .map_err(|_| GeometryError::IntrinsicsText {
                    fields,
                    not_a_number: Some(name),
                })?;
        }
        let [fx, fy, cx, cy] = values;
        Self::new(fx, fy, cx, cy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_and_normalize_are_inverse() {
        let k = Intrinsics::new(500.0, 480.0, 320.0, 240.0).expect("valid");
        let p = DVec3::new(0.3, -0.2, 2.0);
        let px = k.project(p).expect("in front");
        assert!((px - DVec2::new(395.0, 192.0)).length() < 1e-12);
        let n = k.normalize(px);
        assert!((n - DVec2::new(0.15, -0.1)).length() < 1e-12);
        assert!((k.denormalize(n) - px).length() < 1e-12);
        assert!(k.bearing(px).cross(p).length() < 1e-12);
        assert_eq!(k.project(DVec3::new(0.0, 0.0, -1.0)), None);
    }

    #[test]
    fn parses_fx_fy_cx_cy_and_names_what_is_wrong() {
        let k: Intrinsics = " 500, 480 ,320,240.5".parse().expect("four numbers");
        assert_eq!(
            k,
            Intrinsics::new(500.0, 480.0, 320.0, 240.5).expect("valid")
        );
        for (text, fields) in [("500,480,320", 3), ("1,2,3,4,5", 5), ("", 1)] {
            assert_eq!(
                text.parse::<Intrinsics>(),
                Err(GeometryError::IntrinsicsText {
                    fields,
                    not_a_number: None
                }),
                "{text:?}"
            );
        }
        assert_eq!(
            "500,480,x,240".parse::<Intrinsics>(),
            Err(GeometryError::IntrinsicsText {
                fields: 4,
                not_a_number: Some("cx")
            })
        );
        assert!(matches!(
            "-1,480,320,240".parse::<Intrinsics>(),
            Err(GeometryError::InvalidParameter { name: "fx", .. })
        ));
    }

    #[test]
    fn rejects_bad_focal_lengths() {
        assert!(matches!(
            Intrinsics::new(0.0, 1.0, 0.0, 0.0),
            Err(GeometryError::InvalidParameter { name: "fx", .. })
        ));
        assert!(matches!(
            Intrinsics::new(1.0, f64::NAN, 0.0, 0.0),
            Err(GeometryError::InvalidParameter { name: "fy", .. })
        ));
    }
}
