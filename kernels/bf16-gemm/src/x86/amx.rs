//! AMX: `TDPBF16PS` on tiles, through `core::arch::asm!` (the AMX intrinsics are unstable).
//!
//! Tile plan (palette 1, every tile 16 rows × 64 bytes):
//! * `tmm0..tmm3`: a 2 × 2 block of C, 16 × 16 f32 each: 32 rows × 32 output features;
//! * `tmm4`, `tmm5`: the two 16-row groups of packed `x` for one k-block (16 × 32 bf16);
//! * `tmm6`, `tmm7`: the two weight panels for that k-block (16 k-pairs × 16 × 2 bf16).
//!
//! Per k-block: four tile loads (4 KB, contiguous 1 KB each), four `TDPBF16PS`. Blocking:
//! `x` is packed (rounded to bf16) in chunks of about 512 KB, which stay in L2 while every
//! pair of weight panels passes over them; a panel pair (64 KB at k = 1024) is reused by
//! every 32-row block of the chunk. C is initialised from zero, the bias (a stride-0 tile
//! load) or `out` itself, accumulates over the whole k, and is stored straight into `out`;
//! only edge blocks (fewer than 32 rows or columns) go through a 32 × 32 scratch block.
//!
//! The tile configuration is loaded at the start of every call on the calling thread and
//! released (`TILERELEASE`) at its end, so no thread keeps tile state between calls.

use core::arch::asm;

use super::{Amx, avx512};
use crate::F32ViewMut;
use crate::gemm::Job;
use crate::packed::{GROUP, KBLOCK, Line, PANEL, packed_a_lines};

/// The 64-byte `LDTILECFG` operand (Intel SDM vol. 1, §18.2.2).
#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    reserved: [u8; 14],
    /// Bytes per row of tiles 0..15.
    colsb: [u16; 16],
    /// Rows of tiles 0..15.
    rows: [u8; 16],
}

/// Tiles configured on this thread for the guard's lifetime; released on drop.
struct Tiles {
    _token: Amx,
}

impl Tiles {
    fn configure(token: Amx) -> Self {
        let mut config = TileConfig {
            palette: 1,
            start_row: 0,
            reserved: [0; 14],
            colsb: [0; 16],
            rows: [0; 16],
        };
        for t in 0..8 {
            config.colsb[t] = 64;
            config.rows[t] = 16;
        }
        // SAFETY: the token proves AMX-TILE is usable by this process (CPUID, XCR0, Linux
        // permission). `config` is a valid palette-1 configuration of 64 readable bytes.
        unsafe {
            asm!("ldtilecfg [{cfg}]", cfg = in(reg) &raw const config, options(nostack, readonly));
        }
        Self { _token: token }
    }
}

impl Drop for Tiles {
    fn drop(&mut self) {
        // SAFETY: AMX-TILE is usable (the token); TILERELEASE only resets the tile state.
        unsafe { asm!("tilerelease", options(nostack, nomem)) };
    }
}

/// How C starts before the products are added.
#[derive(Clone, Copy)]
enum Init {
    Zero,
    /// Every row is the 32 values at this pointer (a stride-0 load).
    Bias(*const f32),
    /// C is the 32 × 32 block at this pointer, rows `stride` bytes apart.
    Load(*const f32, usize),
}

/// One 32 × 32 block: C (initialised by `init`) += A · B over `kb` k-blocks, stored at
/// `c` with rows `c_stride` bytes apart.
///
/// # Safety
/// The tiles are configured on this thread ([`Tiles`]). `a` points to two groups of packed
/// `x` (`2·kb·16` lines, group 1 at `a + kb·16`), `b` to the product's first k-block of a
/// weight panel and `b + per_panel` to the same k-block of the next panel, each followed
/// by `16·kb` readable lines; `kb ≥ 1`. `init`'s and `c`'s 32 × 32 blocks
/// (32 rows of 128 bytes at their strides) are readable, respectively writable.
unsafe fn block(
    a: *const Line,
    b: *const Line,
    kb: usize,
    per_panel: usize,
    init: Init,
    c: *mut f32,
    c_stride: usize,
) {
    // SAFETY: for every asm block below, the caller's contract: the tiles are configured, every
    // tile load reads 16 rows of 64 bytes inside the regions the contract names, the
    // store writes 32 rows of 128 bytes inside `c`'s block. No stack, no flags kept.
    unsafe {
        match init {
            Init::Zero => asm!(
                "tilezero tmm0",
                "tilezero tmm1",
                "tilezero tmm2",
                "tilezero tmm3",
                options(nostack, nomem),
            ),
            Init::Bias(bias) => asm!(
                "tileloadd tmm0, [{b} + {zero}*1]",
                "tileloadd tmm1, [{b} + {zero}*1 + 64]",
                "tileloadd tmm2, [{b} + {zero}*1]",
                "tileloadd tmm3, [{b} + {zero}*1 + 64]",
                b = in(reg) bias,
                zero = in(reg) 0usize,
                options(nostack, readonly),
            ),
            Init::Load(src, stride) => asm!(
                "tileloadd tmm0, [{c} + {s}*1]",
                "tileloadd tmm1, [{c} + {s}*1 + 64]",
                "tileloadd tmm2, [{c2} + {s}*1]",
                "tileloadd tmm3, [{c2} + {s}*1 + 64]",
                c = in(reg) src,
                c2 = in(reg) src.cast::<u8>().add(16 * stride),
                s = in(reg) stride,
                options(nostack, readonly),
            ),
        }
        asm!(
            "2:",
            "tileloadd tmm4, [{a0} + {s}*1]",
            "tileloadd tmm6, [{b0} + {s}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tileloadd tmm7, [{b1} + {s}*1]",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tileloadd tmm5, [{a1} + {s}*1]",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            "add {a0}, 1024",
            "add {a1}, 1024",
            "add {b0}, 1024",
            "add {b1}, 1024",
            "dec {n}",
            "jnz 2b",
            a0 = inout(reg) a => _,
            a1 = inout(reg) a.add(kb * GROUP) => _,
            b0 = inout(reg) b => _,
            b1 = inout(reg) b.add(per_panel) => _,
            n = inout(reg) kb => _,
            s = in(reg) 64usize,
            options(nostack, readonly),
        );
        asm!(
            "tilestored [{c} + {s}*1], tmm0",
            "tilestored [{c} + {s}*1 + 64], tmm1",
            "tilestored [{c2} + {s}*1], tmm2",
            "tilestored [{c2} + {s}*1 + 64], tmm3",
            c = in(reg) c,
            c2 = in(reg) c.cast::<u8>().add(16 * c_stride),
            s = in(reg) c_stride,
            options(nostack),
        );
    }
}

