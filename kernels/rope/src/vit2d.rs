//! RoPE2D of the CroCo ViT (spec §2.3): base 100, integer `(row, col)` patch indices, the
//! first half of a head turned by the row, the second half by the column.

use unicorrn_tensor::{Par, TensorError};

use crate::plan::{self, PairPlan};
use crate::table::{RopeLayout, RopeTable};

/// The ViT's 2D RoPE for head dimension `d` (a multiple of 4).
///
/// * Positions are integer `(row, col)` = `(y, x)` patch indices, **row first**.
/// * The head is cut into halves `[t_y | t_x]` of `d/2`; `t_y` is rotated by the row,
///   `t_x` by the column.
/// * Within a half, element `j` pairs with `j + d/4` ([`RopeLayout::HalfSplit`]) and turns
///   by `p · ω_j`, `ω_j = 1 / base^(2j / (d/2))`, `j < d/4`, all in float32.
#[derive(Clone, Debug, PartialEq)]
pub struct RopeVit2d {
    base: f32,
    plan: PairPlan,
}

impl RopeVit2d {
    /// The base of the official model (`RoPE100`).
    pub const DEFAULT_BASE: f32 = 100.0;

    /// The RoPE with base [`DEFAULT_BASE`](Self::DEFAULT_BASE).
    ///
    /// # Errors
    /// As [`with_base`](Self::with_base).
    pub fn new(head_dim: usize) -> Result<Self, TensorError> {
        Self::with_base(head_dim, Self::DEFAULT_BASE)
    }

    /// The RoPE with frequencies `base^(−2j/(d/2))`.
    ///
    /// # Errors
    /// [`TensorError::Invalid`] for `head_dim == 0` or a `base` that is not finite and at
    /// least 1; [`TensorError::NotMultiple`] when `head_dim` is not a multiple of 4.
    pub fn with_base(head_dim: usize, base: f32) -> Result<Self, TensorError> {
        plan::check_head_dim(head_dim, 4)?;
        // base ≥ 1 keeps every frequency in (0, 1], so angles of finite positions are finite.
        if !(base.is_finite() && base >= 1.0) {
            return Err(TensorError::Invalid {
                param: "base",
                requirement: "finite and at least 1",
            });
        }
        let quarter = head_dim / 4;
        let freq = plan::pow_frequencies(base, head_dim / 2)?;
        let plan = PairPlan::new(head_dim, RopeLayout::HalfSplit, |i| {
            (i / quarter, freq[i % quarter])
        })?;
        Ok(Self { base, plan })
    }

    /// The head dimension `d`.
    pub fn head_dim(&self) -> usize {
        self.plan.head_dim
    }

    /// The base of the frequencies.
    pub fn base(&self) -> f32 {
        self.base
    }

    /// The `d/4` frequencies `ω_j` of one half (both halves use the same).
    pub fn frequencies(&self) -> &[f32] {
        &self.plan.freq[..self.plan.head_dim / 4]
    }

    /// The cos/sin table of `positions`, one `(row, col)` per token.
    ///
    /// Indices are converted to float32 (exact below 2²⁴), as the reference's `arange` is.
    ///
    /// # Errors
    /// [`TensorError::Overflow`] when the table would not fit in memory.
    pub fn table(&self, positions: &[[u32; 2]], par: Par) -> Result<RopeTable, TensorError> {
        let mut float = plan::try_vec(positions.len())?;
        float.extend(positions.iter().map(|&[row, col]| [row as f32, col as f32]));
        self.plan.table(&float, par)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{Pair, assert_pairs};

    #[test]
    fn d8_pairs_j_with_j_plus_2_and_turns_the_first_half_by_the_row() {
        // §2.3 with d = 8: half 4, ω = 100^(−{0, 2}/4) = {1, 0.1}; element j pairs with
        // j + 2 inside each half; the first half follows the row, the second the column.
        let rope = RopeVit2d::new(8).unwrap();
        let table = rope.table(&[[0, 0], [3, 5]], Par::Seq).unwrap();
        let (row, col) = (0, 1);
        let pairs = [
            Pair::new(0, 2, row, 1.0),
            Pair::new(1, 3, row, 0.1),
            Pair::new(4, 6, col, 1.0),
            Pair::new(5, 7, col, 0.1),
        ];
        assert_pairs(&table, 1, &[3.0, 5.0], &pairs);
        assert_pairs(&table, 0, &[0.0, 0.0], &pairs);
    }

    #[test]
    fn d64_matches_the_spec_frequencies() {
        // ω_j = 100^(−j/16), j < 16; pair (j, j+16) in the row half, (32+j, 48+j) in the
        // column half.
        let rope = RopeVit2d::new(64).unwrap();
        let table = rope.table(&[[7, 2]], Par::Seq).unwrap();
        let mut pairs = alloc::vec::Vec::new();
        for j in 0..16 {
            let freq = 100f64.powf(-(j as f64) / 16.0);
            pairs.push(Pair {
                first: j,
                second: j + 16,
                axis: 0,
                freq,
            });
            pairs.push(Pair {
                first: 32 + j,
                second: 48 + j,
                axis: 1,
                freq,
            });
        }
        assert_pairs(&table, 0, &[7.0, 2.0], &pairs);
    }

    #[test]
    fn the_base_is_a_parameter() {
        let rope = RopeVit2d::with_base(8, 10000.0).unwrap();
        assert_eq!(rope.base(), 10000.0);
        let f = rope.frequencies();
        assert_eq!(f.len(), 2);
        assert_eq!(f[0], 1.0);
        assert!((f[1] - 0.01).abs() < 1e-9);
        assert_eq!(RopeVit2d::new(8).unwrap().base(), RopeVit2d::DEFAULT_BASE);
    }

    #[test]
    fn bad_parameters_are_named() {
        assert_eq!(
            RopeVit2d::new(6).unwrap_err(),
            TensorError::NotMultiple {
                tensor: "head",
                dim: "head dim",
                of: 4,
                actual: 6
            }
        );
        assert!(matches!(
            RopeVit2d::new(0),
            Err(TensorError::Invalid {
                param: "head_dim",
                ..
            })
        ));
        for base in [0.5, 0.0, -100.0, f32::NAN, f32::INFINITY] {
            assert!(matches!(
                RopeVit2d::with_base(8, base),
                Err(TensorError::Invalid { param: "base", .. })
            ));
        }
    }
}
