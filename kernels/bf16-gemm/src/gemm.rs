//! `out (+)= x Wᵀ + b`: argument checks, backend dispatch and the thread split.

use core::ops::Range;

use crate::packed::{KBLOCK, Line};
use crate::{Backend, Bf16Error, F32View, F32ViewMut, PackedBf16, PackedRows, portable};

/// The left operand of a product: f32 rows the kernel rounds and packs chunk by chunk, or
/// rows packed beforehand.
#[derive(Clone, Copy)]
pub(crate) enum Lhs<'a> {
    Rows(F32View<'a>),
    Packed(&'a PackedRows),
}

impl Lhs<'_> {
    pub(crate) fn rows(&self) -> usize {
        match self {
            Self::Rows(x) => x.rows(),
            Self::Packed(a) => a.rows(),
        }
    }
}

/// One product to compute, already checked: `out (+)= x · W[cols, depth]ᵀ + bias`, where
/// the output's column 0 is weight panel `panel0` and the product's first k is k-block
/// `kb0` of the weight; `x` has `kb` k-blocks (its columns, padded to 32) and `out` has
/// `x.rows()` rows; `bias`, when given, has `out.cols()` values.
pub(crate) struct Job<'a> {
    pub(crate) x: Lhs<'a>,
    pub(crate) w: &'a PackedBf16,
    /// The first weight panel (even) the output's column 0 belongs to.
    pub(crate) panel0: usize,
    /// The weight's first k-block of the product.
    pub(crate) kb0: usize,
    /// k-blocks of the product: `⌈x.cols() / 32⌉`.
    pub(crate) kb: usize,
    pub(crate) bias: Option<&'a [f32]>,
    pub(crate) accumulate: bool,
}

impl Job<'_> {
    /// The weight lines the product reads, from panel `panel0`'s k-block `kb0` on: panel
    /// `p` of the product starts `p · w.lines_per_panel()` lines in.
    pub(crate) fn weight_lines(&self) -> &[Line] {
        let start = self.panel0 * self.w.lines_per_panel() + self.kb0 * (KBLOCK / 2);
        self.w.lines().get(start..).unwrap_or(&[])
    }
}

/// A backend proven runnable here.
#[derive(Clone, Copy, Debug)]
enum Kernel {
    Portable,
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    Avx2(crate::x86::Avx2),
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    Avx512(crate::x86::Avx512),
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    Amx(crate::x86::Amx),
}

impl Kernel {
    fn new(backend: Backend) -> Result<Self, Bf16Error> {
        backend.check()?;
        // Each token's constructor repeats `check`'s test; should one fail anyway, the
        // refusal names what the backend needs.
        let (kernel, missing) = match backend {
            Backend::Portable => return Ok(Self::Portable),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Backend::Avx512Bf16 => (crate::x86::Avx512::new().map(Self::Avx512), "AVX512-BF16"),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Backend::Avx2 => (crate::x86::Avx2::new().map(Self::Avx2), "AVX2 and FMA"),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Backend::Amx => (crate::x86::Amx::new().map(Self::Amx), "AMX"),
            #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
            Backend::Amx | Backend::Avx512Bf16 | Backend::Avx2 => {
                (None, "an x86-64 target with the `std` feature")
            }
        };
        kernel.ok_or(Bf16Error::Unsupported { backend, missing })
    }

    fn run(self, job: &Job<'_>, out: F32ViewMut<'_>) {
        if job.x.rows() == 0 || out.cols() == 0 {
            return;
        }
        match self {
            // No k: the product is the bias alone, nothing for the SIMD kernels to do.
            _ if job.kb == 0 => portable::gemm(job, out),
            Self::Portable => portable::gemm(job, out),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Self::Avx2(token) => crate::x86::avx2::gemm(token, job, out),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Self::Avx512(token) => crate::x86::avx512::gemm(token, job, out),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Self::Amx(token) => crate::x86::amx::gemm(token, job, out),
        }
    }
}

/// The whole product `out (+)= x Wᵀ + b` as one job, its shapes checked, and the kernel
/// that runs it.
fn whole_product<'a>(
    x: F32View<'a>,
    w: &'a PackedBf16,
    bias: Option<&'a [f32]>,
    out: &F32ViewMut<'_>,
    accumulate: bool,
    backend: Backend,
) -> Result<(Kernel, Job<'a>), Bf16Error> {
    check(&x, w, bias, out)?;
    let kernel = Kernel::new(backend)?;
    let job = Job {
        x: Lhs::Rows(x),
        w,
        panel0: 0,
        kb0: 0,
        kb: w.k_blocks(),
        bias,
        accumulate,
    };
    Ok((kernel, job))
}

