//! AVX512-BF16: `VDPBF16PS` register-blocked kernel, and the AVX-512 packer of `x` (also
//! used by the AMX backend).
//!
//! Micro-kernel: [`MR`] rows × [`NP`] panels of 16 output features in `MR · NP` zmm
//! accumulators. Per k-pair it loads one 64-byte line of each panel (the 16 features'
//! `(w[2q], w[2q+1])` pairs) and broadcasts each row's `(x[2q], x[2q+1])` pair as one
//! 32-bit lane, so one `VDPBF16PS` adds two products to 16 outputs.

use core::arch::x86_64::{
    __m256i, __m512, __m512bh, __m512i, __mmask16, _mm512_add_ps, _mm512_castps_si512,
    _mm512_cvtepu16_epi32, _mm512_cvtne2ps_pbh, _mm512_cvtneps_pbh, _mm512_dpbf16_ps,
    _mm512_loadu_ps, _mm512_loadu_si512, _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps,
    _mm512_or_si512, _mm512_set1_epi32, _mm512_setzero_ps, _mm512_shuffle_f32x4, _mm512_shuffle_ps,
    _mm512_slli_epi32, _mm512_storeu_si512, _mm512_unpackhi_ps, _mm512_unpacklo_ps,
};

use super::Avx512;
use crate::F32ViewMut;
use crate::convert::bf16_bits;
use crate::gemm::{Job, Lhs};
use crate::packed::{GROUP, KBLOCK, Line, PANEL, packed_a_lines};

/// Rows per micro-kernel.
const MR: usize = 8;
/// Panels (of 16 output features) per micro-kernel.
const NP: usize = 3;
/// Bytes of packed `x` per chunk: the chunk stays in L2 while every weight panel passes.
const CHUNK_BYTES: usize = 512 * 1024;

/// Rows of `x` per chunk for `k_blocks`: a multiple of 32, at least 32.
pub(crate) fn chunk_rows(k_blocks: usize) -> usize {
    (CHUNK_BYTES / (k_blocks.max(1) * 64) / 32).max(1) * 32
}

/// Packs the rows of `x` into `a` as [`crate::packed::pack_a_portable`] does, bit for bit,
/// converting 32 values per instruction.
pub(crate) fn pack_a(token: Avx512, x: &crate::F32View<'_>, k_blocks: usize, a: &mut [Line]) {
    let _ = token;
    // SAFETY: the token proves AVX512F and AVX512-BF16.
    unsafe { pack_a_avx512(x, k_blocks, a) }
}

#[target_feature(enable = "avx512f,avx512bf16")]
fn pack_a_avx512(x: &crate::F32View<'_>, k_blocks: usize, a: &mut [Line]) {
    for r in 0..x.rows() {
        let row = x.row(r).unwrap_or(&[]);
        let base = (r / GROUP) * k_blocks * GROUP + r % GROUP;
        for b in 0..k_blocks {
            let line = &mut a[base + b * GROUP];
            let start = b * KBLOCK;
            if let Some(src) = row.get(start..start + KBLOCK) {
                // SAFETY: `src` holds 32 f32 (two unaligned 64-byte loads); `line` is 64
                // bytes. `_mm512_cvtne2ps_pbh(hi, lo)` puts `lo` in the low 16 lanes.
                unsafe {
                    let lo = _mm512_loadu_ps(src.as_ptr());
                    let hi = _mm512_loadu_ps(src.as_ptr().add(16));
                    let packed: __m512i = core::mem::transmute(_mm512_cvtne2ps_pbh(hi, lo));
                    _mm512_storeu_si512(line.0.as_mut_ptr().cast(), packed);
                }
            } else {
                for (t, v) in line.0.iter_mut().enumerate() {
                    *v = row.get(start + t).map_or(0, |&x| bf16_bits(x));
                }
            }
        }
    }
}

/// `W = w` packed into `lines` (`per_panel` lines per panel of 16 output features), as
/// `PackedBf16::repack_rows` lays it out, bit for bit: per panel and k-block, the 16 rows'
/// 32 values are converted and their k-pairs transposed, 16 lines at a time.
pub(crate) fn pack_rows(
    token: Avx512,
    w: &crate::F32View<'_>,
    lines: &mut [Line],
    per_panel: usize,
) {
    let _ = token;
    // SAFETY: the token proves AVX512F and AVX512-BF16.
    unsafe { pack_rows_avx512(w, lines, per_panel) }
}

