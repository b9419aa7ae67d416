//! The packed weight and the packed rows of `x`: bf16 in 64-byte lines laid out so that an
//! AMX tile, or a `VDPBF16PS` operand, is one load.
//!
//! * **Weight** (`B`): panels of [`PANEL`] = 16 output features. In a panel, line `q`
//!   holds the k-pair `(2q, 2q + 1)` of the 16 features, interleaved:
//!   `line[2n + j] = W[16p + n][2q + j]` (the "VNNI" layout `TDPBF16PS` reads as its B
//!   tile and `VDPBF16PS` as its vector operand). 16 consecutive lines are one tile: 32 k
//!   × 16 features. `k` is zero-padded to a multiple of [`KBLOCK`] = 32, the panel count
//!   to a multiple of two (the AMX kernel computes two panels at once).
//! * **Rows of `x`** (`A`): groups of 16 rows; for group `g` and k-block `b`, 16 lines
//!   (one per row) hold that row's 32 consecutive k: one AMX A tile, contiguous.

use alloc::vec::Vec;

use half::bf16;

use crate::convert::{bf16_bits, bits_to_f32, flush_bits};
use crate::{Bf16Error, F32View};

/// Output features per weight panel (one AMX tile's columns, one AVX-512 vector).
pub(crate) const PANEL: usize = 16;
/// k per block: one AMX tile row of bf16 (64 bytes).
pub(crate) const KBLOCK: usize = 32;
/// Rows per group of packed `x` (one AMX tile's rows).
pub(crate) const GROUP: usize = 16;

/// 32 bf16 (64 bytes, one cache line), aligned so that a tile is 16 whole lines.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Line(pub(crate) [u16; 32]);

impl Line {
    pub(crate) const ZERO: Self = Self([0; 32]);
}

/// A Linear weight `W (out, in)`, rounded to bf16 once and packed for the kernels.
///
/// Build it once at load time from the f32 weight as `torch.nn.Linear` stores it
/// (row-major `(out_features, in_features)`) with [`from_f32`](Self::from_f32), or from
/// bf16 data ([`from_bf16`](Self::from_bf16), [`from_bf16_le_bytes`](Self::from_bf16_le_bytes)).
/// The layout is the same for every [`Backend`](crate::Backend), so one packed weight
/// serves all of them. It holds `2 · ⌈out/32⌉·32 · ⌈in/32⌉·32` bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PackedBf16 {
    lines: Vec<Line>,
    out_features: usize,
    in_features: usize,
    k_blocks: usize,
}

impl PackedBf16 {
    /// Packs the f32 weight `weight (out_features, in_features)`, row-major, rounding each
    /// value with [`round_to_bf16`](crate::round_to_bf16) (nearest, ties to even).
    ///
    /// # Errors
    /// [`Bf16Error::Length`] (named `"weight"`) when `weight.len() != out_features *
    /// in_features`, [`Bf16Error::Overflow`] when the packed size overflows.
    pub fn from_f32(
        weight: &[f32],
        out_features: usize,
        in_features: usize,
    ) -> Result<Self, Bf16Error> {
        let elements = weight_len(weight.len(), out_features, in_features)?;
        if elements == 0 {
            return Self::zeroed(out_features, in_features);
        }
        Self::from_rows(F32View::new(weight, out_features, in_features)?)
    }

    /// Packs bf16 data `weight (out_features, in_features)`, row-major, as it is (a bf16
    /// checkpoint). Subnormal values become a zero of the same sign, as the hardware reads
    /// them.
    ///
    /// # Errors
    /// As [`from_f32`](Self::from_f32).
    pub fn from_bf16(
        weight: &[bf16],
        out_features: usize,
        in_features: usize,
    ) -> Result<Self, Bf16Error> {
        Self::pack(weight.len(), out_features, in_features, |i| {
            flush_bits(weight[i].to_bits())
        })
    }

