//! The cos/sin table of one position set, and the in-place rotation it applies to q and k.

use alloc::vec::Vec;

use unicorrn_tensor::{MatMut, Par, TensorError};

use crate::par;

/// Below this many rotated pairs per thread, a thread costs more than it saves.
const MIN_PAIRS_PER_THREAD: usize = 32 * 1024;

/// Which two elements of a head form rotated pair `i` (spec §2.3, §7.2).
///
/// The name says how the head is cut, so that "interleaved" and "rotate-half" conventions
/// cannot be confused (pitfall 13 of the spec).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RopeLayout {
    /// Pair `i` is `(2i, 2i+1)`: the continuous 2D and the 3D RoPE.
    Interleaved,
    /// The head is cut into two halves of `d/2`, each rotated "rotate-half" style: pair
    /// `h·d/4 + j` of half `h` is `(h·d/2 + j, h·d/2 + j + d/4)`. The ViT RoPE.
    HalfSplit,
}

/// `cos` and `sin` of every (token, pair) angle of one position set.
///
/// Built once by [`RopeVit2d::table`](crate::RopeVit2d::table),
/// [`RopeContinuous2d::table`](crate::RopeContinuous2d::table) or
/// [`Rope3d::table`](crate::Rope3d::table), then applied to every head of the queries and,
/// when they share the positions, of the keys.
#[derive(Clone, Debug, PartialEq)]
pub struct RopeTable {
    layout: RopeLayout,
    head_dim: usize,
    rows: usize,
    /// `rows × head_dim/2`, row-major.
    cos: Vec<f32>,
    /// `rows × head_dim/2`, row-major.
    sin: Vec<f32>,
}

impl RopeTable {
    /// Assembles a table; the builder guarantees `cos.len() == sin.len() == rows · d/2`.
    pub(crate) fn from_parts(
        layout: RopeLayout,
        head_dim: usize,
        rows: usize,
        cos: Vec<f32>,
        sin: Vec<f32>,
    ) -> Self {
        debug_assert_eq!(cos.len(), rows * (head_dim / 2));
        debug_assert_eq!(sin.len(), cos.len());
        Self {
            layout,
            head_dim,
            rows,
            cos,
            sin,
        }
    }

    /// Number of tokens (positions) the table holds.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The head dimension `d` it rotates.
    pub fn head_dim(&self) -> usize {
        self.head_dim
    }

    /// How the pairs sit in a head.
    pub fn layout(&self) -> RopeLayout {
        self.layout
    }

    /// The `d/2` cosines of token `token` (pair order, see [`RopeLayout`]), or `None`
    /// past the last token.
    pub fn cos(&self, token: usize) -> Option<&[f32]> {
        self.pair_row(&self.cos, token)
    }

    /// The `d/2` sines of token `token`, or `None` past the last token.
    pub fn sin(&self, token: usize) -> Option<&[f32]> {
        self.pair_row(&self.sin, token)
    }