fn check(
    x: &F32View<'_>,
    w: &PackedBf16,
    bias: Option<&[f32]>,
    out: &F32ViewMut<'_>,
) -> Result<(), Bf16Error> {
    Bf16Error::check_dim("x", "cols (in features)", w.in_features(), x.cols())?;
    Bf16Error::check_dim("output", "rows", x.rows(), out.rows())?;
    Bf16Error::check_dim(
        "output",
        "cols (out features)",
        w.out_features(),
        out.cols(),
    )?;
    if let Some(b) = bias {
        Bf16Error::check_dim("bias", "len", w.out_features(), b.len())?;
    }
    Ok(())
}

/// `out = x Wᵀ + b`, or `out += x Wᵀ + b` with `accumulate`, on the calling thread.
///
/// `x (rows, in)`, `w (out, in)` packed, `bias (out)`, `out (rows, out)`. Each value of
/// `x` is rounded to bf16 ([`round_to_bf16`](crate::round_to_bf16)) as it is packed; the
/// products and their sum are f32. See the crate docs for the error bound.
///
/// # Errors
/// [`Bf16Error::Dim`] naming `x`, `output` or `bias` when the shapes disagree;
/// [`Bf16Error::Unsupported`] when `backend` cannot run on this machine (nothing is
/// computed then).
pub fn linear_bf16(
    x: F32View<'_>,
    w: &PackedBf16,
    bias: Option<&[f32]>,
    out: F32ViewMut<'_>,
    accumulate: bool,
    backend: Backend,
) -> Result<(), Bf16Error> {
    let (kernel, job) = whole_product(x, w, bias, &out, accumulate, backend)?;
    kernel.run(&job, out);
    Ok(())
}

/// `out (+)= a · W[cols, depth]ᵀ + b` on the calling thread, for packed rows `a`: a block
/// of the product [`linear_bf16`] computes, without packing `a` again. Attention uses it
/// twice per tile: query rows by a block of keys (`cols`), and softmax weights by a block
/// of values (`depth`, with `W = Vᵀ` from [`PackedBf16::from_columns`]).
///
/// * `a (rows, depth.len())`, packed by [`PackedRows::pack`];
/// * `cols`: output features of `w`, starting on a multiple of 32; `out (rows,
///   cols.len())`, `bias` (`cols.len()` values);
/// * `depth`: input features of `w`, starting on a multiple of 32 and ending on one (or at
///   the last input feature).
///
/// Each output equals what [`linear_bf16`] gives for that entry of the full product over
/// the same `k`, up to the order of the f32 additions (bit for bit on one backend).
///
/// # Errors
/// [`Bf16Error::Invalid`] when `cols` or `depth` is reversed, out of the weight's shape or
/// does not start on a multiple of 32; [`Bf16Error::Dim`] naming `x`, `output` or `bias`;
/// [`Bf16Error::Unsupported`] when `backend` cannot run here.
#[allow(
    clippy::too_many_arguments,
    reason = "the product's operands, its block and its options"
)]
pub fn product_bf16(
    a: &PackedRows,
    w: &PackedBf16,
    cols: Range<usize>,
    depth: Range<usize>,
    bias: Option<&[f32]>,
    out: F32ViewMut<'_>,
    accumulate: bool,
    backend: Backend,
) -> Result<(), Bf16Error> {
    let aligned = |r: &Range<usize>, end: usize| {
        r.start <= r.end && r.end <= end && r.start.is_multiple_of(32)
    };
    if !aligned(&cols, w.out_features()) {
        return Err(Bf16Error::Invalid {
            param: "cols",
            requirement: "a range of the weight's output features starting on a multiple of 32",
        });
    }
    // A depth ending inside a k-block of the weight would meet the weight's next inputs
    // with `a`'s zero padding: fine for finite weights, NaN for infinite ones.
    if !aligned(&depth, w.in_features())
        || !(depth.end == w.in_features() || depth.len().is_multiple_of(32))
    {
        return Err(Bf16Error::Invalid {
            param: "depth",
            requirement: "a range of the weight's input features starting on a multiple of 32 \
                          and ending on one or at the last input feature",
        });
    }
    Bf16Error::check_dim("x", "cols (depth)", depth.len(), a.cols())?;
    Bf16Error::check_dim("output", "rows", a.rows(), out.rows())?;
    Bf16Error::check_dim("output", "cols", cols.len(), out.cols())?;
    if let Some(b) = bias {
        Bf16Error::check_dim("bias", "len", cols.len(), b.len())?;
    }
    let kernel = Kernel::new(backend)?;
    let job = Job {
        x: Lhs::Packed(a),
        w,
        panel0: cols.start / crate::packed::PANEL,
        kb0: depth.start / KBLOCK,
        kb: a.k_blocks(),
        bias,
        accumulate,
    };
    kernel.run(&job, out);
    Ok(())
}

/// Below this many multiply-adds the product runs on one thread: the hand-off to a second
/// thread costs more than it saves.
#[cfg(feature = "std")]
const PARALLEL_MIN_MACS: usize = 1 << 22;
/// Thread parts start on multiples of this many rows (one AMX block).
#[cfg(feature = "std")]
const ROW_ALIGN: usize = 32;
/// Thread parts start on multiples of this many columns (two panels).
#[cfg(feature = "std")]
const COL_ALIGN: usize = 32;

