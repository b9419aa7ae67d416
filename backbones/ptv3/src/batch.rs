//! The encoder's input: a batch of point clouds, checked once at construction.

use alloc::vec::Vec;
use core::fmt;

use unicorrn_serialize::{MAX_DEPTH, OffsetsError};
use unicorrn_tensor::Mat;

/// Largest grid coordinate the 16-bit serialization depth can hold.
pub const MAX_GRID_COORDINATE: i32 = (1 << MAX_DEPTH) - 1;

/// Fewest points a cloud may have. A one-point cloud has nothing to attend to or convolve
/// with, and the official code's depth measurement breaks on it; we refuse it by name.
pub const MIN_POINTS_PER_CLOUD: usize = 2;

/// Why a [`PointBatch`] cannot be made.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum PointBatchError {
    /// The offsets list is empty: a batch needs at least one cloud.
    NoClouds,
    /// Coordinates, grid coordinates and features do not have one row per point.
    Length {
        /// `"grid"` or `"feat"`.
        tensor: &'static str,
        /// Points (rows of `coord`).
        expected: usize,
        /// Rows of the tensor.
        actual: usize,
    },
    /// The offsets go down between two clouds (`OffsetsError::Decreasing`) or do not end at
    /// the number of points (`OffsetsError::Total`).
    Offsets(OffsetsError),
    /// Two consecutive offsets are equal: this cloud is empty.
    EmptyCloud {
        /// The cloud.
        cloud: usize,
    },
    /// A cloud holds fewer than [`MIN_POINTS_PER_CLOUD`] points.
    TooFewPoints {
        /// The cloud.
        cloud: usize,
        /// Its number of points.
        points: usize,
    },
    /// A coordinate or feature is NaN or infinite.
    NonFinite {
        /// `"coord"` or `"feat"`.
        tensor: &'static str,
        /// The point.
        point: usize,
        /// The column.
        column: usize,
    },
    /// A grid coordinate is negative or above [`MAX_GRID_COORDINATE`] (depth > 16).
    GridOutOfRange {
        /// The point.
        point: usize,
        /// Axis 0, 1 or 2.
        axis: usize,
        /// The coordinate.
        value: i32,
    },
    /// More clouds than the serialization codes have batch bits for (`2^15 − 1`).
    TooManyClouds {
        /// Number of clouds.
        clouds: usize,
    },
}

impl fmt::Display for PointBatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoClouds => write!(f, "a point batch needs at least one cloud"),
            Self::Length {
                tensor,
                expected,
                actual,
            } => write!(
                f,
                "`{tensor}` has {actual} rows, expected one per point ({expected})"
            ),
            Self::Offsets(e) => e.fmt(f),
            Self::EmptyCloud { cloud } => write!(f, "cloud {cloud} is empty"),
            Self::TooFewPoints { cloud, points } => write!(
                f,
                "cloud {cloud} has {points} point(s), at least {MIN_POINTS_PER_CLOUD} are needed"
            ),
            Self::NonFinite {
                tensor,
                point,
                column,
            } => write!(
                f,
                "`{tensor}` of point {point}, column {column}, is not finite"
            ),
            Self::GridOutOfRange { point, axis, value } => write!(
                f,
                "grid coordinate {axis} of point {point} is {value}, outside 0..={MAX_GRID_COORDINATE}"
            ),
            Self::TooManyClouds { clouds } => write!(
                f,
                "{clouds} clouds do not fit in the serialization codes' batch bits"
            ),
        }
    }
}

impl core::error::Error for PointBatchError {}

/// A batch of point clouds as the PTv3 encoder takes it (the official `Point` at entry).
///
/// * `coord (N, 3)` f32: the (normalised) point positions; pooled levels average them.
/// * `grid (N, 3)` i32: voxel indices from the minimum (the official `grid_coord`, e.g.
///   `unicorrn_geometry::voxel_coords`), in `0..=65535`.
/// * `offsets (B)`: cumulative end index of every cloud, strictly increasing, ending at `N`.
/// * `feat (N, C_in)`: input features (the model uses the coordinates, `C_in = 3`).
///
/// Only [`PointBatch::new`] and [`PointBatch::from_points`] make one, so every batch the
/// encoder sees is valid.
#[derive(Clone, Debug, PartialEq)]
pub struct PointBatch {
    coord: Vec<[f32; 3]>,
    grid: Vec<[i32; 3]>,
    offsets: Vec<usize>,
    feat: Mat,
}

