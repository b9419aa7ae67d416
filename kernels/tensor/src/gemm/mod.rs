//! Our own f32 GEMM for one thread: `C (+)= A·B (+ bias)`, with packed operands and
//! register-blocked micro-kernels picked at run time (AVX-512F, or AVX2+FMA).
//!
//! The loop nest is the classic one (Goto / BLIS): for each `KC`-deep slice of the inner
//! dimension, `B` is packed into panels `NR` columns wide, `A` into panels `MR` rows tall,
//! and the micro-kernel keeps an `MR × NR` block of `C` in registers for the whole slice.
//! The micro-kernel broadcasts `A` and loads `B` as vectors, so the `A` panel (`MR × KC`,
//! 12 KiB) is the one kept in L1: each `A` panel meets every `B` panel of the slice, which
//! stream from L2 (the transposed form of BLIS's order, where the broadcast operand is `B`).
//!
//! Every element of `C` sums its products in the same order whatever the ISA, the thread
//! split or the tile position — `k` ascending within each `KC` slice, one fused multiply-add
//! at a time, slices added to `C` in order, the bias last — so the AVX-512 and AVX2 paths
//! agree bit for bit, and so do one and several threads.

mod x86;

use alloc::vec::Vec;
use core::cell::Cell;
use std::sync::OnceLock;

/// Depth of one packed slice of the inner dimension.
const KC: usize = 256;
/// Columns of `B` packed at a time: the packed slice (1 MiB) and the packed block of `A`
/// stay in L2 together (with 4096 the wide products, qkv and fc1, ran 4–7 % slower).
const NC: usize = 1024;

/// The micro-kernels this build can run, best first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    /// 12 × 32 tiles in 24 zmm accumulators.
    Avx512,
    /// 6 × 16 tiles in 12 ymm accumulators.
    Avx2,
}

impl Isa {
    /// Rows and columns of one register tile.
    fn tile(self) -> (usize, usize) {
        match self {
            Self::Avx512 => (x86::AVX512_MR, x86::AVX512_NR),
            Self::Avx2 => (x86::AVX2_MR, x86::AVX2_NR),
        }
    }

    /// Rows of `A` packed at a time: the packed block (`MC × KC`) stays in L2 (2 MiB per
    /// core on the AVX-512 Xeons, 512 KiB on the AVX2 EPYCs).
    fn mc(self) -> usize {
        match self {
            Self::Avx512 => 32 * x86::AVX512_MR,
            Self::Avx2 => 24 * x86::AVX2_MR,
        }
    }

    /// Whether this CPU can run it.
    pub(crate) fn available(self) -> bool {
        match self {
            Self::Avx512 => x86::has_avx512(),
            Self::Avx2 => x86::has_avx2_fma(),
        }
    }

    /// The name `UNICORRN_GEMM` takes.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Self::Avx512 => "avx512",
            Self::Avx2 => "avx2",
        }
    }
}

/// The GEMM path in use: the best micro-kernel the CPU has, unless `UNICORRN_GEMM` names
/// another (`avx512`, `avx2`, or `faer` for faer's own kernels); `None` means faer.
/// Decided once per process.
pub(crate) fn selected() -> Option<Isa> {
    static SELECTED: OnceLock<Option<Isa>> = OnceLock::new();
    *SELECTED.get_or_init(|| {
        let best = [Isa::Avx512, Isa::Avx2].into_iter().find(|i| i.available());
        match std::env::var("UNICORRN_GEMM").ok().as_deref() {
            Some("faer") => None,
            // A named kernel the CPU lacks falls back to the best one it has.
            Some(name) => [Isa::Avx512, Isa::Avx2]
                .into_iter()
                .find(|i| i.name() == name && i.available())
                .or(best),
            None => best,
        }
    })
}

/// How `B` is stored.
#[derive(Clone, Copy)]
pub(crate) enum Rhs<'a> {
    /// `B = Wᵀ` for a row-major `W (m × k)`: column `j` of `B` is row `j` of `W`.
    Transposed { w: &'a [f32], stride: usize },
    /// A row-major `B (k × m)`.
    Plain { b: &'a [f32], stride: usize },
}

/// A row-major `(rows × cols)` view of `data` with row stride `stride`.
#[derive(Clone, Copy)]
pub(crate) struct Lhs<'a> {
    pub(crate) data: &'a [f32],
    pub(crate) stride: usize,
}

