//! RoPE2D_Continuous (spec §7.2): base 10000, float `(x, y)` positions, interleaved pairs,
//! the first half of a head turned by x, the second half by y.

use unicorrn_tensor::{Par, TensorError};

use crate::plan::{self, PairPlan};
use crate::table::{RopeLayout, RopeTable};

/// The continuous 2D RoPE for head dimension `d` (a multiple of 4) of the feature fusion
/// (`d = 48`) and the decoder (`d = 256`).
///
/// * Positions are float `(x, y)`, **x first** (normalised coordinate maps).
/// * Pairs are `(2i, 2i+1)` ([`RopeLayout::Interleaved`]); pairs `i < d/4` (dims `0..d/2`)
///   turn by `x · ω_i`, pairs `d/4 + i` (dims `d/2..d`) by `y · ω_i`.
/// * `ω_i = exp(2i · (−ln 10000 / (d/2)))` in float32, `i < d/4`.
#[derive(Clone, Debug, PartialEq)]
pub struct RopeContinuous2d {
    plan: PairPlan,
}

impl RopeContinuous2d {
    /// The RoPE for heads of `head_dim` values.
    ///
    /// # Errors
    /// [`TensorError::Invalid`] for `head_dim == 0`; [`TensorError::NotMultiple`] when it
    /// is not a multiple of 4.
    pub fn new(head_dim: usize) -> Result<Self, TensorError> {
        plan::check_head_dim(head_dim, 4)?;
        let quarter = head_dim / 4;
        let freq = plan::exp_frequencies(head_dim / 2)?;
        let plan = PairPlan::new(head_dim, RopeLayout::Interleaved, |i| {
            (i / quarter, freq[i % quarter])
        })?;
        Ok(Self { plan })
    }

    /// The head dimension `d`.
    pub fn head_dim(&self) -> usize {
        self.plan.head_dim
    }

    /// The `d/4` frequencies `ω_i` of one axis (x and y use the same).
    pub fn frequencies(&self) -> &[f32] {
        &self.plan.freq[..self.plan.head_dim / 4]
    }

    /// The cos/sin table of `positions`, one `(x, y)` per token.
    ///
    /// # Errors
    /// [`TensorError::NonFinite`] (`"positions"`, flat index `2·token + axis`) for a NaN or
    /// infinite coordinate; [`TensorError::Overflow`] when the table would not fit in memory.
    pub fn table(&self, positions: &[[f32; 2]], par: Par) -> Result<RopeTable, TensorError> {
        self.plan.table(positions, par)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{Pair, assert_pairs};

    const X: usize = 0;
    const Y: usize = 1;

    #[test]
    fn d4_pairs_neighbours_and_turns_the_first_half_by_x() {
        // §7.2 with d = 4: half 2, one frequency ω_0 = 1; angles [x, x, y, y].
        let rope = RopeContinuous2d::new(4).unwrap();
        assert_eq!(rope.frequencies(), &[1.0]);
        let table = rope.table(&[[0.7, -1.9]], Par::Seq).unwrap();
        let pairs = [Pair::new(0, 1, X, 1.0), Pair::new(2, 3, Y, 1.0)];
        assert_pairs(&table, 0, &[0.7, -1.9], &pairs);
    }

    #[test]
    fn d8_duplicates_each_frequency_for_a_pair() {
        // half 4: ω = exp({0, 2}·(−ln 10000 / 4)) = {1, 0.01};
        // angles [x, x, 0.01x, 0.01x, y, y, 0.01y, 0.01y].
        let rope = RopeContinuous2d::new(8).unwrap();
        let table = rope.table(&[[2.5, 0.25], [-3.0, 4.0]], Par::Seq).unwrap();
        let pairs = [
            Pair::new(0, 1, X, 1.0),
            Pair::new(2, 3, X, 0.01),
            Pair::new(4, 5, Y, 1.0),
            Pair::new(6, 7, Y, 0.01),
        ];
        assert_pairs(&table, 0, &[2.5, 0.25], &pairs);
        assert_pairs(&table, 1, &[-3.0, 4.0], &pairs);
    }

    #[test]
    fn d48_has_twelve_frequencies_per_axis() {
        let rope = RopeContinuous2d::new(48).unwrap();
        let table = rope.table(&[[0.3, 0.8]], Par::Seq).unwrap();
        let mut pairs = alloc::vec::Vec::new();
        for i in 0..12 {
            let freq = 10000f64.powf(-((2 * i) as f64) / 24.0);
            pairs.push(Pair {
                first: 2 * i,
                second: 2 * i + 1,
                axis: X,
                freq,
            });
            pairs.push(Pair {
                first: 24 + 2 * i,
                second: 25 + 2 * i,
                axis: Y,
                freq,
            });
        }
        assert_pairs(&table, 0, &[0.3, 0.8], &pairs);
    }

    #[test]
    fn bad_inputs_are_named() {
        assert!(matches!(
            RopeContinuous2d::new(6),
            Err(TensorError::NotMultiple {
                of: 4,
                actual: 6,
                ..
            })
        ));
        assert!(matches!(
            RopeContinuous2d::new(0),
            Err(TensorError::Invalid {
                param: "head_dim",
                ..
            })
        ));
        let rope = RopeContinuous2d::new(8).unwrap();
        assert_eq!(
            rope.table(&[[0.0, 0.0], [1.0, f32::NAN]], Par::Seq)
                .unwrap_err(),
            TensorError::NonFinite {
                tensor: "positions",
                index: 3
            }
        );
        assert!(rope.table(&[[f32::NEG_INFINITY, 0.0]], Par::Seq).is_err());
        assert_eq!(rope.table(&[], Par::Seq).unwrap().rows(), 0);
    }
}
