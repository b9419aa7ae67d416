//! The micro-kernels: one `MR × NR` tile of `C` over one packed `KC` slice, in registers.
//!
//! This is the only `unsafe` code of the crate: SIMD intrinsics behind run-time feature
//! checks, reading packed panels and writing one tile of `C` through a pointer. [`run`]
//! checks every bound first; the kernels touch nothing outside the tile (partial tiles use
//! masked loads and stores, which do not access masked-off lanes).
#![allow(
    unsafe_code,
    reason = "SIMD micro-kernels: the reason this module exists"
)]

use super::{Dst, Isa, Tile};

/// AVX-512 tile: 12 rows × 32 columns (24 zmm accumulators, 2 for `B`, broadcasts of `A`
/// folded into the multiply-adds).
pub(super) const AVX512_MR: usize = 12;
/// See [`AVX512_MR`].
pub(super) const AVX512_NR: usize = 32;
/// AVX2 tile: 6 rows × 16 columns (12 ymm accumulators, 2 for `B`, 1 broadcast).
pub(super) const AVX2_MR: usize = 6;
/// See [`AVX2_MR`].
pub(super) const AVX2_NR: usize = 16;

pub(super) fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

pub(super) fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `tile of C = (load_c ? tile : 0) + Σ_p a_panel[p] ⊗ b_panel[p] (+ bias)` with `isa`.
///
/// # Panics
/// If the tile or the panels do not fit (a bug in the driver, never the caller's input), or
/// if `isa` is not available on this CPU.
#[allow(
    clippy::too_many_arguments,
    reason = "the micro-kernel's operands, each distinct"
)]
pub(super) fn run(
    isa: Isa,
    kc: usize,
    a_panel: &[f32],
    b_panel: &[f32],
    dst: &mut Dst<'_>,
    tile: Tile,
    load_c: bool,
    bias: Option<&[f32]>,
) {
    let (mr, nr) = isa.tile();
    assert!(isa.available(), "GEMM kernel {isa:?} on a CPU without it");
    assert!(a_panel.len() >= mr * kc && b_panel.len() >= nr * kc);
    assert!((1..=mr).contains(&tile.rows) && (1..=nr).contains(&tile.cols));
    assert!(tile.row + tile.rows <= dst.rows && tile.col + tile.cols <= dst.cols);
    assert!(dst.cols <= dst.stride || dst.rows == 1);
    let first = tile.row * dst.stride + tile.col;
    let last = (tile.row + tile.rows - 1) * dst.stride + tile.col + tile.cols;
    assert!(last <= dst.data.len(), "tile beyond the output buffer");
    if let Some(b) = bias {
        assert_eq!(b.len(), tile.cols);
    }
    let c = dst.data[first..].as_mut_ptr();
    let bias = bias.map_or(core::ptr::null(), <[f32]>::as_ptr);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `isa` is available (asserted above), so the target features are present. The
    // panels hold `mr·kc` and `nr·kc` floats; `c` points at the tile's first element inside
    // `dst.data`, and every element the kernel reads or writes — rows `< tile.rows` at
    // stride `dst.stride`, columns `< tile.cols` — lies before `last ≤ dst.data.len()`;
    // `bias` is null or holds `tile.cols` floats. `dst` is borrowed mutably, so nothing else
    // sees the tile while it is written.
    unsafe {
        match isa {
            Isa::Avx512 => avx512::kernel(
                kc,
                a_panel.as_ptr(),
                b_panel.as_ptr(),
                c,
                dst.stride,
                tile.rows,
                tile.cols,
                load_c,
                bias,
            ),
            Isa::Avx2 => avx2::kernel(
                kc,
                a_panel.as_ptr(),
                b_panel.as_ptr(),
                c,
                dst.stride,
                tile.rows,
                tile.cols,
                load_c,
                bias,
            ),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (c, bias, load_c);
        unreachable!("no x86 GEMM kernel is available off x86_64");
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use core::arch::x86_64::*;

    use super::{AVX512_MR as MR, AVX512_NR as NR};

    /// Lanes `0 .. n` of a 16-lane mask (`n` may exceed 16).
    #[inline(always)]
    fn mask(n: usize) -> __mmask16 {
        if n >= 16 {
            0xFFFF
        } else {
            ((1u32 << n) - 1) as u16
        }
    }

    /// # Safety
    /// AVX-512F present; `a` holds `MR·kc` and `b` `NR·kc` floats; rows `< rows` and columns
    /// `< cols` of `c` (row stride `ldc`) are valid for reads and writes; `bias` is null or
    /// holds `cols` floats.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments, reason = "the kernel's operands")]
    pub(super) unsafe fn kernel(
        kc: usize,
        a: *const f32,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        rows: usize,
        cols: usize,
        load_c: bool,
        bias: *const f32,
    ) {
        // SAFETY: forwarded contract.
        unsafe { tile::<MR, { NR / 16 }>(kc, a, b, c, ldc, rows, cols, load_c, bias) }
    }

    /// The kernel for an `R × 16·V` tile.
    ///
    /// # Safety
    /// As [`kernel`], with `MR = R` and `NR = 16·V`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments, reason = "the kernel's operands")]
    #[inline]
    unsafe fn tile<const R: usize, const V: usize>(
        kc: usize,
        a: *const f32,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        rows: usize,
        cols: usize,
        load_c: bool,
        bias: *const f32,
    ) {
        // Ask for the tile of `C` now: it is read only after the slice, and a row of it
        // is rarely in cache (the output is larger than L2).
        for r in 0..R {
            if r < rows {
                for v in 0..V {
                    // A prefetch is a hint; it never faults.
                    _mm_prefetch::<_MM_HINT_T0>(c.wrapping_add(r * ldc + 16 * v).cast());
                }
            }
        }
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        for p in 0..kc {
            // SAFETY: `p < kc`: within the panels (caller's contract).
            unsafe {
                let bp = b.add(p * 16 * V);
                let mut bv = [_mm512_setzero_ps(); V];
                for (v, slot) in bv.iter_mut().enumerate() {
                    *slot = _mm512_loadu_ps(bp.add(16 * v));
                }
                let ap = a.add(p * R);
                for (r, row) in acc.iter_mut().enumerate() {
                    let ar = _mm512_set1_ps(*ap.add(r));
                    for (v, slot) in row.iter_mut().enumerate() {
                        *slot = _mm512_fmadd_ps(ar, bv[v], *slot);
                    }
                }
            }
        }
        let mut masks = [0 as __mmask16; V];
        for (v, m) in masks.iter_mut().enumerate() {
            *m = mask(cols.saturating_sub(16 * v));
        }
        // SAFETY: masked loads read only columns `< cols` of `bias` and of rows `< rows`
        // of `c`; masked stores write only those (caller's contract). `wrapping_add` keeps
        // the address arithmetic defined where a vector is masked off entirely.
        unsafe {
            let mut bias_v = [_mm512_setzero_ps(); V];
            if !bias.is_null() {
                for (v, slot) in bias_v.iter_mut().enumerate() {
                    *slot = _mm512_maskz_loadu_ps(masks[v], bias.wrapping_add(16 * v));
                }
            }
            for (r, row_acc) in acc.iter().enumerate() {
                if r < rows {
                    let row = c.wrapping_add(r * ldc);
                    for v in 0..V {
                        let at = row.wrapping_add(16 * v);
                        let mut x = row_acc[v];
                        if load_c {
                            x = _mm512_add_ps(_mm512_maskz_loadu_ps(masks[v], at), x);
                        }
                        if !bias.is_null() {
                            x = _mm512_add_ps(x, bias_v[v]);
                        }
                        _mm512_mask_storeu_ps(at, masks[v], x);
                    }
                }
            }
        }
    }

    /// Transposes 16 rows of 16 floats: `out[c]` lane `r` is `rows[r]` lane `c`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn transpose16(rows: [__m512; 16]) -> [__m512; 16] {
        // Pairs of rows interleaved within each 128-bit lane …
        let mut t = [_mm512_setzero_ps(); 16];
        for i in 0..8 {
            t[2 * i] = _mm512_unpacklo_ps(rows[2 * i], rows[2 * i + 1]);
            t[2 * i + 1] = _mm512_unpackhi_ps(rows[2 * i], rows[2 * i + 1]);
        }
        // … then 4×4 blocks transposed within each lane: `u[4j + q]` lane `L` holds column
        // `4L + q` of rows `4j .. 4j + 4` …
        let mut u = [_mm512_setzero_ps(); 16];
        for j in 0..4 {
            u[4 * j] = _mm512_shuffle_ps::<0x44>(t[4 * j], t[4 * j + 2]);
            u[4 * j + 1] = _mm512_shuffle_ps::<0xEE>(t[4 * j], t[4 * j + 2]);
            u[4 * j + 2] = _mm512_shuffle_ps::<0x44>(t[4 * j + 1], t[4 * j + 3]);
            u[4 * j + 3] = _mm512_shuffle_ps::<0xEE>(t[4 * j + 1], t[4 * j + 3]);
        }
        // … and the 4×4 grid of lanes transposed.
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

    /// # Safety
    /// AVX-512F present; rows `first .. first + width` of `w` (stride `stride`) readable at
    /// columns `p0 .. p0 + 16·blocks`; `out` writable for `16·blocks·NR` floats.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments, reason = "the panel's bounds")]
    pub(super) unsafe fn pack_b_transposed(
        w: *const f32,
        stride: usize,
        first: usize,
        width: usize,
        p0: usize,
        blocks: usize,
        out: *mut f32,
    ) {
        for blk in 0..blocks {
            let p = p0 + 16 * blk;
            for g in 0..NR / 16 {
                let mut rows = [_mm512_setzero_ps(); 16];
                for (i, row) in rows.iter_mut().enumerate() {
                    let c = 16 * g + i;
                    if c < width {
                        // SAFETY: row `first + c < first + width`, columns `p .. p + 16`.
                        *row = unsafe { _mm512_loadu_ps(w.add((first + c) * stride + p)) };
                    }
                }
                let cols = transpose16(rows);
                for (d, v) in cols.iter().enumerate() {
                    // SAFETY: `(16·blk + d)·NR + 16g + 16 ≤ 16·blocks·NR`.
                    unsafe { _mm512_storeu_ps(out.add((16 * blk + d) * NR + 16 * g), *v) };
                }
            }
        }
    }

    /// # Safety
    /// AVX-512F present; rows `first .. first + rows` of `a` readable at columns `p0 .. p0 +
    /// 16·blocks`; `out` writable for `16·blocks·mr` floats; `rows ≤ mr ≤ 16`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments, reason = "the panel's bounds")]
    pub(super) unsafe fn pack_a(
        a: *const f32,
        stride: usize,
        first: usize,
        rows: usize,
        mr: usize,
        p0: usize,
        blocks: usize,
        out: *mut f32,
    ) {
        let lanes = mask(mr);
        for blk in 0..blocks {
            let p = p0 + 16 * blk;
            let mut block = [_mm512_setzero_ps(); 16];
            for (r, row) in block.iter_mut().enumerate().take(rows) {
                // SAFETY: row `first + r < first + rows`, columns `p .. p + 16`.
                *row = unsafe { _mm512_loadu_ps(a.add((first + r) * stride + p)) };
            }
            let depths = transpose16(block);
            for (d, v) in depths.iter().enumerate() {
                // SAFETY: writes lanes `< mr` at `(16·blk + d)·mr`, within `16·blocks·mr`.
                unsafe { _mm512_mask_storeu_ps(out.add((16 * blk + d) * mr), lanes, *v) };
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use core::arch::x86_64::*;

    use super::{AVX2_MR as MR, AVX2_NR as NR};

    /// Lanes `0 .. n` of an 8-lane mask (`n` may exceed 8), as `maskload` wants it.
    #[inline(always)]
    fn mask(n: usize) -> __m256i {
        let n = n.min(8) as i32;
        // SAFETY: SSE2/AVX integer ops on values; AVX2 is enabled in the caller.
        unsafe {
            _mm256_cmpgt_epi32(
                _mm256_set1_epi32(n),
                _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
            )
        }
    }

    /// # Safety
    /// AVX2 and FMA present; otherwise as the AVX-512 kernel.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments, reason = "the kernel's operands")]
    pub(super) unsafe fn kernel(
        kc: usize,
        a: *const f32,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        rows: usize,
        cols: usize,
        load_c: bool,
        bias: *const f32,
    ) {
        let mut acc = [_mm256_setzero_ps(); 2 * MR];
        for p in 0..kc {
            // SAFETY: `p < kc`: within the panels (caller's contract).
            unsafe {
                let b0 = _mm256_loadu_ps(b.add(p * NR));
                let b1 = _mm256_loadu_ps(b.add(p * NR + 8));
                let ap = a.add(p * MR);
                for r in 0..MR {
                    let ar = _mm256_set1_ps(*ap.add(r));
                    acc[2 * r] = _mm256_fmadd_ps(ar, b0, acc[2 * r]);
                    acc[2 * r + 1] = _mm256_fmadd_ps(ar, b1, acc[2 * r + 1]);
                }
            }
        }
        if cols == NR {
            // SAFETY: a full-width tile: rows `< rows` hold `NR` writable floats each at
            // stride `ldc`, and `bias` (when not null) `NR` floats (caller's contract).
            unsafe { store_full(&acc, c, ldc, rows, load_c, bias) };
            return;
        }
        let (m0, m1) = (mask(cols), mask(cols.saturating_sub(8)));
        // SAFETY: as the AVX-512 kernel: masked accesses touch only the tile's columns
        // `< cols` in rows `< rows`, and `bias`'s first `cols` floats.
        unsafe {
            let (bias0, bias1) = if bias.is_null() {
                (_mm256_setzero_ps(), _mm256_setzero_ps())
            } else {
                (
                    _mm256_maskload_ps(bias, m0),
                    _mm256_maskload_ps(bias.wrapping_add(8), m1),
                )
            };
            for r in 0..MR {
                if r < rows {
                    let row = c.wrapping_add(r * ldc);
                    let (mut v0, mut v1) = (acc[2 * r], acc[2 * r + 1]);
                    if load_c {
                        v0 = _mm256_add_ps(_mm256_maskload_ps(row, m0), v0);
                        v1 = _mm256_add_ps(_mm256_maskload_ps(row.wrapping_add(8), m1), v1);
                    }
                    if !bias.is_null() {
                        v0 = _mm256_add_ps(v0, bias0);
                        v1 = _mm256_add_ps(v1, bias1);
                    }
                    _mm256_maskstore_ps(row, m0, v0);
                    _mm256_maskstore_ps(row.wrapping_add(8), m1, v1);
                }
            }
        }
    }

    /// The epilogue of a full-width tile with plain loads and stores: the masked ones
    /// (`vmaskmovps`) are several times slower on the AVX2-only EPYCs, and a tile is only
    /// `2·KC` multiply-adds per row long.
    ///
    /// # Safety
    /// AVX2 present; rows `< rows` of `c` (stride `ldc`) hold `NR` writable floats, and
    /// `bias` is null or holds `NR` floats.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn store_full(
        acc: &[__m256; 2 * MR],
        c: *mut f32,
        ldc: usize,
        rows: usize,
        load_c: bool,
        bias: *const f32,
    ) {
        // SAFETY: every access is within the rows and columns of the contract.
        unsafe {
            let (bias0, bias1) = if bias.is_null() {
                (_mm256_setzero_ps(), _mm256_setzero_ps())
            } else {
                (_mm256_loadu_ps(bias), _mm256_loadu_ps(bias.add(8)))
            };
            for r in 0..MR.min(rows) {
                let row = c.add(r * ldc);
                let (mut v0, mut v1) = (acc[2 * r], acc[2 * r + 1]);
                if load_c {
                    v0 = _mm256_add_ps(_mm256_loadu_ps(row), v0);
                    v1 = _mm256_add_ps(_mm256_loadu_ps(row.add(8)), v1);
                }
                if !bias.is_null() {
                    v0 = _mm256_add_ps(v0, bias0);
                    v1 = _mm256_add_ps(v1, bias1);
                }
                _mm256_storeu_ps(row, v0);
                _mm256_storeu_ps(row.add(8), v1);
            }
        }
    }
}

/// Packs one panel of `B = Wᵀ` with AVX-512 when it can: `W` rows `first .. first + width`
/// (`width ≤ NR`, the rest zero), depths `p0 .. p0 + kc`, into `out` (`kc × NR`, depth-major).
/// Returns the number of depths packed (a multiple of 16); the caller packs the rest.
pub(super) fn pack_b_transposed_avx512(
    w: &[f32],
    stride: usize,
    first: usize,
    width: usize,
    p0: usize,
    kc: usize,
    out: &mut [f32],
) -> usize {
    let blocks = kc / 16;
    if !has_avx512() || blocks == 0 || width == 0 {
        return 0;
    }
    assert!(width <= AVX512_NR && out.len() >= kc * AVX512_NR);
    // Every row read: `first + width - 1`, columns `p0 .. p0 + 16·blocks`.
    let end = (first + width - 1) * stride + p0 + 16 * blocks;
    assert!(end <= w.len(), "weight rows beyond the buffer");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX-512F is present (checked); every row `first + i` (`i < width`) is read at
    // columns `p0 .. p0 + 16·blocks`, all before `end ≤ w.len()`; `out` holds `kc·NR ≥
    // 16·blocks·NR` floats, and every store is at `(16b + d)·NR + 16g`, `g < NR/16`.
    unsafe {
        avx512::pack_b_transposed(
            w.as_ptr(),
            stride,
            first,
            width,
            p0,
            blocks,
            out.as_mut_ptr(),
        );
    }
    16 * blocks
}

/// Packs one panel of `A` (rows `first .. first + rows` of a row-major matrix, `rows ≤ mr ≤
/// 16`, the rest zero; depths `p0 .. p0 + kc`) into `out` (`kc × mr`) with AVX-512 when it
/// can. Returns the depths packed (a multiple of 16).
#[allow(clippy::too_many_arguments, reason = "the panel's bounds")]
pub(super) fn pack_a_avx512(
    a: &[f32],
    stride: usize,
    first: usize,
    rows: usize,
    mr: usize,
    p0: usize,
    kc: usize,
    out: &mut [f32],
) -> usize {
    let blocks = kc / 16;
    if !has_avx512() || blocks == 0 || rows == 0 || mr > 16 {
        return 0;
    }
    assert!(rows <= mr && out.len() >= kc * mr);
    let end = (first + rows - 1) * stride + p0 + 16 * blocks;
    assert!(end <= a.len(), "rows beyond the buffer");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: as `pack_b_transposed_avx512`: rows `< rows` are read before `end`, and each
    // store writes `mr` lanes at `(16b + d)·mr < kc·mr ≤ out.len()`.
    unsafe {
        avx512::pack_a(
            a.as_ptr(),
            stride,
            first,
            rows,
            mr,
            p0,
            blocks,
            out.as_mut_ptr(),
        );
    }
    16 * blocks
}
