//! `x` rounded to bf16 and packed once, for several products with it: the left operand of
//! [`product_bf16`](crate::product_bf16).

use alloc::vec::Vec;

use crate::packed::{GROUP, KBLOCK, Line, pack_a_portable, packed_a_lines};
use crate::{Backend, Bf16Error, F32View};

/// The rows of an f32 matrix `x (rows, cols)` rounded to bf16
/// ([`round_to_bf16`](crate::round_to_bf16)) and packed as every backend reads them.
///
/// Keep one and [`pack`](Self::pack) into it again and again: its memory is reused, so a
/// loop of products allocates nothing once it has seen its largest `x`. Packing a block of
/// queries once and multiplying it by many blocks of keys saves repacking it each time.
#[derive(Clone, Debug, Default)]
pub struct PackedRows {
    lines: Vec<Line>,
    rows: usize,
    cols: usize,
}

impl PackedRows {
    /// Nothing packed yet (0 × 0).
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Rounds and packs `x` in place of what this held. `backend` picks the packer (the
    /// AVX-512 or AVX2 one where the backend has it); every packer writes the same bits.
    ///
    /// # Errors
    /// [`Bf16Error::Unsupported`] when `backend` cannot run here (nothing is packed then),
    /// [`Bf16Error::Overflow`] when the packed size overflows.
    pub fn pack(&mut self, x: F32View<'_>, backend: Backend) -> Result<(), Bf16Error> {
        backend.check()?;
        let k_blocks = x.cols().div_ceil(KBLOCK);
        // `packed_a_lines` with its multiplications checked.
        let lines = x
            .rows()
            .div_ceil(2 * GROUP)
            .checked_mul(2 * GROUP * k_blocks)
            .filter(|n| n.checked_mul(64).is_some())
            .ok_or(Bf16Error::Overflow { tensor: "x" })?;
        debug_assert_eq!(lines, packed_a_lines(x.rows(), k_blocks));
        // Lines of rows past `x.rows()` keep what they held: the kernels compute them but
        // never store their results.
        if self.lines.len() < lines {
            self.lines.resize(lines, Line::ZERO);
        }
        (self.rows, self.cols) = (x.rows(), x.cols());
        let a = &mut self.lines[..lines];
        match backend {
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Backend::Amx | Backend::Avx512Bf16 => match crate::x86::Avx512::new() {
                Some(token) => crate::x86::avx512::pack_a(token, &x, k_blocks, a),
                None => pack_a_portable(&x, k_blocks, a),
            },
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Backend::Avx2 => match crate::x86::Avx2::new() {
                Some(token) => crate::x86::avx2::pack_a(token, &x, k_blocks, a),
                None => pack_a_portable(&x, k_blocks, a),
            },
            _ => pack_a_portable(&x, k_blocks, a),
        }
        Ok(())
    }

    /// Rows of the packed `x`.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns of the packed `x` (the `k` of a product with it).
    #[must_use]
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// k-blocks of 32 per row (the padded `cols / 32`).
    pub(crate) fn k_blocks(&self) -> usize {
        self.cols.div_ceil(KBLOCK)
    }

    /// The packed lines: `packed_a_lines(rows, k_blocks)` of them.
    pub(crate) fn lines(&self) -> &[Line] {
        &self.lines[..packed_a_lines(self.rows, self.k_blocks())]
    }
}