#[target_feature(enable = "avx512f,avx512bf16")]
fn pack_rows_avx512(w: &crate::F32View<'_>, lines: &mut [Line], per_panel: usize) {
    let (rows, cols) = (w.rows(), w.cols());
    for p in 0..rows.div_ceil(PANEL) {
        for b in 0..cols.div_ceil(KBLOCK) {
            // Row `n` of the panel as 16 k-pairs (32-bit lanes) of this k-block.
            let pairs: [__m512; 16] = core::array::from_fn(|n| {
                let Some(row) = w.row(PANEL * p + n) else {
                    return _mm512_setzero_ps();
                };
                let start = b * KBLOCK;
                let take = |from: usize| -> __m512 {
                    let m = mask(row.len().saturating_sub(from));
                    // SAFETY: masked lanes only: columns `from .. min(from + 16, len)`.
                    unsafe { _mm512_maskz_loadu_ps(m, row.as_ptr().wrapping_add(from)) }
                };
                let (lo, hi) = (take(start), take(start + 16));
                // SAFETY: same-size reinterpretation of 32 bf16 as 16 32-bit lanes.
                unsafe { core::mem::transmute::<__m512bh, __m512>(_mm512_cvtne2ps_pbh(hi, lo)) }
            });
            let transposed = transpose16(pairs);
            for (q, v) in transposed.iter().enumerate() {
                let at = p * per_panel + b * (KBLOCK / 2) + q;
                if let Some(line) = lines.get_mut(at) {
                    // SAFETY: `line` is 64 bytes.
                    unsafe {
                        _mm512_storeu_si512(line.0.as_mut_ptr().cast(), _mm512_castps_si512(*v))
                    };
                }
            }
        }
    }
}

/// `W = vᵀ` packed into `lines`, as `PackedBf16::repack_columns` lays it out, bit for bit:
/// each line interleaves 16 columns of two consecutive rows of `v` (one k-pair).
pub(crate) fn pack_columns(
    token: Avx512,
    v: &crate::F32View<'_>,
    lines: &mut [Line],
    per_panel: usize,
) {
    let _ = token;
    // SAFETY: the token proves AVX512F and AVX512-BF16.
    unsafe { pack_columns_avx512(v, lines, per_panel) }
}

#[target_feature(enable = "avx512f,avx512bf16")]
fn pack_columns_avx512(v: &crate::F32View<'_>, lines: &mut [Line], per_panel: usize) {
    let (rows, cols) = (v.rows(), v.cols());
    for q in 0..rows.div_ceil(2) {
        let (even, odd) = (v.row(2 * q), v.row(2 * q + 1));
        for p in 0..cols.div_ceil(PANEL) {
            let from = p * PANEL;
            let m = mask(cols - from);
            let half = |row: Option<&[f32]>| -> __m512i {
                let Some(row) = row else {
                    return _mm512_castps_si512(_mm512_setzero_ps());
                };
                // SAFETY: masked lanes only: columns `from .. min(from + 16, cols)`.
                let x = unsafe { _mm512_maskz_loadu_ps(m, row.as_ptr().wrapping_add(from)) };
                // SAFETY: same-size reinterpretation of 16 bf16.
                let h: __m256i = unsafe { core::mem::transmute(_mm512_cvtneps_pbh(x)) };
                _mm512_cvtepu16_epi32(h)
            };
            // Lane `n`: the even row's value in the low half, the odd row's in the high.
            let pair = _mm512_or_si512(half(even), _mm512_slli_epi32::<16>(half(odd)));
            if let Some(line) = lines.get_mut(p * per_panel + q) {
                // SAFETY: `line` is 64 bytes.
                unsafe { _mm512_storeu_si512(line.0.as_mut_ptr().cast(), pair) };
            }
        }
    }
}

