//! AVX2 + FMA: bf16 widened to f32 (exactly: a shift or a mask), then f32 multiply-adds —
//! the f32 GEMM's register tile with the weight held in bf16.
//!
//! Blocking, for each chunk of [`MC`] rows of `x` and each slice of [`KC`] k (counted from
//! the product's first k):
//! * the chunk's rows of that slice are rounded to bf16 and widened back to f32 into a
//!   row-major block (`MC × KC` f32, 192 KiB: it stays in L2); rows packed beforehand
//!   ([`Lhs::Packed`]) are only widened;
//! * for each weight panel of 16 output features, the slice's `KC / 2` VNNI lines are
//!   widened into [`Wide`] rows (16 f32 per k, 16 KiB: it stays in L1), a 32-bit lane
//!   `(w[2q], w[2q+1])` giving the even k by `<< 16` and the odd k by `& 0xFFFF_0000`;
//! * every [`MR`]-row tile of the chunk then runs the micro-kernel against that panel:
//!   `MR × 16` outputs in 12 ymm accumulators, one broadcast of `x` per row and two loads
//!   of the panel per k.
//!
//! The accumulators start from `out` (when accumulating, or on every slice after the
//! first) or zero, take the slice's products in k order, one fused multiply-add each, and
//! get the bias after the last slice. So an output sums `out₀ + Σₖ x̃ₖ w̃ₖ + b` in the same
//! order wherever it sits (tile, chunk, thread part, column block): one call and its
//! blocks or thread parts agree bit for bit.

use core::arch::x86_64::{
    __m256, __m256i, _mm_loadu_si128, _mm256_add_epi32, _mm256_add_ps, _mm256_and_si256,
    _mm256_andnot_si256, _mm256_blendv_epi8, _mm256_broadcast_ss, _mm256_castps_si256,
    _mm256_castsi256_ps, _mm256_cmpeq_epi32, _mm256_cmpgt_epi32, _mm256_cvtepu16_epi32,
    _mm256_fmadd_ps, _mm256_load_ps, _mm256_loadu_ps, _mm256_loadu_si256, _mm256_maskload_ps,
    _mm256_maskstore_ps, _mm256_or_si256, _mm256_packus_epi32, _mm256_permute4x64_epi64,
    _mm256_set1_epi32, _mm256_setr_epi32, _mm256_setzero_ps, _mm256_setzero_si256,
    _mm256_slli_epi32, _mm256_srli_epi32, _mm256_store_ps, _mm256_storeu_ps, _mm256_storeu_si256,
};

use super::Avx2;
use crate::F32ViewMut;
use crate::convert::{bf16_bits, bits_to_f32};
use crate::gemm::{Job, Lhs};
use crate::packed::{GROUP, KBLOCK, Line, PANEL};

/// Rows per micro-kernel tile (with 16 columns: 12 of the 16 ymm registers).
const MR: usize = 6;
/// k per slice: a widened panel slice is `KC × 16` f32 (16 KiB, L1).
const KC: usize = 256;
/// Rows per chunk: the widened block of `x` is `MC × KC` f32 (192 KiB, Zen 3's L2 is
/// 512 KiB). A multiple of [`MR`].
const MC: usize = 32 * MR;

/// One k of a widened weight panel: the 16 features' values, one cache line.
#[repr(C, align(64))]
#[derive(Clone, Copy)]
struct Wide([f32; PANEL]);