    /// Packs little-endian bf16 bytes (two per value, any alignment: a memory-mapped
    /// safetensors tensor of dtype `BF16`), row-major `(out_features, in_features)`.
    ///
    /// # Errors
    /// [`Bf16Error::Length`] when `bytes.len() != 2 * out_features * in_features`, and as
    /// [`from_f32`](Self::from_f32).
    pub fn from_bf16_le_bytes(
        bytes: &[u8],
        out_features: usize,
        in_features: usize,
    ) -> Result<Self, Bf16Error> {
        let elements = weight_elements(out_features, in_features)?;
        if bytes.len() / 2 != elements || !bytes.len().is_multiple_of(2) {
            return Err(Bf16Error::Length {
                tensor: "weight",
                expected: elements.saturating_mul(2),
                actual: bytes.len(),
            });
        }
        Self::pack(elements, out_features, in_features, |i| {
            flush_bits(u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]))
        })
    }

    /// Packs the rows of a strided f32 view as the weight: `W = w`, `(out_features,
    /// in_features) = (w.rows(), w.cols())`, rounding as [`from_f32`](Self::from_f32). For a
    /// column block of a wider matrix (one head of the keys).
    ///
    /// # Errors
    /// [`Bf16Error::Overflow`] when the packed size overflows.
    pub fn from_rows(w: F32View<'_>) -> Result<Self, Bf16Error> {
        let mut packed = Self::empty();
        packed.repack_rows(w)?;
        Ok(packed)
    }

    /// Packs the transpose of a strided f32 view as the weight: `W = vᵀ`,
    /// `(out_features, in_features) = (v.cols(), v.rows())`, rounding as
    /// [`from_f32`](Self::from_f32). For `P · V` with `V (keys, width)`: the keys are the
    /// product's `k`. Reads `v` row by row.
    ///
    /// # Errors
    /// [`Bf16Error::Overflow`] when the packed size overflows.
    pub fn from_columns(v: F32View<'_>) -> Result<Self, Bf16Error> {
        let mut packed = Self::empty();
        packed.repack_columns(v)?;
        Ok(packed)
    }

    /// [`from_rows`](Self::from_rows) in place of what this held, reusing its memory.
    ///
    /// # Errors
    /// As [`from_rows`](Self::from_rows); on error `self` is left empty (0 × 0).
    pub fn repack_rows(&mut self, w: F32View<'_>) -> Result<(), Bf16Error> {
        self.repack(w, Orientation::Rows)
    }

    /// [`from_columns`](Self::from_columns) in place of what this held, reusing its memory.
    ///
    /// # Errors
    /// As [`from_columns`](Self::from_columns); on error `self` is left empty (0 × 0).
    pub fn repack_columns(&mut self, v: F32View<'_>) -> Result<(), Bf16Error> {
        self.repack(v, Orientation::Columns)
    }

    /// Packs `m` as the weight, or its transpose (as `orientation` says), in place of what
    /// this held: with the AVX-512 packers where they run, else value by value.
    fn repack(&mut self, m: F32View<'_>, orientation: Orientation) -> Result<(), Bf16Error> {
        let (out_features, in_features) = match orientation {
            Orientation::Rows => (m.rows(), m.cols()),
            Orientation::Columns => (m.cols(), m.rows()),
        };
        self.reshape(out_features, in_features)?;
        let per_panel = self.lines_per_panel();
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if let Some(token) = crate::x86::Avx512::new() {
            match orientation {
                Orientation::Rows => {
                    crate::x86::avx512::pack_rows(token, &m, &mut self.lines, per_panel);
                }
                Orientation::Columns => {
                    crate::x86::avx512::pack_columns(token, &m, &mut self.lines, per_panel);
                }
            }
            return Ok(());
        }
        for r in 0..m.rows() {
            let row = m.row(r).unwrap_or(&[]);
            for (c, &x) in row.iter().enumerate() {
                let (o, k) = match orientation {
                    Orientation::Rows => (r, c),
                    Orientation::Columns => (c, r),
                };
                let (line, lane) = slot(per_panel, o, k);
                self.lines[line].0[lane] = bf16_bits(x);
            }
        }
        Ok(())
    }

    /// A 0 × 0 weight.
    fn empty() -> Self {
        Self {
            lines: Vec::new(),
            out_features: 0,
            in_features: 0,
            k_blocks: 0,
        }
    }

    /// An all-zero packed weight of this shape.
    fn zeroed(out_features: usize, in_features: usize) -> Result<Self, Bf16Error> {
        let mut packed = Self::empty();
        packed.reshape(out_features, in_features)?;
        Ok(packed)
    }

    /// Makes this an all-zero weight of this shape, reusing its memory (empty on error).
    fn reshape(&mut self, out_features: usize, in_features: usize) -> Result<(), Bf16Error> {
        self.lines.clear();
        (self.out_features, self.in_features, self.k_blocks) = (0, 0, 0);
        let k_blocks = in_features.div_ceil(KBLOCK);
        let panels = out_features.div_ceil(2 * PANEL) * 2;
        let total = panels
            .checked_mul(k_blocks * (KBLOCK / 2))
            .filter(|n| n.checked_mul(64).is_some())
            .ok_or(Bf16Error::Overflow { tensor: "weight" })?;
        self.lines.resize(total, Line::ZERO);
        (self.out_features, self.in_features, self.k_blocks) =
            (out_features, in_features, k_blocks);
        Ok(())
    }

    fn pack(
        len: usize,
        out_features: usize,
        in_features: usize,
        bits: impl Fn(usize) -> u16,
    ) -> Result<Self, Bf16Error> {
        weight_len(len, out_features, in_features)?;
        let mut packed = Self::zeroed(out_features, in_features)?;
        let per_panel = packed.lines_per_panel();
        for o in 0..out_features {
            for k in 0..in_features {
                let (line, lane) = slot(per_panel, o, k);
                packed.lines[line].0[lane] = bits(o * in_features + k);
            }
        }
        Ok(packed)
    }

    /// Output features (`W`'s rows).
    #[must_use]
    pub fn out_features(&self) -> usize {
        self.out_features
    }

    /// Input features (`W`'s columns, the `k` of the product).
    #[must_use]
    pub fn in_features(&self) -> usize {
        self.in_features
    }

    /// The stored bf16 value `W[o][i]`, or `None` outside the shape.
    #[must_use]
    pub fn get(&self, o: usize, i: usize) -> Option<bf16> {
        if o >= self.out_features || i >= self.in_features {
            return None;
        }
        let (line, lane) = slot(self.lines_per_panel(), o, i);
        Some(bf16::from_bits(self.lines[line].0[lane]))
    }

    /// The stored weight as f32 (exact), row-major `(out_features, in_features)`: the
    /// rounded `W` every backend multiplies by.
    #[must_use]
    pub fn to_f32(&self) -> Vec<f32> {
        let mut w = Vec::with_capacity(self.out_features * self.in_features);
        let per_panel = self.lines_per_panel();
        for o in 0..self.out_features {
            w.extend((0..self.in_features).map(|i| {
                let (line, lane) = slot(per_panel, o, i);
                bits_to_f32(self.lines[line].0[lane])
            }));
        }
        w
    }

    /// Bytes the packed weight occupies (padding included).
    #[must_use]
    pub fn packed_bytes(&self) -> usize {
        self.lines.len() * 64
    }

    pub(crate) fn lines(&self) -> &[Line] {
        &self.lines
    }

    /// k-blocks of 32 (the padded `in_features / 32`).
    pub(crate) fn k_blocks(&self) -> usize {
        self.k_blocks
    }

    /// Lines of one panel: one per k-pair.
    pub(crate) fn lines_per_panel(&self) -> usize {
        self.k_blocks * (KBLOCK / 2)
    }
}