/// The destination: `rows × cols` starting at `data[0]`, row stride `stride`.
pub(crate) struct Dst<'a> {
    pub(crate) data: &'a mut [f32],
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    pub(crate) stride: usize,
}

std::thread_local! {
    /// This thread's packing buffers, taken out for the length of a call and put back, so
    /// that no borrow is held while rayon runs other work on this thread.
    static PACKED_A: Cell<Vec<f32>> = const { Cell::new(Vec::new()) };
    static PACKED_B: Cell<Vec<f32>> = const { Cell::new(Vec::new()) };
}

/// `len` floats of `v` starting on a 64-byte boundary (one cache line: no zmm load splits).
fn aligned(v: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if v.len() < len + 16 {
        v.resize(len + 16, 0.0);
    }
    let offset = v.as_ptr().align_offset(64).min(16);
    &mut v[offset..offset + len]
}

impl Dst<'_> {
    fn reborrow(&mut self) -> Dst<'_> {
        Dst {
            data: self.data,
            rows: self.rows,
            cols: self.cols,
            stride: self.stride,
        }
    }

    /// Rows `..mid` and `mid..`.
    fn split_rows(self, mid: usize) -> (Self, Self) {
        let cut = (mid * self.stride).min(self.data.len());
        let (top, bottom) = self.data.split_at_mut(cut);
        (
            Dst {
                data: top,
                rows: mid,
                cols: self.cols,
                stride: self.stride,
            },
            Dst {
                data: bottom,
                rows: self.rows - mid,
                cols: self.cols,
                stride: self.stride,
            },
        )
    }
}

/// What every part of one call shares.
#[derive(Clone, Copy)]
struct Shared<'a> {
    isa: Isa,
    lhs: Lhs<'a>,
    kc: usize,
    /// The packed `KC × nc` slice of `B`.
    packed_b: &'a [f32],
    /// First column of the slice in `C`, and its width.
    jc: usize,
    nc: usize,
    load_c: bool,
    /// The slice's bias (`nc` entries) on the last `KC` slice only.
    bias: Option<&'a [f32]>,
    /// First depth of the slice.
    pc: usize,
}

/// `dst (+)= lhs · rhs (+ bias)` with `isa` on up to `threads` threads, `k` the inner
/// dimension. Shapes were checked by the caller; `bias` has `dst.cols` entries.
///
/// The threads share each packed slice of `B` (packed by all of them) and take disjoint
/// row bands of `C`, each packing its own rows of `A`.
#[allow(
    clippy::too_many_arguments,
    reason = "the product's operands and options"
)]
pub(crate) fn gemm(
    isa: Isa,
    mut dst: Dst<'_>,
    lhs: Lhs<'_>,
    rhs: Rhs<'_>,
    k: usize,
    bias: Option<&[f32]>,
    accumulate: bool,
    threads: usize,
) {
    let (m, n) = (dst.cols, dst.rows);
    if m == 0 || n == 0 {
        return;
    }
    let (mr, nr) = isa.tile();
    // Bands of whole register tiles, at most one per thread.
    let threads = threads.clamp(1, n.div_ceil(mr));
    let mut b_buf = PACKED_B.take();
    for jc in (0..m).step_by(NC) {
        let nc = NC.min(m - jc);
        if k == 0 {
            // No products: `C = bias` or `C += bias`.
            finish_without_products(&mut dst, jc, nc, bias, accumulate);
            continue;
        }
        let panels = nc.div_ceil(nr);
        for pc in (0..k).step_by(KC) {
            let kc = KC.min(k - pc);
            let packed_b = aligned(&mut b_buf, panels * nr * kc);
            pack_b_parallel(isa, rhs, BBlock::new(jc, nc, pc, kc, nr), packed_b, threads);
            let shared = Shared {
                isa,
                lhs,
                kc,
                packed_b,
                jc,
                nc,
                load_c: accumulate || pc > 0,
                bias: if pc + kc == k {
                    bias.map(|b| &b[jc..jc + nc])
                } else {
                    None
                },
                pc,
            };
            bands(dst.reborrow(), 0, shared, threads);
        }
    }
    PACKED_B.set(b_buf);
}