/// The crate's bf16 rounding (`convert::bf16_bits`) of 8 lanes, returned widened back to
/// f32 (the bf16 bits in the high half of each lane, the low half zero): nearest, ties to
/// even; zeros and subnormals to a zero of the same sign; infinities kept; NaNs quietened.
#[inline]
#[target_feature(enable = "avx2")]
fn round8(x: __m256) -> __m256i {
    let bits = _mm256_castps_si256(x);
    let lsb = _mm256_and_si256(_mm256_srli_epi32::<16>(bits), _mm256_set1_epi32(1));
    // No overflow (the same argument as the scalar rounding): at most 0xFF80_7FFF.
    let rounded = _mm256_add_epi32(_mm256_add_epi32(bits, _mm256_set1_epi32(0x7fff)), lsb);
    let exponent = _mm256_and_si256(bits, _mm256_set1_epi32(0x7f80_0000));
    let zero_exponent = _mm256_cmpeq_epi32(exponent, _mm256_setzero_si256());
    let max_exponent = _mm256_cmpeq_epi32(exponent, _mm256_set1_epi32(0x7f80_0000));
    let no_mantissa = _mm256_cmpeq_epi32(
        _mm256_and_si256(bits, _mm256_set1_epi32(0x007f_ffff)),
        _mm256_setzero_si256(),
    );
    // Infinities and NaNs: truncated, with the quiet bit set for NaNs.
    let quiet = _mm256_andnot_si256(no_mantissa, _mm256_set1_epi32(0x0040_0000));
    let special = _mm256_or_si256(bits, quiet);
    let sign = _mm256_and_si256(bits, _mm256_set1_epi32(i32::MIN));
    let v = _mm256_blendv_epi8(rounded, special, max_exponent);
    let v = _mm256_blendv_epi8(v, sign, zero_exponent);
    _mm256_and_si256(v, _mm256_set1_epi32(0xffff_0000_u32 as i32))
}

/// `src` rounded to bf16 and widened back into `dst` (the same length), 8 at a time.
#[target_feature(enable = "avx2")]
fn round_row(src: &[f32], dst: &mut [f32]) {
    let mut s = src.chunks_exact(8);
    let mut d = dst.chunks_exact_mut(8);
    for (s8, d8) in (&mut s).zip(&mut d) {
        // SAFETY: `s8` and `d8` hold 8 f32 each (unaligned loads and stores).
        unsafe {
            let v = round8(_mm256_loadu_ps(s8.as_ptr()));
            _mm256_storeu_ps(d8.as_mut_ptr(), _mm256_castsi256_ps(v));
        }
    }
    for (x, y) in s.remainder().iter().zip(d.into_remainder()) {
        *y = bits_to_f32(bf16_bits(*x));
    }
}

/// 32 bf16 widened to f32 into `dst` (32 values).
#[inline]
#[target_feature(enable = "avx2")]
fn widen_line(line: &Line, dst: &mut [f32; KBLOCK]) {
    for (h, d8) in dst.chunks_exact_mut(8).enumerate() {
        // SAFETY: `line` holds 32 u16 (64 bytes): the 16 bytes at `16·h`, `h < 4`, are in
        // it; `d8` holds 8 f32.
        unsafe {
            let bits = _mm_loadu_si128(line.0.as_ptr().add(8 * h).cast());
            let v = _mm256_slli_epi32::<16>(_mm256_cvtepu16_epi32(bits));
            _mm256_storeu_ps(d8.as_mut_ptr(), _mm256_castsi256_ps(v));
        }
    }
}

/// A panel's VNNI lines widened: line `q` gives `wide[2q]` (the even k) and `wide[2q + 1]`
/// (the odd k), each the 16 features' values.
#[target_feature(enable = "avx2")]
fn widen_panel(lines: &[Line], wide: &mut [Wide]) {
    let high = _mm256_set1_epi32(0xffff_0000_u32 as i32);
    for (line, pair) in lines.iter().zip(wide.chunks_exact_mut(2)) {
        let [even, odd] = pair else {
            continue; // unreachable: `chunks_exact(2)`
        };
        for h in 0..2 {
            // SAFETY: `line` is 64 bytes (two 32-byte halves: features 8h .. 8h + 8);
            // `even` and `odd` hold 16 f32, 64-byte aligned, so `8h` starts an aligned
            // 32-byte half.
            unsafe {
                let v = _mm256_loadu_si256(line.0.as_ptr().add(16 * h).cast());
                let e = _mm256_castsi256_ps(_mm256_slli_epi32::<16>(v));
                let o = _mm256_castsi256_ps(_mm256_and_si256(v, high));
                _mm256_store_ps(even.0.as_mut_ptr().add(8 * h), e);
                _mm256_store_ps(odd.0.as_mut_ptr().add(8 * h), o);
            }
        }
    }
}