/// Which way an f32 view holds the weight it is packed as.
#[derive(Clone, Copy)]
enum Orientation {
    /// `W = m`: a row of `m` per output feature.
    Rows,
    /// `W = mᵀ`: a row of `m` per input feature (`V (keys, width)` for `P · V`).
    Columns,
}

/// Where the weight's `W[o][k]` is stored: (line, lane), with `per_panel` lines a panel
/// (see the module docs).
fn slot(per_panel: usize, o: usize, k: usize) -> (usize, usize) {
    ((o / PANEL) * per_panel + k / 2, 2 * (o % PANEL) + k % 2)
}

/// How many values a weight of this shape holds: `out_features · in_features`.
fn weight_elements(out_features: usize, in_features: usize) -> Result<usize, Bf16Error> {
    out_features
        .checked_mul(in_features)
        .ok_or(Bf16Error::Overflow { tensor: "weight" })
}

/// [`weight_elements`], after checking that `len` values were given for them.
fn weight_len(len: usize, out_features: usize, in_features: usize) -> Result<usize, Bf16Error> {
    let elements = weight_elements(out_features, in_features)?;
    if len != elements {
        return Err(Bf16Error::Length {
            tensor: "weight",
            expected: elements,
            actual: len,
        });
    }
    Ok(elements)
}

/// Lines the packed rows `rows` of `x` need: the rows padded to two groups (32).
pub(crate) fn packed_a_lines(rows: usize, k_blocks: usize) -> usize {
    rows.div_ceil(2 * GROUP) * 2 * k_blocks * GROUP
}

/// Packs the rows of `x` into `a` (see the module docs), rounding each value with the
/// crate's convention; k is zero-padded to `k_blocks * 32`. Rows past `x.rows()` in the
/// last group pair are left as they are (their results are never stored). The reference
/// the SIMD packer is tested against, and the packer where there is no AVX-512.
pub(crate) fn pack_a_portable(x: &crate::F32View<'_>, k_blocks: usize, a: &mut [Line]) {
    for r in 0..x.rows() {
        let row = x.row(r).unwrap_or(&[]);
        let base = (r / GROUP) * k_blocks * GROUP + r % GROUP;
        for b in 0..k_blocks {
            let line = &mut a[base + b * GROUP].0;
            let start = b * KBLOCK;
            for (t, v) in line.iter_mut().enumerate() {
                *v = row.get(start + t).map_or(0, |&x| bf16_bits(x));
            }
        }
    }
}
