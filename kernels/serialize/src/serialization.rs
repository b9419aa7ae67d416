//! PTv3's `Point.serialization`: one code, order and inverse row per curve.

use alloc::vec;
use alloc::vec::Vec;

use crate::curve::{Curve, MAX_DEPTH};
use crate::error::SerializeError;
use crate::offsets::{check_offsets, clouds};
use crate::sort::{argsort_stable, inverse_permutation};

/// One row of a serialization: a curve and the point order it induces.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Row {
    pub(crate) curve: Curve,
    pub(crate) code: Vec<u64>,
    pub(crate) order: Vec<usize>,
    pub(crate) inverse: Vec<usize>,
}

impl Row {
    /// The curve this row follows.
    #[must_use]
    pub fn curve(&self) -> Curve {
        self.curve
    }

    /// `serialized_code[k]`: `(batch << 3·depth) | curve code` per point. Always below
    /// 2^63, so it converts losslessly to the official `int64`.
    #[must_use]
    pub fn code(&self) -> &[u64] {
        &self.code
    }

    /// `serialized_order[k]`: point indices by ascending code (ties by ascending index).
    #[must_use]
    pub fn order(&self) -> &[usize] {
        &self.order
    }

    /// `serialized_inverse[k]`: position of every point in [`Row::order`].
    #[must_use]
    pub fn inverse(&self) -> &[usize] {
        &self.inverse
    }

    /// A row from its codes: stable argsort and its inverse.
    pub(crate) fn from_code(curve: Curve, code: Vec<u64>) -> Self {
        let order = argsort_stable(&code);
        let inverse = inverse_permutation(&order);
        Self {
            curve,
            code,
            order,
            inverse,
        }
    }
}

/// A serialized batch of point clouds: per curve row the codes, the sorted order and its
/// inverse, plus the depth (bits per axis) and the batch's offsets.
///
/// Made by [`serialize`] (depth measured from the grid, as PTv3) or
/// [`serialize_at_depth`], coarsened by [`Serialization::pool`]. Rows are in the order the
/// curves were given until [`Serialization::permute_rows`] shuffles them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Serialization {
    pub(crate) depth: u32,
    pub(crate) offsets: Vec<usize>,
    pub(crate) rows: Vec<Row>,
}

/// Serializes a batch along `curves` the way PTv3's `Point.serialization` does, with the
/// depth measured from the grid: `depth = bit_length(max grid coordinate)`.
///
/// `grid` holds the voxel coordinates `(x, y, z)` of every point (the official `int32`
/// `grid_coord`), `offsets` the cumulative end index of every cloud. Row `k` of the result
/// follows `curves[k]`; pass [`CURVES`](crate::CURVES) for the encoder's four rows.
///
/// An all-zero grid has depth 0: every code is then its batch id. (The official Hilbert
/// encoder fails at depth 0; its Morton encoder gives the same codes as here.)
///
/// # Errors
/// [`SerializeError::NoCurves`], [`SerializeError::NoPoints`], the offset errors of
/// [`check_offsets`](crate::check_offsets), [`SerializeError::NegativeCoordinate`],
/// [`SerializeError::DepthTooLarge`] (a coordinate ≥ 65536) and
/// [`SerializeError::CodeOverflow`].
pub fn serialize(
    grid: &[[i32; 3]],
    offsets: &[usize],
    curves: &[Curve],
) -> Result<Serialization, SerializeError> {
    check_inputs(grid, offsets, curves)?;
    let depth = grid_depth(grid)?;
    build(grid, offsets, curves, depth)
}

/// [`serialize`] at a fixed `depth` (the official `depth=` argument).
///
/// # Errors
/// As [`serialize`], plus [`SerializeError::CoordinateTooLarge`] for a coordinate that does
/// not fit in `depth` bits (the official encoders would silently drop its high bits).
pub fn serialize_at_depth(
    grid: &[[i32; 3]],
    offsets: &[usize],
    curves: &[Curve],
    depth: u32,
) -> Result<Serialization, SerializeError> {
    check_inputs(grid, offsets, curves)?;
    let max_coordinate = max_coordinate(grid)?;
    if depth > MAX_DEPTH {
        return Err(SerializeError::DepthTooLarge {
            depth,
            max_coordinate,
        });
    }
    if let Some((point, axis, value)) = first_coordinate(grid, |v| v >> depth != 0) {
        return Err(SerializeError::CoordinateTooLarge {
            point,
            axis,
            value,
            depth,
        });
    }
    build(grid, offsets, curves, depth)
}