/// Packs the rows of `x` into `a` as [`crate::packed::pack_a_portable`] does, bit for bit
/// (the rounding 8 values at a time): the packer of [`PackedRows`](crate::PackedRows) for
/// this backend.
pub(crate) fn pack_a(token: Avx2, x: &crate::F32View<'_>, k_blocks: usize, a: &mut [Line]) {
    let _ = token;
    // SAFETY: the token proves AVX2 (and FMA).
    unsafe { pack_a_avx2(x, k_blocks, a) }
}

#[target_feature(enable = "avx2")]
fn pack_a_avx2(x: &crate::F32View<'_>, k_blocks: usize, a: &mut [Line]) {
    for r in 0..x.rows() {
        let row = x.row(r).unwrap_or(&[]);
        let base = (r / GROUP) * k_blocks * GROUP + r % GROUP;
        for b in 0..k_blocks {
            let Some(line) = a.get_mut(base + b * GROUP) else {
                return; // unreachable: `a` holds `packed_a_lines(rows, k_blocks)` lines
            };
            let start = b * KBLOCK;
            if let Some(src) = row.get(start..start + KBLOCK) {
                for (h, s16) in src.chunks_exact(16).enumerate() {
                    // SAFETY: `s16` holds 16 f32 (two unaligned loads); the 32 bytes at
                    // `32·h`, `h < 2`, are in the 64-byte `line`.
                    unsafe {
                        let lo = _mm256_srli_epi32::<16>(round8(_mm256_loadu_ps(s16.as_ptr())));
                        let hi =
                            _mm256_srli_epi32::<16>(round8(_mm256_loadu_ps(s16.as_ptr().add(8))));
                        // Per 128-bit lane: lo₀..₃ hi₀..₃ | lo₄..₇ hi₄..₇, reordered to
                        // lo₀..₇ hi₀..₇ (every value fits 16 bits: no saturation).
                        let packed =
                            _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packus_epi32(lo, hi));
                        _mm256_storeu_si256(line.0.as_mut_ptr().add(16 * h).cast(), packed);
                    }
                }
            } else {
                for (t, v) in line.0.iter_mut().enumerate() {
                    *v = row.get(start + t).map_or(0, |&x| bf16_bits(x));
                }
            }
        }
    }
}

/// A thread's buffers: the widened block of `x` (`MC × KC`) and the widened panel slice
/// (`KC` rows).
#[derive(Default)]
struct Scratch {
    block: alloc::vec::Vec<f32>,
    wide: alloc::vec::Vec<Wide>,
}

std::thread_local! {
    /// This thread's [`Scratch`], taken for a call and put back: a model's Linear layers
    /// would otherwise allocate (and fault in) 208 KiB per call, and an attention tile's
    /// small products would clear 16 KiB each.
    static SCRATCH: core::cell::Cell<Scratch> = const {
        core::cell::Cell::new(Scratch {
            block: alloc::vec::Vec::new(),
            wide: alloc::vec::Vec::new(),
        })
    };
}

pub(crate) fn gemm(token: Avx2, job: &Job<'_>, out: F32ViewMut<'_>) {
    let _ = token;
    // SAFETY: the token proves AVX2 and FMA.
    unsafe { gemm_avx2(job, out) }
}