/// A 32 × 32 f32 block, 64-byte aligned, for edge blocks.
#[repr(C, align(64))]
struct Scratch([f32; 32 * 32]);

pub(crate) fn gemm(token: Amx, job: &Job<'_>, out: F32ViewMut<'_>) {
    avx512::in_packed_chunks(token.avx512(), job, out, |a, rows, r0, out| {
        multiply(token, job, a, rows, r0, out);
    });
}

/// Rows `r0 .. r0 + rows` of `out` from the packed rows `a` (their first `rows`).
fn multiply(
    token: Amx,
    job: &Job<'_>,
    a: &[Line],
    rows: usize,
    r0: usize,
    mut out: F32ViewMut<'_>,
) {
    let kb = job.kb;
    let per_panel = job.w.lines_per_panel();
    let cols = out.cols();
    // Panels of the output, rounded up to pairs (the weight is padded to pairs).
    let pairs = cols.div_ceil(2 * PANEL);
    let b_all = job.weight_lines();
    // Unreachable: the checks in `gemm.rs` guarantee the panels, k-blocks and rows exist.
    if kb == 0
        || (2 * pairs - 1) * per_panel + kb * (KBLOCK / 2) > b_all.len()
        || packed_a_lines(rows, kb) > a.len()
    {
        return;
    }
    let (data, stride) = out.raw();
    let stride_bytes = stride * 4;
    let mut scratch = Scratch([0.0; 32 * 32]);
    let tiles = Tiles::configure(token);
    for pair in 0..pairs {
        let b = &b_all[2 * pair * per_panel..];
        let c0 = pair * 2 * PANEL;
        let ccols = (2 * PANEL).min(cols - c0);
        let bias = job.bias.map(|bias| &bias[c0..c0 + ccols]);
        for rb in (0..rows).step_by(2 * GROUP) {
            let a_blk = &a[(rb / GROUP) * kb * GROUP..][..2 * kb * GROUP];
            let rrows = (2 * GROUP).min(rows - rb);
            let row0 = r0 + rb;
            let offset = row0 * stride + c0;
            let full = rrows == 32 && ccols == 32 && offset + 31 * stride + 32 <= data.len();
            if full {
                let dst = &mut data[offset..offset + 31 * stride + 32];
                // One pointer for reading and writing the block (derived once).
                let c = dst.as_mut_ptr();
                let init = match (job.accumulate, bias) {
                    (false, None) => Init::Zero,
                    (false, Some(bias)) => Init::Bias(bias.as_ptr()),
                    (true, _) => Init::Load(c.cast_const(), stride_bytes),
                };
                // SAFETY: tiles configured (`tiles` is alive); `a_blk` holds the two
                // groups of `kb` k-blocks; `b` the two panels from the product's first
                // k-block on, `kb` k-blocks each (checked above); `dst` holds 32 rows of
                // 32 f32 at `stride`; the bias holds 32 values.
                unsafe {
                    block(
                        a_blk.as_ptr(),
                        b.as_ptr(),
                        kb,
                        per_panel,
                        init,
                        c,
                        stride_bytes,
                    );
                }
                if let (true, Some(bias)) = (job.accumulate, bias) {
                    avx512::add_bias_32x32(token.avx512(), dst, stride, bias);
                }
            } else {
                // Edge block, same arithmetic in the scratch block: C starts as `out`
                // (accumulating), else the bias, else zero; a bias is added after
                // when accumulating.
                let s = &mut scratch.0;
                s.fill(0.0);
                for i in 0..rrows {
                    let srow = &mut s[i * 32..i * 32 + ccols];
                    if job.accumulate {
                        let o = (row0 + i) * stride + c0;
                        srow.copy_from_slice(&data[o..o + ccols]);
                    } else if let Some(bias) = bias {
                        srow.copy_from_slice(bias);
                    }
                }
                let c = s.as_mut_ptr();
                // SAFETY: as above, with the scratch block (32 rows of 128 bytes)
                // as both the initial C and the destination.
                unsafe {
                    block(
                        a_blk.as_ptr(),
                        b.as_ptr(),
                        kb,
                        per_panel,
                        Init::Load(c.cast_const(), 128),
                        c,
                        128,
                    );
                }
                let bias = bias.filter(|_| job.accumulate);
                for i in 0..rrows {
                    let o = (row0 + i) * stride + c0;
                    let dst = &mut data[o..o + ccols];
                    dst.copy_from_slice(&s[i * 32..i * 32 + ccols]);
                    if let Some(bias) = bias {
                        dst.iter_mut().zip(bias).for_each(|(d, b)| *d += b);
                    }
                }
            }
        }
    }
    drop(tiles);
}