/// `B` packed once into the micro-kernel's panels, for many products: slice `(jc, pc)` —
/// columns `jc .. jc + NC`, depths `pc .. pc + KC` — starts at
/// `offsets[(jc / NC) · ⌈k / KC⌉ + pc / KC]`.
#[derive(Clone, Debug)]
pub(crate) struct Packed {
    pub(crate) isa: Isa,
    data: Vec<f32>,
    offsets: Vec<usize>,
    /// Depth (rows of `B`).
    pub(crate) k: usize,
    /// Columns of `B`.
    pub(crate) m: usize,
}

impl Packed {
    /// Packs all of `rhs` (`k × m`).
    pub(crate) fn new(isa: Isa, rhs: Rhs<'_>, k: usize, m: usize) -> Self {
        let mut packed = Self {
            isa,
            data: Vec::new(),
            offsets: Vec::new(),
            k: 0,
            m: 0,
        };
        packed.refill(isa, rhs, k, m);
        packed
    }

    /// Packs `rhs` (`k × m`) in place of what this held, reusing its memory.
    pub(crate) fn refill(&mut self, isa: Isa, rhs: Rhs<'_>, k: usize, m: usize) {
        let nr = isa.tile().1;
        self.offsets.clear();
        let mut len = 0;
        for jc in (0..m).step_by(NC) {
            let panels = NC.min(m - jc).div_ceil(nr);
            for pc in (0..k).step_by(KC) {
                self.offsets.push(len);
                len += panels * nr * KC.min(k - pc);
            }
        }
        // Every element is written by the packing (panels are zero-padded there).
        self.data.resize(len, 0.0);
        (self.isa, self.k, self.m) = (isa, k, m);
        for (jb, jc) in (0..m).step_by(NC).enumerate() {
            let nc = NC.min(m - jc);
            let panels = nc.div_ceil(nr);
            for (pb, pc) in (0..k).step_by(KC).enumerate() {
                let kc = KC.min(k - pc);
                let start = self.offsets[self.slice(jb, pb)];
                let out = &mut self.data[start..start + panels * nr * kc];
                pack_b(isa, rhs, BBlock::new(jc, nc, pc, kc, nr), out);
            }
        }
    }

    /// Index in `offsets` of the slice of column block `jb` and depth slice `pb`.
    fn slice(&self, jb: usize, pb: usize) -> usize {
        jb * self.k.div_ceil(KC) + pb
    }

    /// Whether columns `cols` and depths `depth` can be multiplied from the packed panels:
    /// both start on a slice boundary (`cols` on a panel and within one `NC` block unless it
    /// runs to the end; `depth` on a `KC` slice) and `depth` ends on one.
    pub(crate) fn supports(
        &self,
        cols: &core::ops::Range<usize>,
        depth: &core::ops::Range<usize>,
    ) -> bool {
        let nr = self.isa.tile().1;
        let cols_ok = cols.start.is_multiple_of(nr)
            && cols.end <= self.m
            && (cols.end == self.m || cols.start / NC == (cols.end.max(1) - 1) / NC);
        let depth_ok = depth.start.is_multiple_of(KC)
            && depth.end <= self.k
            && (depth.end == self.k || depth.end.is_multiple_of(KC));
        cols_ok && depth_ok && cols.start < cols.end && depth.start < depth.end
    }
}

/// `dst (+)= lhs · B[depth, cols] (+ bias)` from packed panels: `lhs` has `depth.len()`
/// columns, `dst` has `cols.len()`. The caller checked [`Packed::supports`].
#[allow(
    clippy::too_many_arguments,
    reason = "the product's operands and options"
)]
pub(crate) fn gemm_packed(
    mut dst: Dst<'_>,
    lhs: Lhs<'_>,
    packed: &Packed,
    cols: core::ops::Range<usize>,
    depth: core::ops::Range<usize>,
    bias: Option<&[f32]>,
    accumulate: bool,
    threads: usize,
) {
    let isa = packed.isa;
    let (mr, nr) = isa.tile();
    let n = dst.rows;
    if n == 0 || cols.is_empty() {
        return;
    }
    let threads = threads.clamp(1, n.div_ceil(mr));
    let mut start = cols.start;
    while start < cols.end {
        let jc = start / NC * NC;
        let end = cols.end.min(jc + NC);
        let block_cols = NC.min(packed.m - jc);
        let panel0 = (start - jc) / nr;
        let panels = (end - jc).div_ceil(nr) - panel0;
        for pc in (depth.start..depth.end).step_by(KC) {
            let kc = KC.min(packed.k - pc);
            let slice = packed.offsets[packed.slice(jc / NC, pc / KC)];
            let first = slice + panel0 * nr * kc;
            debug_assert!(first + panels * nr * kc <= slice + block_cols.div_ceil(nr) * nr * kc);
            let dst_col = start - cols.start;
            let shared = Shared {
                isa,
                lhs,
                kc,
                packed_b: &packed.data[first..first + panels * nr * kc],
                jc: dst_col,
                nc: end - start,
                load_c: accumulate || pc > depth.start,
                bias: if pc + kc >= depth.end {
                    bias.map(|b| &b[dst_col..dst_col + (end - start)])
                } else {
                    None
                },
                pc: pc - depth.start,
            };
            bands(dst.reborrow(), 0, shared, threads);
        }
        start = end;
    }
}