#[target_feature(enable = "avx2,fma")]
fn gemm_avx2(job: &Job<'_>, mut out: F32ViewMut<'_>) {
    let (rows, k) = match job.x {
        Lhs::Rows(x) => (x.rows(), x.cols()),
        Lhs::Packed(a) => (a.rows(), a.cols()),
    };
    let cols = out.cols();
    if rows == 0 || cols == 0 || k == 0 {
        return; // unreachable: `Kernel::run` sends these to the portable backend
    }
    let per_panel = job.w.lines_per_panel();
    let panels = cols.div_ceil(PANEL);
    let lines = job.weight_lines();
    // Unreachable: the checks in `gemm.rs` guarantee the panels and the k exist.
    if (panels - 1) * per_panel + k.div_ceil(2) > lines.len() || job.kb * KBLOCK < k {
        return;
    }
    let (data, stride) = out.raw();
    // Unreachable: the view's shape covers every output row.
    if (rows - 1)
        .checked_mul(stride)
        .and_then(|o| o.checked_add(cols))
        .is_none_or(|end| end > data.len())
    {
        return;
    }
    let mut scratch = SCRATCH.take();
    let Scratch { block, wide } = &mut scratch;
    if block.len() < MC * KC {
        block.resize(MC * KC, 0.0);
    }
    if wide.len() < KC {
        wide.resize(KC, Wide([0.0; PANEL]));
    }
    for ic in (0..rows).step_by(MC) {
        let mc = MC.min(rows - ic);
        for pc in (0..k).step_by(KC) {
            let kc = KC.min(k - pc);
            // Row stride of the block: whole k-blocks, so packed lines widen in place.
            let lda = kc.next_multiple_of(KBLOCK);
            fill_block(job, ic, mc, pc, kc, lda, block);
            let load_c = job.accumulate || pc > 0;
            let last = pc + kc == k;
            for p in 0..panels {
                let first = p * per_panel + pc / 2;
                widen_panel(&lines[first..first + kc.div_ceil(2)], wide);
                let c0 = p * PANEL;
                let nc = PANEL.min(cols - c0);
                let bias = if last {
                    job.bias.map(|b| &b[c0..c0 + nc])
                } else {
                    None
                };
                for i0 in (0..mc).step_by(MR) {
                    let mr = MR.min(mc - i0);
                    // Rows past the chunk's last read its first row; never stored.
                    let a: [*const f32; MR] = core::array::from_fn(|r| {
                        let r = if r < mr { i0 + r } else { i0 };
                        block[r * lda..].as_ptr()
                    });
                    let c = data[(ic + i0) * stride + c0..].as_mut_ptr();
                    // SAFETY: AVX2 and FMA are enabled here. Each `a[r]` starts a block row
                    // of `lda ≥ kc` values (`block` holds `MC · KC ≥ mc · lda`); `wide`
                    // holds `KC ≥ kc` rows; output rows `ic + i0 .. ic + i0 + mr` hold
                    // columns `c0 .. c0 + nc` (`(rows − 1)·stride + cols ≤ data.len()`,
                    // checked above); `bias` has `nc` values.
                    unsafe {
                        micro(kc, a, wide.as_ptr(), c, stride, mr, nc, load_c, bias);
                    }
                }
            }
        }
    }
    SCRATCH.set(scratch);
}

/// Rows `ic .. ic + mc` of the product's `x`, k `pc .. pc + kc`, as f32 rounded to bf16,
/// into `block` (row `i` at `i · lda`, `lda` a multiple of 32 at least `kc`).
#[target_feature(enable = "avx2")]
fn fill_block(
    job: &Job<'_>,
    ic: usize,
    mc: usize,
    pc: usize,
    kc: usize,
    lda: usize,
    block: &mut [f32],
) {
    for (i, dst) in block.chunks_exact_mut(lda).take(mc).enumerate() {
        match job.x {
            Lhs::Rows(x) => {
                let row = x.row(ic + i).unwrap_or(&[]);
                let src = row.get(pc..pc + kc).unwrap_or(&[]);
                round_row(src, &mut dst[..src.len()]);
            }
            Lhs::Packed(a) => {
                // Row `r`'s line of k-block `b`: see `packed.rs`.
                let r = ic + i;
                let base = (r / GROUP) * job.kb * GROUP + r % GROUP;
                let b0 = pc / KBLOCK;
                for (j, chunk) in dst.chunks_exact_mut(KBLOCK).enumerate() {
                    let (Some(line), Ok(chunk)) = (
                        a.lines().get(base + (b0 + j) * GROUP),
                        <&mut [f32; KBLOCK]>::try_from(chunk),
                    ) else {
                        break; // unreachable: `a` holds every row's k-blocks
                    };
                    widen_line(line, chunk);
                }
            }
        }
    }
}

