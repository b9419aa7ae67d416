//! Test helper: checks a table row against a hand-written list of rotated pairs.

use alloc::vec;

use crate::RopeTable;

/// One rotated pair as the spec writes it: elements `(first, second)` turn by
/// `position[axis] · freq` (`freq` in f64, from the spec's closed form).
pub(crate) struct Pair {
    pub(crate) first: usize,
    pub(crate) second: usize,
    pub(crate) axis: usize,
    pub(crate) freq: f64,
}

impl Pair {
    /// Dims `first` and `second` turned together by `freq` times coordinate `axis`.
    pub(crate) const fn new(first: usize, second: usize, axis: usize, freq: f64) -> Self {
        Self {
            first,
            second,
            axis,
            freq,
        }
    }
}

/// Rotates every basis vector of the head by token `token` of `table` and compares with the
/// rotation the pairs describe: `e_first → cos·e_first + sin·e_second`,
/// `e_second → −sin·e_first + cos·e_second`, dims outside every pair unchanged.
pub(crate) fn assert_pairs(table: &RopeTable, token: usize, position: &[f64], pairs: &[Pair]) {
    let d = table.head_dim();
    let mut expected = vec![vec![0.0f64; d]; d]; // expected[k] = image of e_k
    let mut covered = vec![false; d];
    for p in pairs {
        let angle = position[p.axis] * p.freq;
        let (s, c) = (angle.sin(), angle.cos());
        expected[p.first][p.first] = c;
        expected[p.first][p.second] = s;
        expected[p.second][p.first] = -s;
        expected[p.second][p.second] = c;
        covered[p.first] = true;
        covered[p.second] = true;
    }
    for (k, row) in expected.iter_mut().enumerate() {
        if !covered[k] {
            row[k] = 1.0;
        }
    }
    for (k, want) in expected.iter().enumerate() {
        let mut e = vec![0.0f32; d];
        e[k] = 1.0;
        table.apply_to_head(token, &mut e).unwrap();
        for (i, (&got, &want)) in e.iter().zip(want).enumerate() {
            assert!(
                (f64::from(got) - want).abs() <= 2e-6,
                "e_{k}: element {i} is {got}, expected {want}"
            );
        }
    }
}