/// Transposes 16 rows of 16 lanes: `out[c]` lane `r` is `rows[r]` lane `c`.
#[target_feature(enable = "avx512f")]
fn transpose16(rows: [__m512; 16]) -> [__m512; 16] {
    // Pairs of rows interleaved within each 128-bit lane …
    let t: [__m512; 16] = core::array::from_fn(|i| {
        let (a, b) = (rows[i & !1], rows[i | 1]);
        if i % 2 == 0 {
            _mm512_unpacklo_ps(a, b)
        } else {
            _mm512_unpackhi_ps(a, b)
        }
    });
    // … 4 × 4 blocks transposed within each lane …
    let mut u = [_mm512_setzero_ps(); 16];
    for j in 0..4 {
        u[4 * j] = _mm512_shuffle_ps::<0x44>(t[4 * j], t[4 * j + 2]);
        u[4 * j + 1] = _mm512_shuffle_ps::<0xEE>(t[4 * j], t[4 * j + 2]);
        u[4 * j + 2] = _mm512_shuffle_ps::<0x44>(t[4 * j + 1], t[4 * j + 3]);
        u[4 * j + 3] = _mm512_shuffle_ps::<0xEE>(t[4 * j + 1], t[4 * j + 3]);
    }
    // … and the 4 × 4 grid of 128-bit lanes transposed.
    let mut out = [_mm512_setzero_ps(); 16];
    for q in 0..4 {
        let x0 = _mm512_shuffle_f32x4::<0x44>(u[q], u[4 + q]);
        let x1 = _mm512_shuffle_f32x4::<0xEE>(u[q], u[4 + q]);
        let y0 = _mm512_shuffle_f32x4::<0x44>(u[8 + q], u[12 + q]);
        let y1 = _mm512_shuffle_f32x4::<0xEE>(u[8 + q], u[12 + q]);
        out[q] = _mm512_shuffle_f32x4::<0x88>(x0, y0);
        out[4 + q] = _mm512_shuffle_f32x4::<0xDD>(x0, y0);
        out[8 + q] = _mm512_shuffle_f32x4::<0x88>(x1, y1);
        out[12 + q] = _mm512_shuffle_f32x4::<0xDD>(x1, y1);
    }
    out
}

/// Where a micro-kernel writes: rows `row0..row0 + rows` and columns `col0..col0 + cols`
/// of the output buffer `data` (row stride `stride`), already bounds-checked.
struct Tile<'b> {
    data: &'b mut [f32],
    stride: usize,
    row0: usize,
    col0: usize,
    rows: usize,
    cols: usize,
}

impl Tile<'_> {
    /// `true` when every row `row0 + i`, `i < rows`, holds columns `col0..col0 + cols`.
    fn in_bounds(&self) -> bool {
        self.rows == 0
            || (self.row0 + self.rows - 1)
                .checked_mul(self.stride)
                .and_then(|o| o.checked_add(self.col0 + self.cols))
                .is_some_and(|end| end <= self.data.len())
    }
}

pub(crate) fn gemm(token: Avx512, job: &Job<'_>, out: F32ViewMut<'_>) {
    in_packed_chunks(token, job, out, |a, rows, r0, out| {
        multiply(token, job, a, rows, r0, out);
    });
}

