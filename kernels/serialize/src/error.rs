use alloc::string::String;
use core::fmt;

/// Why a point cloud cannot be serialized, or a serialization cannot be used as asked.
///
/// Every variant carries the numbers that broke the rule, so a caller several layers up can
/// tell which point, cloud or row was at fault.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum SerializeError {
    /// There are no points to serialize (the official code fails on `max()` of nothing).
    NoPoints,
    /// The list of curves (rows) is empty.
    NoCurves,
    /// The offsets list is empty: a batch needs at least one cloud.
    NoClouds,
    /// The offsets go down between two clouds or do not end at the number of points.
    Offsets(OffsetsError),
    /// A grid coordinate is negative (grid coordinates are voxel indices from the minimum).
    NegativeCoordinate {
        /// Index of the point.
        point: usize,
        /// Axis 0, 1 or 2 (x, y, z).
        axis: usize,
        /// The coordinate.
        value: i32,
    },
    /// The depth exceeds [`MAX_DEPTH`](crate::MAX_DEPTH) = 16 bits per axis (a grid
    /// coordinate of 65536 or more when the depth is measured from the grid).
    DepthTooLarge {
        /// The depth asked for or measured.
        depth: u32,
        /// The largest grid coordinate over all points and axes.
        max_coordinate: i32,
    },
    /// With an explicit depth, a grid coordinate does not fit in `depth` bits.
    CoordinateTooLarge {
        /// Index of the point.
        point: usize,
        /// Axis 0, 1 or 2 (x, y, z).
        axis: usize,
        /// The coordinate.
        value: i32,
        /// The depth it must fit in.
        depth: u32,
    },
    /// `3·depth + bit_length(clouds) > 63`: the batch bits would not fit above the curve
    /// code in an `int64` (the official assertion, with `clouds = len(offset)`).
    CodeOverflow {
        /// Bits per axis.
        depth: u32,
        /// Number of clouds in the batch.
        clouds: usize,
    },
    /// A row permutation has the wrong length.
    PermutationLength {
        /// Number of rows of the serialization.
        rows: usize,
        /// Length of the permutation.
        actual: usize,
    },
    /// A row permutation entry is out of range or repeats an earlier one.
    NotAPermutation {
        /// Position in the permutation.
        position: usize,
        /// The entry found there.
        value: usize,
        /// Number of rows of the serialization.
        rows: usize,
    },
    /// A grid handed to a pooling helper does not have one entry per parent point.
    GridLength {
        /// Points of the parent level.
        expected: usize,
        /// Entries in the grid.
        actual: usize,
    },
    /// A curve name is not one of `z`, `z-trans`, `hilbert`, `hilbert-trans`.
    UnknownCurve {
        /// The name that was given.
        name: String,
    },
}

impl fmt::Display for SerializeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoPoints => write!(f, "no points to serialize"),
            Self::NoCurves => write!(f, "no serialization curves given"),
            Self::NoClouds => write!(f, "offsets are empty: a batch needs at least one cloud"),
            Self::Offsets(e) => e.fmt(f),
            Self::NegativeCoordinate { point, axis, value } => {
                write!(
                    f,
                    "grid coordinate {axis} of point {point} is negative ({value})"
                )
            }
            Self::DepthTooLarge {
                depth,
                max_coordinate,
            } => write!(
                f,
                "serialization depth {depth} exceeds {} (max grid coordinate {max_coordinate})",
                crate::MAX_DEPTH
            ),
            Self::CoordinateTooLarge {
                point,
                axis,
                value,
                depth,
            } => write!(
                f,
                "grid coordinate {axis} of point {point} ({value}) does not fit in {depth} bits"
            ),
            Self::CodeOverflow { depth, clouds } => write!(
                f,
                "3·depth + bit_length(clouds) exceeds 63 bits (depth {depth}, {clouds} clouds)"
            ),
            Self::PermutationLength { rows, actual } => write!(
                f,
                "row permutation has {actual} entries but the serialization has {rows} rows"
            ),
            Self::NotAPermutation {
                position,
                value,
                rows,
            } => write!(
                f,
                "row permutation entry {position} is {value}: out of range 0..{rows} or repeated"
            ),
            Self::GridLength { expected, actual } => {
                write!(
                    f,
                    "grid has {actual} points, the parent level has {expected}"
                )
            }
            Self::UnknownCurve { name } => write!(
                f,
                "unknown curve {name:?} (expected z, z-trans, hilbert or hilbert-trans)"
            ),
        }
    }
}

impl core::error::Error for SerializeError {}

impl From<OffsetsError> for SerializeError {
    fn from(e: OffsetsError) -> Self {
        Self::Offsets(e)
    }
}

/// Why a non-empty list of cumulative end indices (PTv3's `offset`) cannot describe a batch
/// of points. Shared by every check of such a list, so that they name the same faults in the
/// same words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum OffsetsError {
    /// The cumulative end indices go down between two clouds.
    Decreasing {
        /// The cloud whose end index is smaller than its predecessor's.
        cloud: usize,
        /// Its end index.
        offset: usize,
        /// The end index of the cloud before it.
        previous: usize,
    },
    /// The last cumulative end index is not the number of points.
    Total {
        /// The last offset.
        last: usize,
        /// The number of points.
        points: usize,
    },
}

impl fmt::Display for OffsetsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Decreasing {
                cloud,
                offset,
                previous,
            } => write!(
                f,
                "offset of cloud {cloud} is {offset}, below the previous offset {previous}"
            ),
            Self::Total { last, points } => {
                write!(f, "last offset is {last} but there are {points} points")
            }
        }
    }
}

impl core::error::Error for OffsetsError {}