    fn pair_row<'a>(&self, values: &'a [f32], token: usize) -> Option<&'a [f32]> {
        let pairs = self.head_dim / 2;
        let start = token.checked_mul(pairs)?;
        values.get(start..start.checked_add(pairs)?)
    }

    /// Rotates, in place, every head of `x`, an `N × heads·d` matrix whose row `n` belongs
    /// to token `n` of the table. `x` may be a column block of a wider buffer (the q or k
    /// part of a fused qkv projection); the other columns are not touched.
    ///
    /// # Errors
    /// [`TensorError::Invalid`] for `heads == 0`; [`TensorError::Dim`] when `x` has not
    /// [`rows`](Self::rows) rows (`"rows"`) or not `heads · d` columns (`"cols"`);
    /// [`TensorError::Overflow`] when `heads · d` overflows.
    pub fn apply(&self, x: MatMut<'_>, heads: usize, par: Par) -> Result<(), TensorError> {
        self.apply_impl::<false>(x, heads, par)
    }

    /// The inverse rotation (by `−position`): `apply_inverse` after [`apply`](Self::apply)
    /// gives back `x` up to rounding.
    ///
    /// # Errors
    /// As [`apply`](Self::apply).
    pub fn apply_inverse(&self, x: MatMut<'_>, heads: usize, par: Par) -> Result<(), TensorError> {
        self.apply_impl::<true>(x, heads, par)
    }

    /// Rotates one head vector (`d` values) by the position of token `token`.
    ///
    /// # Errors
    /// [`TensorError::Invalid`] when `token ≥ rows()`; [`TensorError::Dim`] when
    /// `head.len() != d`.
    pub fn apply_to_head(&self, token: usize, head: &mut [f32]) -> Result<(), TensorError> {
        TensorError::check_dim("head", "head dim", self.head_dim, head.len())?;
        let (Some(cos), Some(sin)) = (self.cos(token), self.sin(token)) else {
            return Err(TensorError::Invalid {
                param: "token",
                requirement: "less than the number of rows of the rope table",
            });
        };
        rotate_head::<false>(self.layout, head, cos, sin);
        Ok(())
    }

    fn apply_impl<const INVERSE: bool>(
        &self,
        x: MatMut<'_>,
        heads: usize,
        par: Par,
    ) -> Result<(), TensorError> {
        if heads == 0 {
            return Err(TensorError::Invalid {
                param: "heads",
                requirement: "at least 1",
            });
        }
        let width = heads
            .checked_mul(self.head_dim)
            .ok_or(TensorError::Overflow { tensor: "x" })?;
        TensorError::check_dim("x", "rows", self.rows, x.rows())?;
        TensorError::check_dim("x", "cols", width, x.cols())?;

        let pairs_total = self.cos.len().saturating_mul(heads);
        let threads = par::threads_for(par, pairs_total, MIN_PAIRS_PER_THREAD);
        let chunk_rows = self.rows.div_ceil(threads).max(1);
        let mut rest = Some(x);
        let mut start = 0;
        let chunks = core::iter::from_fn(move || {
            let m = rest.take()?;
            if m.rows() == 0 {
                return None;
            }
            let mid = chunk_rows.min(m.rows());
            let (head, tail) = m.split_rows_at(mid);
            rest = Some(tail);
            let first = start;
            start += head.rows();
            Some((first, head))
        });
        par::for_each(threads, chunks, |(first, block)| {
            self.rotate_rows::<INVERSE>(first, block);
        });
        Ok(())
    }

    /// Rotates the rows of `x`, whose row 0 is token `first`; shapes are checked already.
    fn rotate_rows<const INVERSE: bool>(&self, first: usize, mut x: MatMut<'_>) {
        let pairs = self.head_dim / 2;
        let cos = self.cos[first * pairs..].chunks_exact(pairs);
        let sin = self.sin[first * pairs..].chunks_exact(pairs);
        for ((i, cos), sin) in (0..x.rows()).zip(cos).zip(sin) {
            for head in x.row_mut(i).chunks_exact_mut(self.head_dim) {
                rotate_head::<INVERSE>(self.layout, head, cos, sin);
            }
        }
    }
}

/// Rotates the pairs of one head; `cos`/`sin` hold one value per pair.
fn rotate_head<const INVERSE: bool>(
    layout: RopeLayout,
    head: &mut [f32],
    cos: &[f32],
    sin: &[f32],
) {
    match layout {
        RopeLayout::Interleaved => {
            let (pairs, _) = head.as_chunks_mut::<2>();
            for (([a, b], &c), &s) in pairs.iter_mut().zip(cos).zip(sin) {
                rotate::<INVERSE>(a, b, c, s);
            }
        }
        RopeLayout::HalfSplit => {
            let quarter = (head.len() / 4).max(1);
            for ((half, cos), sin) in head
                .chunks_exact_mut(2 * quarter)
                .zip(cos.chunks_exact(quarter))
                .zip(sin.chunks_exact(quarter))
            {
                let (lo, hi) = half.split_at_mut(quarter);
                for (((a, b), &c), &s) in lo.iter_mut().zip(hi.iter_mut()).zip(cos).zip(sin) {
                    rotate::<INVERSE>(a, b, c, s);
                }
            }
        }
    }
}