/// The serialization depth PTv3 measures: the bit length of the largest grid coordinate
/// over all points and axes.
///
/// # Errors
/// [`SerializeError::NoPoints`], [`SerializeError::NegativeCoordinate`] or
/// [`SerializeError::DepthTooLarge`].
pub fn grid_depth(grid: &[[i32; 3]]) -> Result<u32, SerializeError> {
    let max_coordinate = max_coordinate(grid)?;
    let depth = i32::BITS - max_coordinate.leading_zeros();
    if depth > MAX_DEPTH {
        return Err(SerializeError::DepthTooLarge {
            depth,
            max_coordinate,
        });
    }
    Ok(depth)
}

/// Largest coordinate of a non-empty grid without negative entries.
fn max_coordinate(grid: &[[i32; 3]]) -> Result<i32, SerializeError> {
    if let Some((point, axis, value)) = first_coordinate(grid, |v| v < 0) {
        return Err(SerializeError::NegativeCoordinate { point, axis, value });
    }
    grid.iter()
        .flatten()
        .copied()
        .max()
        .ok_or(SerializeError::NoPoints)
}

/// `(point, axis, value)` of the first coordinate for which `bad` holds.
fn first_coordinate(grid: &[[i32; 3]], bad: impl Fn(i32) -> bool) -> Option<(usize, usize, i32)> {
    grid.iter().enumerate().find_map(|(point, g)| {
        let axis = g.iter().position(|&v| bad(v))?;
        Some((point, axis, g[axis]))
    })
}

fn check_inputs(
    grid: &[[i32; 3]],
    offsets: &[usize],
    curves: &[Curve],
) -> Result<(), SerializeError> {
    if curves.is_empty() {
        return Err(SerializeError::NoCurves);
    }
    if grid.is_empty() {
        return Err(SerializeError::NoPoints);
    }
    check_offsets(offsets, grid.len())
}

/// Codes and orders of every row, for checked inputs and `depth ≤ MAX_DEPTH`.
fn build(
    grid: &[[i32; 3]],
    offsets: &[usize],
    curves: &[Curve],
    depth: u32,
) -> Result<Serialization, SerializeError> {
    check_code_bits(depth, offsets.len())?;
    let shift = 3 * depth;
    let rows = curves
        .iter()
        .map(|&curve| {
            let mut code = vec![0u64; grid.len()];
            for (batch, range) in clouds(offsets) {
                let high = (batch as u64) << shift;
                for (c, g) in code[range.clone()].iter_mut().zip(&grid[range]) {
                    // Non-negative (checked), so `unsigned_abs` is the value itself.
                    *c = high | curve.encode_within(g.map(i32::unsigned_abs), depth);
                }
            }
            Row::from_code(curve, code)
        })
        .collect();
    Ok(Serialization {
        depth,
        offsets: offsets.to_vec(),
        rows,
    })
}

/// The official `assert depth * 3 + len(offset).bit_length() <= 63`: batch ids (below
/// `clouds`) must fit above the curve code in a non-negative `int64`.
pub(crate) fn check_code_bits(depth: u32, clouds: usize) -> Result<(), SerializeError> {
    let batch_bits = usize::BITS - clouds.leading_zeros();
    if 3 * depth + batch_bits > 63 {
        return Err(SerializeError::CodeOverflow { depth, clouds });
    }
    Ok(())
}

impl Serialization {
    /// `serialized_depth`: bits per axis of the curve codes.
    #[must_use]
    pub fn depth(&self) -> u32 {
        self.depth
    }

