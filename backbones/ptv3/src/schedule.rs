//! Which curve each serialization row follows at each level: the official code reshuffles
//! the four rows with `torch.randperm(4)` at every level, even in eval mode; we take the
//! permutations as an explicit, reproducible input.

use alloc::vec::Vec;

use unicorrn_nn::ForwardError;

/// Number of serialization rows (curves).
pub const ROWS: usize = 4;

/// A row permutation: new row `r` is old row `perm[r]` (`code[perm]`).
pub type RowPermutation = [usize; ROWS];

/// The identity permutation (no shuffle).
pub const IDENTITY: RowPermutation = [0, 1, 2, 3];

/// The row permutations of one encoder forward, one per level.
///
/// Level 0 shuffles the fresh serialization (the official `Point.serialization` does so only
/// when `SHUFFLE_ORDERS` is set); level `s ≥ 1` shuffles the pooled serialization (every
/// `SerializedPooling` does, whatever the config says). So the row `r` of level `s` follows
/// `CURVES[p0[p1[…ps[r]]]]`, and block `i` of a level uses row `i % 4`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OrderSchedule {
    /// Reproducible pseudo-random permutations: level `s` draws from a SplitMix64 stream
    /// seeded by `(seed, s)`. Same input and seed give the same output, bit for bit. Level 0
    /// is drawn only when the config's `shuffle_orders` is set (identity otherwise), as in
    /// the reference.
    Seeded(u64),
    /// Exactly these permutations, level by level (reference mode: the `stage{s}.randperm`
    /// tensors of a fixture, [`IDENTITY`] for a level without a draw). There must be one per
    /// level that runs; level 0's is used whatever `shuffle_orders` says.
    Explicit(Vec<RowPermutation>),
}

impl Default for OrderSchedule {
    /// `Seeded(0)`.
    fn default() -> Self {
        Self::Seeded(0)
    }
}

impl OrderSchedule {
    /// No shuffle anywhere: every level keeps the curve order of level 0
    /// (`z, z-trans, hilbert, hilbert-trans`), for `levels` levels.
    pub fn identity(levels: usize) -> Self {
        Self::Explicit(alloc::vec![IDENTITY; levels])
    }

    /// The permutation of `level`; `shuffle_level0` is the config's `shuffle_orders`.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"order schedule"`) when an explicit schedule has no entry
    /// for `level` or the entry is not a permutation of `0..4`.
    pub fn permutation(
        &self,
        level: usize,
        shuffle_level0: bool,
    ) -> Result<RowPermutation, ForwardError> {
        match self {
            Self::Seeded(_) if level == 0 && !shuffle_level0 => Ok(IDENTITY),
            Self::Seeded(seed) => Ok(seeded(*seed, level)),
            Self::Explicit(perms) => {
                let perm = perms.get(level).ok_or_else(|| ForwardError::Input {
                    input: "order schedule",
                    problem: alloc::format!(
                        "no permutation for level {level} ({} given)",
                        perms.len()
                    ),
                })?;
                let mut seen = [false; ROWS];
                for &p in perm {
                    match seen.get_mut(p) {
                        Some(s) if !*s => *s = true,
                        _ => {
                            return Err(ForwardError::Input {
                                input: "order schedule",
                                problem: alloc::format!(
                                    "level {level}: {perm:?} is not a permutation of 0..4"
                                ),
                            });
                        }
                    }
                }
                Ok(*perm)
            }
        }
    }
}

/// Fisher–Yates on SplitMix64 seeded by `(seed, level)`.
fn seeded(seed: u64, level: usize) -> RowPermutation {
    let mut state = seed ^ (level as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    let mut next = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let mut perm = IDENTITY;
    for i in (1..ROWS).rev() {
        let j = (next() % (i as u64 + 1)) as usize;
        perm.swap(i, j);
    }
    perm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_is_reproducible_and_varies() {
        let s = OrderSchedule::Seeded(7);
        let a: Vec<_> = (0..8).map(|l| s.permutation(l, true).unwrap()).collect();
        let b: Vec<_> = (0..8).map(|l| s.permutation(l, true).unwrap()).collect();
        assert_eq!(a, b);
        assert!(a.iter().any(|p| *p != IDENTITY));
        for p in &a {
            let mut q = *p;
            q.sort_unstable();
            assert_eq!(q, IDENTITY);
        }
        assert_eq!(s.permutation(0, false).unwrap(), IDENTITY);
        assert_ne!(
            (0..8)
                .map(|l| OrderSchedule::Seeded(8).permutation(l, true).unwrap())
                .collect::<Vec<_>>(),
            a
        );
    }

    #[test]
    fn explicit_is_checked() {
        let s = OrderSchedule::Explicit(alloc::vec![[3, 1, 0, 2], [0, 0, 1, 2]]);
        assert_eq!(s.permutation(0, false).unwrap(), [3, 1, 0, 2]);
        assert!(s.permutation(1, true).is_err());
        assert!(s.permutation(2, true).is_err());
        assert_eq!(
            OrderSchedule::identity(3).permutation(2, true).unwrap(),
            IDENTITY
        );
    }
}
