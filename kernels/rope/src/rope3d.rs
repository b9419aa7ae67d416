//! RoPE3D (spec §7.3): base 10000, float `(x, y, z)` positions, interleaved pairs in an
//! x block, a y block and a z block, the whole truncated to the head dimension.

use core::ops::Range;

use alloc::vec::Vec;

use unicorrn_tensor::{Par, TensorError};

use crate::plan::{self, PairPlan};
use crate::table::{RopeLayout, RopeTable};

/// The 3D RoPE for an even head dimension `d` (PTv3 `d = 16`, fusion `d = 48`, decoder
/// `d = 256`).
///
/// * `a = ceil(d/3)` (the reference pads `d` up to a multiple of 3); each axis has the
///   `ceil(a/2)` frequencies `φ_j = exp(2j · (−ln 10000 / a))`, float32.
/// * Angle blocks `[x | y | z]` of `2·ceil(a/2)` dims each, pairs `(2i, 2i+1)`
///   ([`RopeLayout::Interleaved`]), **truncated to the first `d` dims**: for `d = 16` the z
///   block keeps 2 of 3 frequencies, for `d = 256` 42 of 43, for `d = 8` none (z is
///   ignored). [`axis_dims`](Self::axis_dims) tells which dims each axis turns.
#[derive(Clone, Debug, PartialEq)]
pub struct Rope3d {
    freq: Vec<f32>,
    plan: PairPlan,
}

impl Rope3d {
    /// The RoPE for heads of `head_dim` values.
    ///
    /// # Errors
    /// [`TensorError::Invalid`] for `head_dim == 0`; [`TensorError::NotMultiple`] when it
    /// is odd.
    pub fn new(head_dim: usize) -> Result<Self, TensorError> {
        plan::check_head_dim(head_dim, 2)?;
        let freq = plan::exp_frequencies(head_dim.div_ceil(3))?;
        let per_axis = freq.len();
        // 3 · per_axis pairs cover at least d/2, so the axis index stays below 3.
        let plan = PairPlan::new(head_dim, RopeLayout::Interleaved, |i| {
            (i / per_axis, freq[i % per_axis])
        })?;
        Ok(Self { freq, plan })
    }

    /// The head dimension `d`.
    pub fn head_dim(&self) -> usize {
        self.plan.head_dim
    }

    /// The `ceil(ceil(d/3)/2)` frequencies `φ_j` of a full axis block.
    pub fn frequencies(&self) -> &[f32] {
        &self.freq
    }

    /// The dims of a head turned by x, y and z (an empty range for an axis the truncation
    /// removed).
    pub fn axis_dims(&self) -> [Range<usize>; 3] {
        let d = self.plan.head_dim;
        let block = 2 * self.freq.len();
        [0, 1, 2].map(|axis| (axis * block).min(d)..((axis + 1) * block).min(d))
    }

    /// The cos/sin table of `positions`, one `(x, y, z)` per token.
    ///
    /// # Errors
    /// [`TensorError::NonFinite`] (`"positions"`, flat index `3·token + axis`) for a NaN or
    /// infinite coordinate; [`TensorError::Overflow`] when the table would not fit in memory.
    pub fn table(&self, positions: &[[f32; 3]], par: Par) -> Result<RopeTable, TensorError> {
        self.plan.table(positions, par)
    }