impl PointBatch {
    /// Checks and takes the four parts.
    ///
    /// # Errors
    /// [`PointBatchError`] naming the first rule broken: no clouds, row counts that differ,
    /// an empty or one-point cloud, offsets not ending at `N`, a non-finite coordinate or
    /// feature, a grid coordinate outside `0..=65535`, too many clouds.
    pub fn new(
        coord: Vec<[f32; 3]>,
        grid: Vec<[i32; 3]>,
        offsets: Vec<usize>,
        feat: Mat,
    ) -> Result<Self, PointBatchError> {
        let n = coord.len();
        if offsets.is_empty() {
            return Err(PointBatchError::NoClouds);
        }
        if offsets.len() >= 1 << 15 {
            return Err(PointBatchError::TooManyClouds {
                clouds: offsets.len(),
            });
        }
        for (tensor, rows) in [("grid", grid.len()), ("feat", feat.rows())] {
            if rows != n {
                return Err(PointBatchError::Length {
                    tensor,
                    expected: n,
                    actual: rows,
                });
            }
        }
        let mut start = 0;
        for (cloud, &end) in offsets.iter().enumerate() {
            if end < start {
                return Err(PointBatchError::Offsets(OffsetsError::Decreasing {
                    cloud,
                    offset: end,
                    previous: start,
                }));
            }
            if end == start {
                return Err(PointBatchError::EmptyCloud { cloud });
            }
            if end - start < MIN_POINTS_PER_CLOUD {
                return Err(PointBatchError::TooFewPoints {
                    cloud,
                    points: end - start,
                });
            }
            start = end;
        }
        if start != n {
            return Err(PointBatchError::Offsets(OffsetsError::Total {
                last: start,
                points: n,
            }));
        }
        check_finite("coord", coord.iter().map(|c| c.as_slice()))?;
        check_finite("feat", (0..n).map(|i| feat.row(i)))?;
        for (point, g) in grid.iter().enumerate() {
            if let Some(axis) = g
                .iter()
                .position(|&v| !(0..=MAX_GRID_COORDINATE).contains(&v))
            {
                return Err(PointBatchError::GridOutOfRange {
                    point,
                    axis,
                    value: g[axis],
                });
            }
        }
        Ok(Self {
            coord,
            grid,
            offsets,
            feat,
        })
    }

    /// The batch's clouds, each a batch of its own (the official offset format of a
    /// batch of `B` clouds, taken apart: the rows of cloud `b` are
    /// `offsets[b − 1]..offsets[b]`, its grid as given, computed per cloud as the official
    /// datasets do).
    pub fn clouds(&self) -> Vec<PointBatch> {
        let mut start = 0;
        self.offsets
            .iter()
            .map(|&end| {
                let rows = start..end;
                start = end;
                let n = rows.len();
                let feat_cols = self.feat.cols();
                let feat: Vec<f32> = rows
                    .clone()
                    .flat_map(|r| self.feat.row(r).to_vec())
                    .collect();
                // A valid batch's clouds are valid batches: non-empty, finite, in range.
                PointBatch {
                    coord: self.coord[rows.clone()].to_vec(),
                    grid: self.grid[rows].to_vec(),
                    offsets: alloc::vec![n],
                    feat: Mat::from_vec(feat, n, feat_cols)
                        .unwrap_or_else(|_| Mat::zeros(n, feat_cols)),
                }
            })
            .collect()
    }

    /// The model's input: the coordinates are also the features (`IN_CHANNELS = 3`).
    ///
    /// # Errors
    /// As [`PointBatch::new`].
    pub fn from_points(
        coord: Vec<[f32; 3]>,
        grid: Vec<[i32; 3]>,
        offsets: Vec<usize>,
    ) -> Result<Self, PointBatchError> {
        let flat: Vec<f32> = coord.iter().flatten().copied().collect();
        let feat = Mat::from_vec(flat, coord.len(), 3).map_err(|_| PointBatchError::Length {
            tensor: "feat",
            expected: coord.len(),
            actual: 0,
        })?;
        Self::new(coord, grid, offsets, feat)
    }