/// [`linear_bf16`] on up to `threads` threads of rayon's pool.
///
/// The rows of `x` and `out` are split into independent parts, one per thread (each
/// packs only its own rows); when there are too few rows (fewer than 64 per thread) and
/// enough output columns, the columns are split instead, each part written through a
/// private buffer. Each part is exactly what the one-thread call computes for it, so the
/// result does not depend on `threads`.
///
/// # Errors
/// As [`linear_bf16`]; [`Bf16Error::Invalid`] when `threads == 0`.
#[cfg(feature = "std")]
pub fn linear_bf16_par(
    x: F32View<'_>,
    w: &PackedBf16,
    bias: Option<&[f32]>,
    out: F32ViewMut<'_>,
    accumulate: bool,
    backend: Backend,
    threads: usize,
) -> Result<(), Bf16Error> {
    if threads == 0 {
        return Err(Bf16Error::Invalid {
            param: "threads",
            requirement: "at least 1",
        });
    }
    let (kernel, job) = whole_product(x, w, bias, &out, accumulate, backend)?;
    let (rows, cols) = (x.rows(), out.cols());
    let macs = rows
        .saturating_mul(cols)
        .saturating_mul(w.in_features().max(1));
    let threads = threads.min(macs / PARALLEL_MIN_MACS).max(1);
    if threads > 1 && rows >= 2 * ROW_ALIGN * threads {
        split_rows(kernel, &job, out, threads);
    } else if threads > 1 && cols >= 2 * COL_ALIGN * threads {
        split_cols(kernel, &job, out, threads);
    } else {
        kernel.run(&job, out);
    }
    Ok(())
}

/// `parts` row ranges of `out`, each a multiple of [`ROW_ALIGN`] but the last.
#[cfg(feature = "std")]
fn split_rows(kernel: Kernel, job: &Job<'_>, out: F32ViewMut<'_>, parts: usize) {
    let Lhs::Rows(x) = job.x else {
        // Packed rows are never split (only `linear_bf16_par` splits, and it packs itself).
        kernel.run(job, out);
        return;
    };
    if parts <= 1 {
        kernel.run(job, out);
        return;
    }
    let rows = out.rows();
    let first = parts / 2;
    let mid = (rows * first / parts).div_ceil(ROW_ALIGN) * ROW_ALIGN;
    let (top, bottom) = out.split_rows(mid);
    let top_job = Job {
        x: Lhs::Rows(x.sub_rows(0, mid)),
        ..*job
    };
    let bottom_job = Job {
        x: Lhs::Rows(x.sub_rows(mid, rows - mid)),
        ..*job
    };
    rayon::join(
        || split_rows(kernel, &top_job, top, first),
        || split_rows(kernel, &bottom_job, bottom, parts - first),
    );
}

/// Splits the output columns into `parts` ranges of whole panel pairs; each part computes
/// into its own buffer (seeded with `out` when accumulating), then copies into `out`.
#[cfg(feature = "std")]
fn split_cols(kernel: Kernel, job: &Job<'_>, mut out: F32ViewMut<'_>, parts: usize) {
    use alloc::vec::Vec;

    let (rows, cols) = (out.rows(), out.cols());
    let bounds: Vec<usize> = (0..=parts)
        .map(|p| ((cols * p / parts).div_ceil(COL_ALIGN) * COL_ALIGN).min(cols))
        .collect();
    let mut buffers: Vec<Vec<f32>> = bounds
        .windows(2)
        .map(|r| {
            let width = r[1] - r[0];
            let mut buf = alloc::vec![0.0; rows * width];
            if job.accumulate {
                for (i, dst) in buf.chunks_exact_mut(width.max(1)).enumerate().take(rows) {
                    if let Some(src) = out.row(i) {
                        dst.copy_from_slice(&src[r[0]..r[1]]);
                    }
                }
            }
            buf
        })
        .collect();
    rayon::scope(|s| {
        for (part, buf) in buffers.iter_mut().enumerate() {
            let (c0, c1) = (bounds[part], bounds[part + 1]);
            if c0 == c1 {
                continue;
            }
            let part_job = Job {
                panel0: job.panel0 + c0 / crate::packed::PANEL,
                bias: job.bias.map(|b| &b[c0..c1]),
                ..*job
            };
            s.spawn(move |_| {
                if let Ok(view) = F32ViewMut::new(buf, rows, c1 - c0) {
                    kernel.run(&part_job, view);
                }
            });
        }
    });
    for (part, buf) in buffers.iter().enumerate() {
        let (c0, c1) = (bounds[part], bounds[part + 1]);
        let width = c1 - c0;
        if width == 0 {
            continue;
        }
        for (i, src) in buf.chunks_exact(width).enumerate() {
            if let Some(dst) = out.row_mut(i) {
                dst[c0..c1].copy_from_slice(src);
            }
        }
    }
}