    /// Number of points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.offsets.last().copied().unwrap_or(0)
    }

    /// Whether there are no points (never true for a serialization made by this crate).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Cumulative end index of every cloud.
    #[must_use]
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// Bytes of its codes, orders and inverses (what a cache of it holds).
    #[must_use]
    pub fn heap_bytes(&self) -> usize {
        let rows: usize = self
            .rows
            .iter()
            .map(|r| size_of_val(&*r.code) + size_of_val(&*r.order) + size_of_val(&*r.inverse))
            .sum();
        rows + size_of_val(&*self.offsets)
    }

    /// The cloud (batch) id of every point.
    #[must_use]
    pub fn batch(&self) -> Vec<usize> {
        let mut batch = Vec::with_capacity(self.len());
        for (b, range) in clouds(&self.offsets) {
            batch.extend(range.map(|_| b));
        }
        batch
    }

    /// The rows, one per curve. A PTv3 block `i` uses row `i % rows().len()`.
    #[must_use]
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// The curve of every row, in row order.
    pub fn curves(&self) -> impl ExactSizeIterator<Item = Curve> + '_ {
        self.rows.iter().map(Row::curve)
    }

    /// Reorders the rows: new row `r` is old row `perm[r]`, as `code[perm]` does with the
    /// official `torch.randperm` shuffle. The caller draws (or pins) the permutation.
    ///
    /// # Errors
    /// [`SerializeError::PermutationLength`] or [`SerializeError::NotAPermutation`]; the rows
    /// are left untouched then.
    pub fn permute_rows(&mut self, perm: &[usize]) -> Result<(), SerializeError> {
        let rows = self.rows.len();
        if perm.len() != rows {
            return Err(SerializeError::PermutationLength {
                rows,
                actual: perm.len(),
            });
        }
        let mut seen = vec![false; rows];
        for (position, &value) in perm.iter().enumerate() {
            match seen.get_mut(value) {
                Some(s) if !*s => *s = true,
                _ => {
                    return Err(SerializeError::NotAPermutation {
                        position,
                        value,
                        rows,
                    });
                }
            }
        }
        let mut old: Vec<Option<Row>> = core::mem::take(&mut self.rows)
            .into_iter()
            .map(Some)
            .collect();
        self.rows = perm
            .iter()
            .filter_map(|&r| old.get_mut(r).and_then(Option::take))
            .collect();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::CURVES;

    #[test]
    fn depth_is_the_bit_length_of_the_largest_coordinate() {
        // Spec §3.2 item 1: max grid coordinate 73 → depth 7.
        assert_eq!(grid_depth(&[[3, 73, 0], [1, 1, 1]]), Ok(7));
        assert_eq!(grid_depth(&[[0, 0, 0]]), Ok(0));
        assert_eq!(grid_depth(&[[65_535, 0, 0]]), Ok(16));
        assert_eq!(
            grid_depth(&[[0, 0, 65_536]]),
            Err(SerializeError::DepthTooLarge {
                depth: 17,
                max_coordinate: 65_536
            })
        );
    }

    #[test]
    fn all_zero_grid_codes_are_batch_ids() {
        let s = serialize(&[[0, 0, 0]; 3], &[1, 3], &CURVES).expect("valid");
        assert_eq!(s.depth(), 0);
        for row in s.rows() {
            assert_eq!(row.code(), &[0, 1, 1]);
            assert_eq!(row.order(), &[0, 1, 2]);
        }
    }

    #[test]
    fn errors_are_named() {
        let g = [[1, 2, 3], [4, -5, 6]];
        assert_eq!(
            serialize(&g, &[2], &CURVES),
            Err(SerializeError::NegativeCoordinate {
                point: 1,
                axis: 1,
                value: -5
            })
        );
        assert_eq!(serialize(&[], &[0], &CURVES), Err(SerializeError::NoPoints));
        assert_eq!(serialize(&g[..1], &[1], &[]), Err(SerializeError::NoCurves));
        assert_eq!(
            serialize_at_depth(&[[1, 8, 0]], &[1], &CURVES, 3),
            Err(SerializeError::CoordinateTooLarge {
                point: 0,
                axis: 1,
                value: 8,
                depth: 3
            })
        );
    }

    #[test]
    fn code_bits_follow_the_official_assertion() {
        // depth 16: 48 bits, so up to 2^15 - 1 clouds (bit_length 15).
        assert_eq!(check_code_bits(16, (1 << 15) - 1), Ok(()));
        assert_eq!(
            check_code_bits(16, 1 << 15),
            Err(SerializeError::CodeOverflow {
                depth: 16,
                clouds: 1 << 15
            })
        );
        let offsets = alloc::vec![1usize; 1 << 15];
        assert!(matches!(
            serialize(&[[65_535, 0, 0]], &offsets, &[Curve::Z]),
            Err(SerializeError::CodeOverflow { .. })
        ));
    }

    #[test]
    fn permute_rows_validates_and_reorders() {
        let mut s = serialize(&[[1, 2, 3], [3, 2, 1]], &[2], &CURVES).expect("valid");
        let before = s.clone();
        assert_eq!(
            s.permute_rows(&[0, 1, 2]),
            Err(SerializeError::PermutationLength { rows: 4, actual: 3 })
        );
        assert_eq!(
            s.permute_rows(&[0, 1, 1, 3]),
            Err(SerializeError::NotAPermutation {
                position: 2,
                value: 1,
                rows: 4
            })
        );
        assert_eq!(
            s.permute_rows(&[0, 1, 2, 4]),
            Err(SerializeError::NotAPermutation {
                position: 3,
                value: 4,
                rows: 4
            })
        );
        assert_eq!(s, before);
        s.permute_rows(&[2, 0, 3, 1]).expect("a permutation");
        let curves: Vec<Curve> = s.curves().collect();
        assert_eq!(
            curves,
            [Curve::Hilbert, Curve::Z, Curve::HilbertTrans, Curve::ZTrans]
        );
        assert_eq!(s.rows()[0], before.rows()[2]);
    }
}