/// Splits `dst` (rows `row0 ..` of the whole `C`) into `parts` bands of whole tiles.
fn bands(dst: Dst<'_>, row0: usize, shared: Shared<'_>, parts: usize) {
    let mr = shared.isa.tile().0;
    if parts <= 1 {
        band(dst, row0, shared);
        return;
    }
    let first = parts / 2;
    let mid = (dst.rows * first / parts)
        .next_multiple_of(mr)
        .min(dst.rows);
    let (top, bottom) = dst.split_rows(mid);
    rayon::join(
        || bands(top, row0, shared, first),
        || bands(bottom, row0 + mid, shared, parts - first),
    );
}

/// One band of rows on this thread: pack its rows of `A` block by block, run the tiles.
fn band(mut dst: Dst<'_>, row0: usize, s: Shared<'_>) {
    let (mr, nr) = s.isa.tile();
    let mc = s.isa.mc();
    let mut a_buf = PACKED_A.take();
    for ic in (0..dst.rows).step_by(mc) {
        let rows = mc.min(dst.rows - ic);
        let packed_a = aligned(&mut a_buf, rows.div_ceil(mr) * mr * s.kc);
        pack_a(s.isa, s.lhs, row0 + ic, rows, s.pc, s.kc, mr, packed_a);
        for (pi, a_panel) in packed_a.chunks_exact(mr * s.kc).enumerate() {
            let i0 = pi * mr;
            for (pj, b_panel) in s.packed_b.chunks_exact(nr * s.kc).enumerate() {
                let j0 = pj * nr;
                let cols = nr.min(s.nc - j0);
                let bias = s.bias.map(|b| &b[j0..j0 + cols]);
                let tile = Tile {
                    row: ic + i0,
                    col: s.jc + j0,
                    rows: mr.min(rows - i0),
                    cols,
                };
                x86::run(
                    s.isa, s.kc, a_panel, b_panel, &mut dst, tile, s.load_c, bias,
                );
            }
        }
    }
    PACKED_A.set(a_buf);
}

/// The block of `B` one packing covers: depths `p0 .. p0 + kc` and columns `j0 .. j0 + nc`,
/// in panels of `nr` columns.
#[derive(Clone, Copy, Debug)]
struct BBlock {
    p0: usize,
    kc: usize,
    j0: usize,
    nc: usize,
    nr: usize,
}

impl BBlock {
    /// Depths `p0 .. p0 + kc` of the columns `j0 .. j0 + nc`, in panels of `nr`.
    fn new(j0: usize, nc: usize, p0: usize, kc: usize, nr: usize) -> Self {
        Self { p0, kc, j0, nc, nr }
    }
}

/// [`pack_b`] with the panels shared out among `threads` threads.
fn pack_b_parallel(isa: Isa, rhs: Rhs<'_>, block: BBlock, out: &mut [f32], threads: usize) {
    let BBlock { kc, j0, nc, nr, .. } = block;
    let panels = nc.div_ceil(nr);
    if threads <= 1 || panels < 2 {
        pack_b(isa, rhs, block, out);
        return;
    }
    let first = panels / 2;
    let (left, right) = out.split_at_mut(first * nr * kc);
    let split = first * nr;
    let (left_block, right_block) = (
        BBlock { nc: split, ..block },
        BBlock {
            j0: j0 + split,
            nc: nc - split,
            ..block
        },
    );
    rayon::join(
        || pack_b(isa, rhs, left_block, left),
        || pack_b(isa, rhs, right_block, right),
    );
}