    /// A synthetic scan for benchmarks: `n` points uniform on a sphere of radius 0.59 m (a
    /// closed surface, like a scanned object), from a SplitMix64 stream started at
    /// `0x1234_5678_9abc_def0 ^ seed`, on the 2 cm grid with the official truncation toward
    /// zero and shifted to start at 0. 20 000 points occupy about 9 800 cells, the reference
    /// timing's input.
    ///
    /// # Errors
    /// As [`PointBatch::new`] (fewer than [`MIN_POINTS_PER_CLOUD`] points).
    #[cfg(feature = "std")]
    pub fn sphere(n: usize, seed: u64) -> Result<Self, PointBatchError> {
        let mut state = 0x1234_5678_9abc_def0u64 ^ seed;
        let mut uniform = move || {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let coord: Vec<[f32; 3]> = (0..n)
            .map(|_| {
                // Uniform on the sphere: z uniform in [-1, 1], longitude uniform.
                let z = 2.0 * uniform() - 1.0;
                let phi = 2.0 * core::f64::consts::PI * uniform();
                let rho = (1.0 - z * z).sqrt();
                [rho * phi.cos(), rho * phi.sin(), z].map(|v| (0.59 * v) as f32)
            })
            .collect();
        let cells: Vec<[i32; 3]> = coord
            .iter()
            .map(|p| p.map(|v| (f64::from(v) / 0.02).trunc() as i32))
            .collect();
        let min = cells.iter().fold([i32::MAX; 3], |m, c| {
            [m[0].min(c[0]), m[1].min(c[1]), m[2].min(c[2])]
        });
        let grid = cells
            .iter()
            .map(|c| [c[0] - min[0], c[1] - min[1], c[2] - min[2]])
            .collect();
        Self::from_points(coord, grid, alloc::vec![n])
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.coord.len()
    }

    /// Always false: a batch holds at least two points.
    pub fn is_empty(&self) -> bool {
        self.coord.is_empty()
    }

    /// Point positions.
    pub fn coord(&self) -> &[[f32; 3]] {
        &self.coord
    }

    /// Voxel indices.
    pub fn grid(&self) -> &[[i32; 3]] {
        &self.grid
    }

    /// Cumulative end index of every cloud.
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// Input features.
    pub fn feat(&self) -> &Mat {
        &self.feat
    }
}

fn check_finite<'a>(
    tensor: &'static str,
    rows: impl Iterator<Item = &'a [f32]>,
) -> Result<(), PointBatchError> {
    for (point, row) in rows.enumerate() {
        if let Some(column) = row.iter().position(|v| !v.is_finite()) {
            return Err(PointBatchError::NonFinite {
                tensor,
                point,
                column,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    fn pts(n: usize) -> (Vec<[f32; 3]>, Vec<[i32; 3]>) {
        let coord = (0..n).map(|i| [i as f32, 0.0, 0.0]).collect();
        let grid = (0..n).map(|i| [i as i32, 0, 0]).collect();
        (coord, grid)
    }

    #[test]
    fn bad_batches_are_named() {
        let (c, g) = pts(4);
        assert!(PointBatch::from_points(c.clone(), g.clone(), vec![2, 4]).is_ok());
        assert_eq!(
            PointBatch::from_points(c.clone(), g.clone(), vec![]),
            Err(PointBatchError::NoClouds)
        );
        assert_eq!(
            PointBatch::from_points(c.clone(), g.clone(), vec![2, 2, 4]),
            Err(PointBatchError::EmptyCloud { cloud: 1 })
        );
        assert_eq!(
            PointBatch::from_points(c.clone(), g.clone(), vec![0, 4]),
            Err(PointBatchError::EmptyCloud { cloud: 0 })
        );
        assert_eq!(
            PointBatch::from_points(c.clone(), g.clone(), vec![1, 4]),
            Err(PointBatchError::TooFewPoints {
                cloud: 0,
                points: 1
            })
        );
        assert_eq!(
            PointBatch::from_points(c.clone(), g.clone(), vec![3, 2, 4]),
            Err(PointBatchError::Offsets(OffsetsError::Decreasing {
                cloud: 1,
                offset: 2,
                previous: 3
            }))
        );
        assert_eq!(
            PointBatch::from_points(c.clone(), g.clone(), vec![3]),
            Err(PointBatchError::Offsets(OffsetsError::Total {
                last: 3,
                points: 4
            }))
        );
        assert_eq!(
            PointBatch::from_points(c.clone(), g[..3].to_vec(), vec![4]),
            Err(PointBatchError::Length {
                tensor: "grid",
                expected: 4,
                actual: 3
            })
        );
        let mut nan = c.clone();
        nan[2][1] = f32::NAN;
        assert_eq!(
            PointBatch::from_points(nan, g.clone(), vec![4]),
            Err(PointBatchError::NonFinite {
                tensor: "coord",
                point: 2,
                column: 1
            })
        );
        let mut deep = g.clone();
        deep[3][2] = 1 << 16;
        assert_eq!(
            PointBatch::from_points(c.clone(), deep, vec![4]),
            Err(PointBatchError::GridOutOfRange {
                point: 3,
                axis: 2,
                value: 1 << 16
            })
        );
        let mut neg = g;
        neg[0][0] = -1;
        assert!(matches!(
            PointBatch::from_points(c, neg, vec![4]),
            Err(PointBatchError::GridOutOfRange { point: 0, .. })
        ));
        let (c1, g1) = pts(1);
        assert!(matches!(
            PointBatch::from_points(c1, g1, vec![1]),
            Err(PointBatchError::TooFewPoints { .. })
        ));
    }
}