/// `multiply(a, rows, r0, out)` over `job`'s rows of `x` packed: at once when they were
/// packed beforehand, else chunk by chunk (rows `r0 .. r0 + rows`, packed into one buffer
/// that stays in L2 while the weight panels pass over it). The AMX backend shares it.
pub(crate) fn in_packed_chunks(
    token: Avx512,
    job: &Job<'_>,
    mut out: F32ViewMut<'_>,
    mut multiply: impl FnMut(&[Line], usize, usize, F32ViewMut<'_>),
) {
    let kb = job.kb;
    match job.x {
        Lhs::Packed(a) => multiply(a.lines(), a.rows(), 0, out),
        Lhs::Rows(x) => {
            let mc = chunk_rows(kb);
            let lines = packed_a_lines(mc.min(x.rows()), kb);
            // This thread's buffer, taken for the call and put back: a model's Linear
            // layers would otherwise allocate (and fault in) half a MiB per call.
            let mut buffer = PACKED_X.take();
            if buffer.len() < lines {
                buffer.resize(lines, Line::ZERO);
            }
            let a = &mut buffer[..lines];
            for r0 in (0..x.rows()).step_by(mc) {
                let xc = x.sub_rows(r0, mc);
                pack_a(token, &xc, kb, a);
                multiply(a, xc.rows(), r0, out.reborrow());
            }
            PACKED_X.set(buffer);
        }
    }
}

std::thread_local! {
    /// The packed chunk of `x` of [`in_packed_chunks`], reused by this thread's next call.
    static PACKED_X: core::cell::Cell<alloc::vec::Vec<Line>> =
        const { core::cell::Cell::new(alloc::vec::Vec::new()) };
}

/// Rows `r0 .. r0 + rows` of `out` from the packed rows `a` (their first `rows`).
fn multiply(
    token: Avx512,
    job: &Job<'_>,
    a: &[Line],
    rows: usize,
    r0: usize,
    mut out: F32ViewMut<'_>,
) {
    let kb = job.kb;
    let per_panel = job.w.lines_per_panel();
    let cols = out.cols();
    let panels_used = cols.div_ceil(PANEL);
    let b_all = job.weight_lines();
    // Unreachable: the checks in `gemm.rs` guarantee the panels and k-blocks exist.
    if panels_used == 0 || (panels_used - 1) * per_panel + kb * (KBLOCK / 2) > b_all.len() {
        return;
    }
    let (data, stride) = out.raw();
    for p0 in (0..panels_used).step_by(NP) {
        let np = NP.min(panels_used - p0);
        let b = &b_all[p0 * per_panel..];
        let c0 = p0 * PANEL;
        let ccols = (np * PANEL).min(cols - c0);
        let bias = job.bias.map(|bias| &bias[c0..c0 + ccols]);
        for rb in (0..rows).step_by(MR) {
            let mut tile = Tile {
                data: &mut *data,
                stride,
                row0: r0 + rb,
                col0: c0,
                rows: MR.min(rows - rb),
                cols: ccols,
            };
            if !tile.in_bounds() {
                continue; // unreachable: the view's shape covers every output row
            }
            let rows_a: [usize; MR] = core::array::from_fn(|i| {
                let r = rb + if rb + i < rows { i } else { 0 };
                (r / GROUP) * kb * GROUP + r % GROUP
            });
            if rows_a.iter().any(|&l| l + (kb - 1) * GROUP >= a.len()) {
                continue; // unreachable: `a` holds every packed row
            }
            // SAFETY: the token proves AVX512F and AVX512-BF16; `tile` is in bounds;
            // every row's lines `rows_a[i] + 16·blk` (blk < kb) are in `a`; panel `j < np`
            // of `b` starts at `j·per_panel` and holds `16·kb` lines from there (checked
            // above).
            unsafe {
                match np {
                    1 => micro::<1>(
                        a,
                        &rows_a,
                        b,
                        per_panel,
                        kb,
                        &mut tile,
                        bias,
                        job.accumulate,
                    ),
                    2 => micro::<2>(
                        a,
                        &rows_a,
                        b,
                        per_panel,
                        kb,
                        &mut tile,
                        bias,
                        job.accumulate,
                    ),
                    _ => micro::<NP>(
                        a,
                        &rows_a,
                        b,
                        per_panel,
                        kb,
                        &mut tile,
                        bias,
                        job.accumulate,
                    ),
                }
            }
        }
    }
    let _ = token;
}

/// Lanes of the first `n` (≤ 16) columns.
fn mask(n: usize) -> __mmask16 {
    if n >= 16 { 0xffff } else { (1u16 << n) - 1 }
}

/// # Safety
/// AVX512F and AVX512-BF16 must be available; `tile` in bounds (see [`Tile::in_bounds`])
/// with `tile.cols ≤ P·16`; `a[rows_a[i] + 16·blk]` in bounds for `blk < kb`; `b` holds
/// `P` panels `per_panel` lines apart, each with `16·kb` lines from its start; `bias`, if
/// any, holds `tile.cols` values.
#[target_feature(enable = "avx512f,avx512bf16")]
#[allow(
    clippy::too_many_arguments,
    reason = "one micro-kernel call, all of it needed"
)]
unsafe fn micro<const P: usize>(
    a: &[Line],
    rows_a: &[usize; MR],
    b: &[Line],
    per_panel: usize,
    kb: usize,
    tile: &mut Tile<'_>,
    bias: Option<&[f32]>,
    accumulate: bool,
) {
    let mut acc = [[_mm512_setzero_ps(); P]; MR];
    let a_ptr = a.as_ptr();
    let b_ptr = b.as_ptr();
    for blk in 0..kb {
        // Each row's line for this k-block (in bounds by the contract; `wrapping_add`
        // keeps the address computation itself safe).
        let a_lines: [*const i32; MR] =
            core::array::from_fn(|i| a_ptr.wrapping_add(rows_a[i] + blk * GROUP).cast());
        for q in 0..KBLOCK / 2 {
            let wv: [__m512bh; P] = core::array::from_fn(|j| {
                // SAFETY: line `j·per_panel + 16·blk + q` of `b` exists (contract).
                unsafe {
                    let line = b_ptr.add(j * per_panel + blk * (KBLOCK / 2) + q);
                    core::mem::transmute::<__m512i, __m512bh>(_mm512_loadu_si512(line.cast()))
                }
            });
            for i in 0..MR {
                // SAFETY: the row's line for this k-block holds 16 k-pairs (i32 each).
                let pair = unsafe { a_lines[i].add(q).read() };
                // SAFETY: same-size plain-data reinterpretation of 32 bf16.
                let xv: __m512bh = unsafe { core::mem::transmute(_mm512_set1_epi32(pair)) };
                for j in 0..P {
                    acc[i][j] = _mm512_dpbf16_ps(acc[i][j], xv, wv[j]);
                }
            }
        }
    }
    let out_ptr = tile.data.as_mut_ptr();
    for (i, acc_row) in acc.iter().enumerate().take(tile.rows) {
        let row = (tile.row0 + i) * tile.stride + tile.col0;
        for (j, &v) in acc_row.iter().enumerate() {
            let c = j * PANEL;
            if c >= tile.cols {
                break;
            }
            let m = mask(tile.cols - c);
            // SAFETY: columns `c..c + lanes(m)` of this row are in bounds (contract);
            // masked-off lanes are neither read nor written.
            unsafe {
                let mut v: __m512 = v;
                if let Some(bias) = bias {
                    v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(m, bias.as_ptr().add(c)));
                }
                let dst = out_ptr.add(row + c);
                if accumulate {
                    v = _mm512_add_ps(_mm512_maskz_loadu_ps(m, dst), v);
                }
                _mm512_mask_storeu_ps(dst, m, v);
            }
        }
    }
}

