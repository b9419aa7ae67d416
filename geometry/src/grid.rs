//! Voxel grid coordinates exactly as the official `GridSample` (spec §8.6, §10 item 20).

use alloc::vec::Vec;

use crate::error::{GeometryError, Result};
use crate::math::{self, is_positive};
use crate::point::Point3;

/// Integer grid coordinates of every point: `g = sign(p)·⌊|p| / voxel_size⌋` per axis
/// (truncation toward zero, so the cell around 0 is twice as wide), then the per-axis
/// minimum is subtracted so that every axis starts at 0.
///
/// One row per input point, in input order; points sharing a cell are *not* merged (the
/// official pre-processing keeps duplicates). The division runs in f64, as NumPy does for
/// `float32 / np.array(0.02)`.
///
/// # Errors
/// [`GeometryError::TooFewCorrespondences`] for no points; [`GeometryError::NonFinite`];
/// [`GeometryError::InvalidParameter`] if `voxel_size` is not finite and positive;
/// [`GeometryError::GridOverflow`] if a cell index (before or after the shift) does not fit
/// in an `i32`.
pub fn voxel_coords<P: Point3>(points: &[P], voxel_size: f64) -> Result<Vec<[i32; 3]>> {
    if !(voxel_size.is_finite() && is_positive(voxel_size)) {
        return Err(GeometryError::InvalidParameter {
            name: "voxel_size",
            value: voxel_size,
        });
    }
    if points.is_empty() {
        return Err(GeometryError::TooFewCorrespondences { needed: 1, got: 0 });
    }
    let mut cells = Vec::with_capacity(points.len());
    let mut min = [i64::MAX; 3];
    for (index, p) in points.iter().enumerate() {
        let p = p.to_dvec3().to_array();
        let mut cell = [0i64; 3];
        for axis in 0..3 {
            let x = p[axis];
            if !x.is_finite() {
                return Err(GeometryError::NonFinite {
                    input: "points",
                    index,
                });
            }
            let magnitude = math::floor(x.abs() / voxel_size);
            if magnitude > f64::from(i32::MAX) {
                return Err(GeometryError::GridOverflow { index });
            }
            // sign(-0.0)·0 and sign(0)·0 are both 0; the magnitude is a small integer here.
            let g = magnitude as i64;
            cell[axis] = if x < 0.0 { -g } else { g };
            min[axis] = min[axis].min(cell[axis]);
        }
        cells.push(cell);
    }
    cells
        .iter()
        .enumerate()
        .map(|(index, c)| {
            let mut out = [0i32; 3];
            for axis in 0..3 {
                out[axis] = i32::try_from(c[axis] - min[axis])
                    .map_err(|_| GeometryError::GridOverflow { index })?;
            }
            Ok(out)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncates_toward_zero_like_the_spec_example() {
        // Spec §10 item 20: x = −0.031 and −0.001 fall in cells −1 and 0 before the shift.
        let pts = [
            [-0.031f64, 0.0, 0.0],
            [-0.001, 0.0, 0.0],
            [0.041, 0.0, 0.0],
            [0.019, 0.0, 0.0],
        ];
        let g = voxel_coords(&pts, 0.02).expect("grid");
        // Before the shift: −1, 0, 2, 0; the minimum −1 is subtracted.
        assert_eq!(g.iter().map(|c| c[0]).collect::<Vec<_>>(), [0, 1, 3, 1]);
        assert!(g.iter().all(|c| c[1] == 0 && c[2] == 0));
    }

    #[test]
    fn keeps_duplicates_and_input_order() {
        let pts = [[0.5f32, 0.5, 0.5], [0.51, 0.5, 0.5], [0.0, 0.0, 0.0]];
        let g = voxel_coords(&pts, 0.1).expect("grid");
        assert_eq!(g, [[5, 5, 5], [5, 5, 5], [0, 0, 0]]);
    }

    #[test]
    fn named_errors() {
        let none: [[f64; 3]; 0] = [];
        assert!(matches!(
            voxel_coords(&none, 0.02),
            Err(GeometryError::TooFewCorrespondences { .. })
        ));
        for bad in [0.0, -0.02, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                voxel_coords(&[[0.0f64; 3]], bad),
                Err(GeometryError::InvalidParameter {
                    name: "voxel_size",
                    ..
                })
            ));
        }
        assert_eq!(
            voxel_coords(&[[0.0, 0.0, 0.0], [0.0, f64::NAN, 0.0]], 0.02),
            Err(GeometryError::NonFinite {
                input: "points",
                index: 1
            })
        );
        assert_eq!(
            voxel_coords(&[[1e300, 0.0, 0.0]], 1e-3),
            Err(GeometryError::GridOverflow { index: 0 })
        );
        // Each cell fits in i32 but the span after the shift does not.
        let wide = [[-2.0e9, 0.0, 0.0], [2.0e9, 0.0, 0.0]];
        assert_eq!(
            voxel_coords(&wide, 1.0),
            Err(GeometryError::GridOverflow { index: 1 })
        );
    }
}