/// Where a register tile lands in `C`; `rows ≤ MR`, `cols ≤ NR`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tile {
    pub(crate) row: usize,
    pub(crate) col: usize,
    pub(crate) rows: usize,
    pub(crate) cols: usize,
}

fn finish_without_products(
    dst: &mut Dst<'_>,
    jc: usize,
    nc: usize,
    bias: Option<&[f32]>,
    accumulate: bool,
) {
    for i in 0..dst.rows {
        let row = &mut dst.data[i * dst.stride + jc..i * dst.stride + jc + nc];
        if !accumulate {
            row.fill(0.0);
        }
        if let Some(b) = bias {
            for (o, b) in row.iter_mut().zip(&b[jc..jc + nc]) {
                *o += b;
            }
        }
    }
}

/// Packs rows `i0 .. i0 + rows` and depths `p0 .. p0 + kc` of `A` into panels of `mr` rows:
/// panel `q` holds, for each depth, the `mr` values of its rows (zero past the last row).
#[allow(clippy::too_many_arguments, reason = "the block's bounds")]
fn pack_a(
    isa: Isa,
    lhs: Lhs<'_>,
    i0: usize,
    rows: usize,
    p0: usize,
    kc: usize,
    mr: usize,
    out: &mut [f32],
) {
    for (q, panel) in out.chunks_exact_mut(mr * kc).enumerate() {
        let done = if isa == Isa::Avx512 {
            let valid = mr.min(rows - q * mr);
            let first = i0 + q * mr;
            x86::pack_a_avx512(lhs.data, lhs.stride, first, valid, mr, p0, kc, panel)
        } else {
            0
        };
        if done == kc {
            continue;
        }
        let (p0, kc, panel) = (p0 + done, kc - done, &mut panel[done * mr..]);
        for r in 0..mr {
            let i = q * mr + r;
            if i < rows {
                let start = (i0 + i) * lhs.stride + p0;
                let src = &lhs.data[start..start + kc];
                for (p, &v) in src.iter().enumerate() {
                    panel[p * mr + r] = v;
                }
            } else {
                for p in 0..kc {
                    panel[p * mr + r] = 0.0;
                }
            }
        }
    }
}