/// `out[i][j] += bias[j]` for the 32 × 32 block at `out[offset..]` (row stride `stride`):
/// the AMX kernel's epilogue when it accumulates into `out` and there is a bias.
pub(crate) fn add_bias_32x32(token: Avx512, out: &mut [f32], stride: usize, bias: &[f32]) {
    let _ = token;
    // SAFETY: the token proves AVX512F.
    unsafe { add_bias_avx512(out, stride, bias) }
}

#[target_feature(enable = "avx512f")]
fn add_bias_avx512(out: &mut [f32], stride: usize, bias: &[f32]) {
    let Some(bias) = bias.get(..32) else {
        return;
    };
    for i in 0..32 {
        if let Some(row) = out.get_mut(i * stride..i * stride + 32) {
            for (d, b) in row.iter_mut().zip(bias) {
                *d += b;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use alloc::vec;
    use alloc::vec::Vec;
    use std::println;

    use super::*;
    use crate::F32View;
    use crate::packed::pack_a_portable;

    /// The hardware conversion (`VCVTNE2PS2BF16`) and the crate's scalar convention agree
    /// bit for bit, on random bit patterns (subnormals, infinities and NaNs included).
    #[test]
    fn simd_packer_matches_the_scalar_convention_bit_for_bit() {
        let Some(token) = Avx512::new() else {
            println!("skipped: this CPU lacks AVX512F or AVX512-BF16");
            return;
        };
        let (rows, k, stride) = (37, 70, 75);
        let mut state = 0x2545_f491_u32;
        let mut data: Vec<f32> = (0..rows * stride)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                f32::from_bits(state)
            })
            .collect();
        data[..8].copy_from_slice(&[
            1e-40,
            -1e-40,
            f32::NAN,
            f32::INFINITY,
            f32::MAX,
            f32::MIN_POSITIVE,
            -0.0,
            1.0 + 1.0 / 256.0,
        ]);
        let x = F32View::with_row_stride(&data, rows, k, stride).expect("view");
        let kb = k.div_ceil(KBLOCK);
        let n = packed_a_lines(rows, kb);
        let (mut simd, mut scalar) = (vec![Line::ZERO; n], vec![Line::ZERO; n]);
        pack_a(token, &x, kb, &mut simd);
        pack_a_portable(&x, kb, &mut scalar);
        assert_eq!(simd, scalar);
    }
}
