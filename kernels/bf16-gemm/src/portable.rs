//! The portable backend: each row of `x` rounded to bf16 and widened back to f32, then f32
//! multiply-adds against the packed weight, k in order.

use alloc::vec;

use crate::F32ViewMut;
use crate::convert::{bf16_bits, bits_to_f32};
use crate::gemm::{Job, Lhs};
use crate::packed::{GROUP, KBLOCK, PANEL};

/// `dst = acc + bias` or `dst += acc + bias`: the epilogue every backend's edge path uses.
pub(crate) fn finish(dst: &mut [f32], acc: &[f32], bias: Option<&[f32]>, accumulate: bool) {
    match (bias, accumulate) {
        (None, false) => dst.copy_from_slice(&acc[..dst.len()]),
        (None, true) => dst.iter_mut().zip(acc).for_each(|(d, a)| *d += a),
        (Some(b), false) => dst
            .iter_mut()
            .zip(acc.iter().zip(b))
            .for_each(|(d, (a, b))| *d = a + b),
        (Some(b), true) => dst
            .iter_mut()
            .zip(acc.iter().zip(b))
            .for_each(|(d, (a, b))| *d += a + b),
    }
}

pub(crate) fn gemm(job: &Job<'_>, mut out: F32ViewMut<'_>) {
    let lines = job.weight_lines();
    let per_panel = job.w.lines_per_panel();
    let k_padded = job.kb * KBLOCK;
    let cols = out.cols();
    let mut xr = vec![0.0f32; k_padded];
    for r in 0..job.x.rows() {
        match job.x {
            Lhs::Rows(x) => {
                let row = x.row(r).unwrap_or(&[]);
                xr.fill(0.0);
                for (dst, &src) in xr.iter_mut().zip(row) {
                    *dst = bits_to_f32(bf16_bits(src));
                }
            }
            Lhs::Packed(a) => {
                // Row `r`'s line of k-block `b`: see `packed.rs`.
                let base = (r / GROUP) * job.kb * GROUP + r % GROUP;
                for (b, chunk) in xr.chunks_exact_mut(KBLOCK).enumerate() {
                    let line = &a.lines()[base + b * GROUP].0;
                    for (dst, &bits) in chunk.iter_mut().zip(line) {
                        *dst = bits_to_f32(bits);
                    }
                }
            }
        }
        let Some(orow) = out.row_mut(r) else {
            return;
        };
        for (p, c0) in (0..cols).step_by(PANEL).enumerate() {
            let panel = &lines[p * per_panel..][..job.kb * (KBLOCK / 2)];
            let mut acc = [0.0f32; PANEL];
            for (pair, line) in xr.chunks_exact(2).zip(panel) {
                let (xa, xb) = (pair[0], pair[1]);
                for (n, a) in acc.iter_mut().enumerate() {
                    *a += xa * bits_to_f32(line.0[2 * n]);
                    *a += xb * bits_to_f32(line.0[2 * n + 1]);
                }
            }
            let c1 = (c0 + PANEL).min(cols);
            finish(
                &mut orow[c0..c1],
                &acc,
                job.bias.map(|b| &b[c0..c1]),
                job.accumulate,
            );
        }
    }
}