/// `(a, b) ← (a·c − b·s, b·c + a·s)`, the rotation by the angle whose cos/sin are `c`/`s`
/// (by its negative when `INVERSE`).
///
/// The reference evaluates `x·cos + rotate_half(x)·sin`: two rounded products and one
/// rounded sum per element, no fused multiply-add; this is the same arithmetic.
#[inline(always)]
fn rotate<const INVERSE: bool>(a: &mut f32, b: &mut f32, c: f32, s: f32) {
    let s = if INVERSE { -s } else { s };
    let (x0, x1) = (*a, *b);
    *a = x0 * c - x1 * s;
    *b = x1 * c + x0 * s;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Rope3d, RopeVit2d};
    use alloc::vec;
    use unicorrn_tensor::Mat;

    fn filled(rows: usize, cols: usize) -> Mat {
        let data = (0..rows * cols)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 25.0)
            .collect();
        Mat::from_vec(data, rows, cols).unwrap()
    }

    #[test]
    fn shape_errors_are_named() {
        let table = Rope3d::new(8)
            .unwrap()
            .table(&[[1.0, 2.0, 3.0]; 3], Par::Seq)
            .unwrap();
        let mut x = filled(3, 16);
        assert!(matches!(
            table.apply(x.as_mut(), 0, Par::Seq),
            Err(TensorError::Invalid { param: "heads", .. })
        ));
        assert_eq!(
            table.apply(x.as_mut(), 3, Par::Seq).unwrap_err(),
            TensorError::Dim {
                tensor: "x",
                dim: "cols",
                expected: 24,
                actual: 16
            }
        );
        assert!(matches!(
            table.apply(x.as_mut(), usize::MAX, Par::Seq),
            Err(TensorError::Overflow { .. })
        ));
        let mut short = filled(2, 16);
        assert_eq!(
            table
                .apply_inverse(short.as_mut(), 2, Par::Seq)
                .unwrap_err(),
            TensorError::Dim {
                tensor: "x",
                dim: "rows",
                expected: 3,
                actual: 2
            }
        );
        let mut head = vec![0.0; 7];
        assert!(matches!(
            table.apply_to_head(0, &mut head),
            Err(TensorError::Dim { tensor: "head", .. })
        ));
        let mut head = vec![0.0; 8];
        assert!(matches!(
            table.apply_to_head(3, &mut head),
            Err(TensorError::Invalid { param: "token", .. })
        ));
        assert!(table.cos(3).is_none() && table.sin(usize::MAX).is_none());
        assert_eq!(table.cos(2).map(<[f32]>::len), Some(4));
        // An empty table rotates an empty matrix.
        let empty = Rope3d::new(8).unwrap().table(&[], Par::Seq).unwrap();
        let mut none = Mat::zeros(0, 16);
        empty.apply(none.as_mut(), 2, Par::Seq).unwrap();
    }

    #[test]
    fn threads_change_nothing() {
        // Large enough to cross both thread thresholds.
        let positions: alloc::vec::Vec<[u32; 2]> = (0..2048u32).map(|i| [i / 64, i % 64]).collect();
        let rope = RopeVit2d::new(64).unwrap();
        let seq = rope.table(&positions, Par::Seq).unwrap();
        let par = rope.table(&positions, Par::threads(2)).unwrap();
        assert_eq!(seq, par);
        let mut a = filled(2048, 4 * 64);
        let mut b = a.clone();
        seq.apply(a.as_mut(), 4, Par::Seq).unwrap();
        seq.apply(b.as_mut(), 4, Par::threads(3)).unwrap();
        assert_eq!(a, b);
        seq.apply_inverse(b.as_mut(), 4, Par::threads(2)).unwrap();
        seq.apply_inverse(a.as_mut(), 4, Par::Seq).unwrap();
        assert_eq!(a, b);
    }
}