/// Packs `block` of `B` into panels of `nr` columns: panel `q` holds, for each depth, `nr`
/// values (zero past the last column).
fn pack_b(isa: Isa, rhs: Rhs<'_>, block: BBlock, out: &mut [f32]) {
    let BBlock { p0, kc, j0, nc, nr } = block;
    for (q, panel) in out.chunks_exact_mut(nr * kc).enumerate() {
        let first = j0 + q * nr;
        let width = nr.min(nc - q * nr);
        match rhs {
            Rhs::Transposed { w, stride } => {
                let done = if isa == Isa::Avx512 {
                    x86::pack_b_transposed_avx512(w, stride, first, width, p0, kc, panel)
                } else {
                    0
                };
                let (p0, kc, panel) = (p0 + done, kc - done, &mut panel[done * nr..]);
                for c in 0..nr {
                    if c < width {
                        let start = (first + c) * stride + p0;
                        for (p, &v) in w[start..start + kc].iter().enumerate() {
                            panel[p * nr + c] = v;
                        }
                    } else {
                        for p in 0..kc {
                            panel[p * nr + c] = 0.0;
                        }
                    }
                }
            }
            Rhs::Plain { b, stride } => {
                for (p, dst) in panel.chunks_exact_mut(nr).enumerate() {
                    let start = (p0 + p) * stride + first;
                    dst[..width].copy_from_slice(&b[start..start + width]);
                    dst[width..].fill(0.0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use alloc::{format, vec};
    use std::eprintln;

    use super::*;

    fn filled(len: usize, seed: u32) -> Vec<f32> {
        crate::Mat::pseudo_random(1, len, seed).data().to_vec()
    }

    /// The products in f64, from the definition.
    #[allow(clippy::too_many_arguments, reason = "a test oracle")]
    fn reference(
        n: usize,
        m: usize,
        k: usize,
        a: &[f32],
        a_stride: usize,
        b: &[f32],
        transposed: bool,
        b_stride: usize,
        bias: Option<&[f32]>,
        start: &[f32],
        stride: usize,
        accumulate: bool,
    ) -> Vec<f64> {
        let mut out = vec![0.0f64; n * m];
        for i in 0..n {
            for j in 0..m {
                let mut s = if accumulate {
                    f64::from(start[i * stride + j])
                } else {
                    0.0
                };
                for p in 0..k {
                    let bv = if transposed {
                        b[j * b_stride + p]
                    } else {
                        b[p * b_stride + j]
                    };
                    s += f64::from(a[i * a_stride + p]) * f64::from(bv);
                }
                if let Some(bias) = bias {
                    s += f64::from(bias[j]);
                }
                out[i * m + j] = s;
            }
        }
        out
    }

    fn isas() -> Vec<Isa> {
        [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .filter(|i| i.available())
            .collect()
    }

    /// Every available kernel, on shapes with partial tiles and slices in every direction,
    /// strided operands, both storage orders of `B`, with and without bias and
    /// accumulation, on one and two threads: within f32 rounding of the f64 products, and
    /// bit for bit the same across kernels and thread counts.
    #[test]
    fn kernels_agree_with_the_definition_and_each_other() {
        if isas().is_empty() {
            eprintln!("no x86 GEMM kernel on this CPU: the faer path is used instead");
            return;
        }
        let shapes = [
            (1, 1, 1),
            (13, 33, 17),
            (12, 32, 16),
            (25, 70, 300),
            (7, 5, 513),
            (100, 96, 64),
            (390, 40, 33),
        ];
        for (n, m, k) in shapes {
            for transposed in [true, false] {
                for (with_bias, accumulate) in [(false, false), (true, false), (true, true)] {
                    let a_stride = k + 3;
                    let a = filled(n * a_stride, 1);
                    let b_stride = if transposed { k + 5 } else { m + 2 };
                    let b_rows = if transposed { m } else { k };
                    let b = filled(b_rows * b_stride, 2);
                    let bias = with_bias.then(|| filled(m, 3));
                    let stride = m + 4;
                    let start = filled(n * stride, 4);
                    let want = reference(
                        n,
                        m,
                        k,
                        &a,
                        a_stride,
                        &b,
                        transposed,
                        b_stride,
                        bias.as_deref(),
                        &start,
                        stride,
                        accumulate,
                    );
                    let mut first: Option<Vec<f32>> = None;
                    for isa in isas() {
                        for threads in [1, 2] {
                            let mut out = start.clone();
                            let rhs = if transposed {
                                Rhs::Transposed {
                                    w: &b,
                                    stride: b_stride,
                                }
                            } else {
                                Rhs::Plain {
                                    b: &b,
                                    stride: b_stride,
                                }
                            };
                            let dst = Dst {
                                data: &mut out,
                                rows: n,
                                cols: m,
                                stride,
                            };
                            let lhs = Lhs {
                                data: &a,
                                stride: a_stride,
                            };
                            gemm(isa, dst, lhs, rhs, k, bias.as_deref(), accumulate, threads);
                            let case = format!(
                                "{isa:?} {threads}t {n}x{m}x{k} transposed {transposed} \
                                 bias {with_bias} acc {accumulate}"
                            );
                            for i in 0..n {
                                for j in 0..m {
                                    let (got, w) = (out[i * stride + j], want[i * m + j]);
                                    let tol = 1e-5 * (k as f64).sqrt().max(1.0) * 4.0;
                                    assert!(
                                        (f64::from(got) - w).abs() <= tol,
                                        "{case}: [{i},{j}] {got} vs {w}"
                                    );
                                }
                                // Padding columns are never written.
                                for j in m..stride {
                                    assert_eq!(
                                        out[i * stride + j],
                                        start[i * stride + j],
                                        "{case}"
                                    );
                                }
                            }
                            match &first {
                                None => first = Some(out),
                                Some(f) => assert!(f == &out, "{case}: differs bitwise"),
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn no_products_leave_the_bias() {
        for isa in isas() {
            let mut out = vec![5.0f32; 6];
            let dst = Dst {
                data: &mut out,
                rows: 2,
                cols: 3,
                stride: 3,
            };
            let lhs = Lhs {
                data: &[],
                stride: 0,
            };
            let rhs = Rhs::Plain { b: &[], stride: 3 };
            gemm(isa, dst, lhs, rhs, 0, Some(&[1.0, 2.0, 3.0]), false, 1);
            assert_eq!(out, [1.0, 2.0, 3.0, 1.0, 2.0, 3.0]);
        }
    }
}