/// Lanes `0 .. n` of an 8-lane mask (`n` may exceed 8), as `maskload` wants it.
#[inline]
#[target_feature(enable = "avx2")]
fn mask(n: usize) -> __m256i {
    let n = n.min(8) as i32;
    _mm256_cmpgt_epi32(
        _mm256_set1_epi32(n),
        _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
    )
}

/// `C (+)= A · B` for one `rows × cols` tile (`rows ≤ MR`, `cols ≤ 16`), plus `bias`:
/// `C` starts as `c` (`load_c`) or zero, takes the `kc` products of each output in k
/// order, then the bias.
///
/// # Safety
/// AVX2 and FMA must be available; `a[r] + p` readable for `r < MR`, `p < kc`; `b` holds
/// `kc` rows; rows `r < rows` of `c` (`ldc` apart) hold `cols` writable values; `bias`,
/// if any, holds `cols` values.
#[target_feature(enable = "avx2,fma")]
#[allow(
    clippy::too_many_arguments,
    reason = "one micro-kernel call, all of it needed"
)]
unsafe fn micro(
    kc: usize,
    a: [*const f32; MR],
    b: *const Wide,
    c: *mut f32,
    ldc: usize,
    rows: usize,
    cols: usize,
    load_c: bool,
    bias: Option<&[f32]>,
) {
    let (m0, m1) = (mask(cols), mask(cols.saturating_sub(8)));
    let full = cols == PANEL;
    let mut acc = [_mm256_setzero_ps(); 2 * MR];
    if load_c {
        for r in 0..MR {
            if r < rows {
                let row = c.wrapping_add(r * ldc);
                // SAFETY: row `r < rows` holds `cols` values (contract); masked-off lanes
                // are not read.
                unsafe {
                    if full {
                        acc[2 * r] = _mm256_loadu_ps(row);
                        acc[2 * r + 1] = _mm256_loadu_ps(row.add(8));
                    } else {
                        acc[2 * r] = _mm256_maskload_ps(row, m0);
                        acc[2 * r + 1] = _mm256_maskload_ps(row.wrapping_add(8), m1);
                    }
                }
            }
        }
    }
    for p in 0..kc {
        // SAFETY: `p < kc`: row `p` of `b` (64-byte aligned) and `a[r] + p` are readable
        // (contract).
        unsafe {
            let bp = b.add(p).cast::<f32>();
            let b0 = _mm256_load_ps(bp);
            let b1 = _mm256_load_ps(bp.add(8));
            for r in 0..MR {
                let x = _mm256_broadcast_ss(&*a[r].add(p));
                acc[2 * r] = _mm256_fmadd_ps(x, b0, acc[2 * r]);
                acc[2 * r + 1] = _mm256_fmadd_ps(x, b1, acc[2 * r + 1]);
            }
        }
    }
    let (bias0, bias1) = match bias {
        // SAFETY: `bias` holds `cols` values; masked-off lanes are not read.
        Some(bias) => unsafe {
            (
                _mm256_maskload_ps(bias.as_ptr(), m0),
                _mm256_maskload_ps(bias.as_ptr().wrapping_add(8), m1),
            )
        },
        None => (_mm256_setzero_ps(), _mm256_setzero_ps()),
    };
    for r in 0..MR {
        if r < rows {
            let row = c.wrapping_add(r * ldc);
            let (mut v0, mut v1) = (acc[2 * r], acc[2 * r + 1]);
            if bias.is_some() {
                v0 = _mm256_add_ps(v0, bias0);
                v1 = _mm256_add_ps(v1, bias1);
            }
            // SAFETY: row `r < rows` holds `cols` writable values (contract); masked-off
            // lanes are not written.
            unsafe {
                if full {
                    _mm256_storeu_ps(row, v0);
                    _mm256_storeu_ps(row.add(8), v1);
                } else {
                    _mm256_maskstore_ps(row, m0, v0);
                    _mm256_maskstore_ps(row.wrapping_add(8), m1, v1);
                }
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
    use crate::packed::{pack_a_portable, packed_a_lines};

    /// Random bit patterns (subnormals, infinities and NaNs included) with the rounding's
    /// edge cases first.
    fn patterns(len: usize) -> Vec<f32> {
        let mut state = 0x2545_f491_u32;
        let mut data: Vec<f32> = (0..len)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                f32::from_bits(state)
            })
            .collect();
        let edges = [
            1e-40,
            -1e-40,
            f32::NAN,
            -f32::NAN,
            f32::from_bits(0x7f80_0001),
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            -0.0,
            0.0,
            1.0 + 1.0 / 256.0,
            1.0 + 3.0 / 256.0,
            -(1.0 + 1.0 / 256.0),
            f32::from_bits(0x3f80_8001),
        ];
        data[..edges.len()].copy_from_slice(&edges);
        data
    }

    /// The vector rounding and the crate's scalar convention agree bit for bit.
    #[test]
    fn vector_rounding_matches_the_scalar_convention_bit_for_bit() {
        let Some(_token) = Avx2::new() else {
            println!("skipped: this CPU lacks AVX2 or FMA");
            return;
        };
        let src = patterns(100_003);
        let mut dst = vec![0.0f32; src.len()];
        // SAFETY: the token proves AVX2.
        unsafe { round_row(&src, &mut dst) };
        for (x, y) in src.iter().zip(&dst) {
            assert_eq!(
                y.to_bits(),
                u32::from(bf16_bits(*x)) << 16,
                "{:#010x}",
                x.to_bits()
            );
        }
    }

    /// The AVX2 packer of `x` writes the portable packer's bits.
    #[test]
    fn simd_packer_matches_the_scalar_packer_bit_for_bit() {
        let Some(token) = Avx2::new() else {
            println!("skipped: this CPU lacks AVX2 or FMA");
            return;
        };
        let (rows, k, stride) = (37, 70, 75);
        let data = patterns(rows * stride);
        let x = F32View::with_row_stride(&data, rows, k, stride).expect("view");
        let kb = k.div_ceil(KBLOCK);
        let n = packed_a_lines(rows, kb);
        let (mut simd, mut scalar) = (vec![Line::ZERO; n], vec![Line::ZERO; n]);
        pack_a(token, &x, kb, &mut simd);
        pack_a_portable(&x, kb, &mut scalar);
        assert_eq!(simd, scalar);
    }

    /// Widening a VNNI line splits it into its even and odd k, in feature order.
    #[test]
    fn widening_splits_the_pairs() {
        let Some(_token) = Avx2::new() else {
            println!("skipped: this CPU lacks AVX2 or FMA");
            return;
        };
        // Feature `n`, k `j`: the bf16 of `n + 16·j + 1` (small integers are exact).
        let mut line = Line::ZERO;
        for n in 0..PANEL {
            for j in 0..2 {
                line.0[2 * n + j] = bf16_bits((n + 16 * j + 1) as f32);
            }
        }
        let mut wide = [Wide([0.0; PANEL]); 2];
        // SAFETY: the token proves AVX2.
        unsafe { widen_panel(&[line], &mut wide) };
        for n in 0..PANEL {
            assert_eq!(wide[0].0[n], (n + 1) as f32);
            assert_eq!(wide[1].0[n], (n + 17) as f32);
        }
        let mut flat = [0.0f32; KBLOCK];
        // SAFETY: the token proves AVX2.
        unsafe { widen_line(&line, &mut flat) };
        for (t, v) in flat.iter().enumerate() {
            assert_eq!(*v, bits_to_f32(line.0[t]));
        }
    }
}