    /// The table of integer grid coordinates (the PTv3 blocks and the fusion's point
    /// self-attention), converted to float32 as the reference's `long · float` product does.
    ///
    /// # Errors
    /// [`TensorError::Overflow`] when the table would not fit in memory.
    pub fn table_from_grid(
        &self,
        grid_coord: &[[i32; 3]],
        par: Par,
    ) -> Result<RopeTable, TensorError> {
        let mut float = plan::try_vec(grid_coord.len())?;
        float.extend(grid_coord.iter().map(|c| c.map(|v| v as f32)));
        self.plan.table(&float, par)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{Pair, assert_pairs};

    const X: usize = 0;
    const Y: usize = 1;
    const Z: usize = 2;

    /// Pairs of consecutive blocks of `per_axis` pairs, x then y then z, cut at `d/2`.
    fn spec_pairs(d: usize, freqs: &[f64]) -> alloc::vec::Vec<Pair> {
        let mut pairs = alloc::vec::Vec::new();
        for axis in [X, Y, Z] {
            for (j, &freq) in freqs.iter().enumerate() {
                let first = 2 * (axis * freqs.len() + j);
                if first < d {
                    pairs.push(Pair {
                        first,
                        second: first + 1,
                        axis,
                        freq,
                    });
                }
            }
        }
        pairs
    }

    #[test]
    fn d16_z_keeps_two_frequencies() {
        // §7.3: P = 18, a = 6, φ = {1, 10000^(−1/3), 10000^(−2/3)};
        // x dims 0–5, y 6–11, z 12–15.
        let rope = Rope3d::new(16).unwrap();
        assert_eq!(rope.axis_dims(), [0..6, 6..12, 12..16]);
        let phi = [1.0, 10000f64.powf(-1.0 / 3.0), 10000f64.powf(-2.0 / 3.0)];
        let pairs = [
            Pair::new(0, 1, X, phi[0]),
            Pair::new(2, 3, X, phi[1]),
            Pair::new(4, 5, X, phi[2]),
            Pair::new(6, 7, Y, phi[0]),
            Pair::new(8, 9, Y, phi[1]),
            Pair::new(10, 11, Y, phi[2]),
            Pair::new(12, 13, Z, phi[0]),
            Pair::new(14, 15, Z, phi[1]),
        ];
        let table = rope.table(&[[1.5, -2.0, 3.25]], Par::Seq).unwrap();
        assert_pairs(&table, 0, &[1.5, -2.0, 3.25], &pairs);
        let grid = rope.table_from_grid(&[[4, -7, 12]], Par::Seq).unwrap();
        assert_pairs(&grid, 0, &[4.0, -7.0, 12.0], &pairs);
    }

    #[test]
    fn d8_leaves_z_out() {
        // P = 9, a = 3, φ = {1, 10000^(−2/3)}, blocks of 4: x 0–3, y 4–7, no z.
        let rope = Rope3d::new(8).unwrap();
        assert_eq!(rope.axis_dims(), [0..4, 4..8, 8..8]);
        let pairs = [
            Pair::new(0, 1, X, 1.0),
            Pair::new(2, 3, X, 10000f64.powf(-2.0 / 3.0)),
            Pair::new(4, 5, Y, 1.0),
            Pair::new(6, 7, Y, 10000f64.powf(-2.0 / 3.0)),
        ];
        let table = rope.table(&[[0.5, 2.0, 9.0]], Par::Seq).unwrap();
        assert_pairs(&table, 0, &[0.5, 2.0, 9.0], &pairs);
    }

    #[test]
    fn d12_and_d48_are_not_truncated_and_d256_z_keeps_42() {
        for (d, a, dims) in [
            (12, 4, [0..4, 4..8, 8..12]),
            (48, 16, [0..16, 16..32, 32..48]),
            (256, 86, [0..86, 86..172, 172..256]),
        ] {
            let rope = Rope3d::new(d).unwrap();
            assert_eq!(rope.axis_dims(), dims, "d = {d}");
            let freqs: alloc::vec::Vec<f64> = (0..a)
                .step_by(2)
                .map(|k| 10000f64.powf(-(k as f64) / a as f64))
                .collect();
            let pos = [0.37, -0.81, 0.55];
            let table = rope.table(&[pos.map(|v| v as f32)], Par::Seq).unwrap();
            let pairs = spec_pairs(d, &freqs);
            let z_pairs = pairs.iter().filter(|p| p.axis == Z).count();
            assert_eq!(z_pairs, (dims[2].end - dims[2].start) / 2);
            assert_pairs(&table, 0, &pos.map(|v| f64::from(v as f32)), &pairs);
        }
        assert_eq!(Rope3d::new(256).unwrap().axis_dims()[2].len() / 2, 42);
    }

    #[test]
    fn bad_inputs_are_named() {
        assert!(matches!(
            Rope3d::new(7),
            Err(TensorError::NotMultiple {
                of: 2,
                actual: 7,
                ..
            })
        ));
        assert!(matches!(Rope3d::new(0), Err(TensorError::Invalid { .. })));
        let rope = Rope3d::new(2).unwrap();
        assert_eq!(rope.axis_dims(), [0..2, 2..2, 2..2]);
        assert_eq!(
            rope.table(&[[0.0; 3], [0.0, 1.0, f32::INFINITY]], Par::Seq)
                .unwrap_err(),
            TensorError::NonFinite {
                tensor: "positions",
                index: 5
            }
        );
    }
}
