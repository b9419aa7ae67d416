//! The four space-filling curves PTv3 serializes a cloud along.

use core::fmt;
use core::str::FromStr;

use crate::error::SerializeError;
use crate::hilbert::hilbert3;
use crate::morton::morton3;

/// Largest depth (bits per axis) a serialization may use, as in PTv3 (48 bits of position).
pub const MAX_DEPTH: u32 = 16;

/// A space-filling curve through the voxel grid.
///
/// The `…Trans` variants run the same curve with x and y swapped (`grid_coord[:, [1, 0, 2]]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Curve {
    /// Morton order of `(x, y, z)`; official name `"z"`.
    Z,
    /// Morton order of `(y, x, z)`; official name `"z-trans"`.
    ZTrans,
    /// Hilbert order of `(x, y, z)`; official name `"hilbert"`.
    Hilbert,
    /// Hilbert order of `(y, x, z)`; official name `"hilbert-trans"`.
    HilbertTrans,
}

/// The curves of PTv3's encoder in their fixed order, `[z, z-trans, hilbert, hilbert-trans]`
/// (the wrapper's default, not taken from the config). Row `k` of a fresh serialization
/// follows `CURVES[k]` before any row shuffle.
pub const CURVES: [Curve; 4] = [Curve::Z, Curve::ZTrans, Curve::Hilbert, Curve::HilbertTrans];

impl Curve {
    /// The official name: `"z"`, `"z-trans"`, `"hilbert"` or `"hilbert-trans"`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Z => "z",
            Self::ZTrans => "z-trans",
            Self::Hilbert => "hilbert",
            Self::HilbertTrans => "hilbert-trans",
        }
    }

    /// The curve code of one voxel at a fixed `depth`, without batch bits: a number in
    /// `[0, 8^depth)`.
    ///
    /// Bits of `grid` above `depth` are ignored, as the official encoders mask them
    /// off; [`serialize`](crate::serialize) never lets that happen.
    ///
    /// # Errors
    /// [`SerializeError::DepthTooLarge`] if `depth > MAX_DEPTH` (reporting the largest of
    /// the three coordinates, saturated to `i32`).
    pub fn encode(self, grid: [u32; 3], depth: u32) -> Result<u64, SerializeError> {
        if depth > MAX_DEPTH {
            let max = grid.into_iter().max().unwrap_or(0);
            return Err(SerializeError::DepthTooLarge {
                depth,
                max_coordinate: i32::try_from(max).unwrap_or(i32::MAX),
            });
        }
        Ok(self.encode_within(grid, depth))
    }

    /// [`Curve::encode`] for a depth already known to be `≤ MAX_DEPTH`.
    #[inline]
    pub(crate) fn encode_within(self, grid: [u32; 3], depth: u32) -> u64 {
        let mask = (1u32 << depth) - 1;
        let [x, y, z] = grid.map(|v| v & mask);
        match self {
            Self::Z => morton3([x, y, z]),
            Self::ZTrans => morton3([y, x, z]),
            Self::Hilbert => hilbert3([x, y, z], depth),
            Self::HilbertTrans => hilbert3([y, x, z], depth),
        }
    }
}

impl fmt::Display for Curve {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Curve {
    type Err = SerializeError;

    /// Parses an official name (exact, case-sensitive, as PTv3's `assert order in {…}`).
    fn from_str(name: &str) -> Result<Self, Self::Err> {
        CURVES
            .into_iter()
            .find(|c| c.name() == name)
            .ok_or_else(|| SerializeError::UnknownCurve { name: name.into() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::string::ToString;

    /// Spec §3.2 item 4 (official `encode`, depth 3): `(x, y, z)` → codes for
    /// `[z, z-trans, hilbert, hilbert-trans]`.
    const VECTORS: [([u32; 3], [u64; 4]); 7] = [
        ([1, 0, 0], [4, 2, 1, 7]),
        ([0, 1, 0], [2, 4, 7, 1]),
        ([0, 0, 1], [1, 1, 3, 3]),
        ([1, 1, 1], [7, 7, 5, 5]),
        ([5, 3, 6], [350, 238, 400, 176]),
        ([7, 0, 2], [300, 154, 451, 213]),
        ([2, 7, 4], [242, 372, 163, 387]),
    ];

    #[test]
    fn official_test_vectors_at_depth_3() {
        for (grid, codes) in VECTORS {
            for (curve, want) in CURVES.into_iter().zip(codes) {
                assert_eq!(curve.encode(grid, 3), Ok(want), "{curve} {grid:?}");
            }
        }
    }

    #[test]
    fn official_test_vectors_with_batch_one() {
        // The same vectors with batch 1 in the bits above 3·depth = 9: code + 512.
        for (grid, codes) in VECTORS {
            let offsets = [0, 1]; // cloud 0 empty, the point is in cloud 1
            let s = crate::serialize_at_depth(&[grid.map(|v| v as i32)], &offsets, &CURVES, 3)
                .expect("valid input");
            for (row, want) in s.rows().iter().zip(codes) {
                assert_eq!(row.code(), &[want + 512], "{} {grid:?}", row.curve());
            }
        }
    }

    #[test]
    fn names_round_trip() {
        for c in CURVES {
            assert_eq!(c.to_string().parse::<Curve>(), Ok(c));
        }
        assert_eq!(
            "Z".parse::<Curve>(),
            Err(SerializeError::UnknownCurve { name: "Z".into() })
        );
    }

    #[test]
    fn depth_above_16_is_refused() {
        assert_eq!(Curve::Z.encode([0, 0, 0], 16), Ok(0));
        assert!(matches!(
            Curve::Hilbert.encode([1, 2, 3], 17),
            Err(SerializeError::DepthTooLarge {
                depth: 17,
                max_coordinate: 3
            })
        ));
    }

    #[test]
    fn depth_zero_codes_are_zero() {
        for c in CURVES {
            assert_eq!(c.encode([0, 0, 0], 0), Ok(0));
        }
    }
}
