//! `y = x Wᵀ + b` with the weight stored `(out, in)`, as `torch.nn.Linear`.

use core::ops::Range;

use crate::{MatMut, MatRef, Par, TensorError};

/// Below this many multiply-adds a matmul runs on one thread: on small products the
/// thread hand-off costs more than it saves (measured with faer on 2 cores).
#[cfg(feature = "std")]
const PARALLEL_MIN_FLOPS: usize = 1 << 24;

/// Thread slabs start on multiples of this many rows or columns.
#[cfg(feature = "std")]
const SLAB_ALIGN: usize = 16;

fn check(
    x: &MatRef<'_>,
    weight: &MatRef<'_>,
    bias: Option<&[f32]>,
    out: &MatMut<'_>,
) -> Result<(), TensorError> {
    TensorError::check_dim("weight", "cols (in features)", x.cols(), weight.cols())?;
    TensorError::check_dim("output", "rows", x.rows(), out.rows())?;
    TensorError::check_dim("output", "cols (out features)", weight.rows(), out.cols())?;
    if let Some(b) = bias {
        TensorError::check_dim("bias", "len", weight.rows(), b.len())?;
    }
    Ok(())
}

/// What a product does with its output: overwrite it, or add to it (the residual form
/// `x = x + proj(y)`, without a temporary).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Store {
    /// `out = product`.
    Overwrite,
    /// `out += product`.
    Add,
}

impl Store {
    fn accumulates(self) -> bool {
        self == Self::Add
    }
}

/// `out = x Wᵀ + b`: `x (n, in)`, `weight (out, in)`, `bias (out)`, `out (n, out)`.
///
/// # Errors
/// [`TensorError::Dim`] naming `weight`, `bias` or `output` when the shapes disagree.
pub fn linear(
    x: MatRef<'_>,
    weight: MatRef<'_>,
    bias: Option<&[f32]>,
    out: MatMut<'_>,
    par: Par,
) -> Result<(), TensorError> {
    linear_store(x, weight, bias, out, Store::Overwrite, par)
}

/// [`linear`], overwriting `out` or adding to it as `store` says.
///
/// # Errors
/// As [`linear`].
pub fn linear_store(
    x: MatRef<'_>,
    weight: MatRef<'_>,
    bias: Option<&[f32]>,
    out: MatMut<'_>,
    store: Store,
    par: Par,
) -> Result<(), TensorError> {
    check(&x, &weight, bias, &out)?;
    product(
        x,
        Right::Transposed(weight),
        bias,
        out,
        store.accumulates(),
        par,
    );
    Ok(())
}

/// `out = a · b` or `out += a · b` as `store` says: `a (n, k)`, `b (k, m)`, `out (n, m)` —
/// the plain product, for attention's `P · V`. ([`linear`] is the `x · Wᵀ` form.)
///
/// # Errors
/// [`TensorError::Dim`] naming `rhs` or `output` when the shapes disagree.
pub fn matmul(
    a: MatRef<'_>,
    b: MatRef<'_>,
    out: MatMut<'_>,
    store: Store,
    par: Par,
) -> Result<(), TensorError> {
    check_plain(&a, &b, &out)?;
    product(a, Right::Plain(b), None, out, store.accumulates(), par);
    Ok(())
}

fn check_plain(a: &MatRef<'_>, b: &MatRef<'_>, out: &MatMut<'_>) -> Result<(), TensorError> {
    TensorError::check_dim("rhs", "rows", a.cols(), b.rows())?;
    TensorError::check_dim("output", "rows", a.rows(), out.rows())?;
    TensorError::check_dim("output", "cols", b.cols(), out.cols())
}

/// A right-hand side `B (k × m)` packed once for many products `a · B[depth, cols]` — an
/// attention's keys or values, multiplied by every query block. With `std` on an AVX-512 or
/// AVX2 CPU it holds the GEMM micro-kernel's panels, so the products skip packing `B`;
/// elsewhere a row-major copy.
#[derive(Clone, Debug)]
pub struct PackedMat {
    repr: PackedRepr,
}

#[derive(Clone, Debug)]
enum PackedRepr {
    #[cfg(feature = "std")]
    Panels(crate::gemm::Packed),
    Plain(crate::Mat),
}

impl PackedMat {
    /// `B = wᵀ` for `w (m × k)`: the form of `q · kᵀ`, with `w` the keys.
    pub fn transposed(w: MatRef<'_>) -> Self {
        let mut packed = Self::empty();
        packed.refill(w, true);
        packed
    }

    /// `B = b` for `b (k × m)`: the form of `p · v`.
    pub fn plain(b: MatRef<'_>) -> Self {
        let mut packed = Self::empty();
        packed.refill(b, false);
        packed
    }

    /// Packs `B = wᵀ` in place of what this held, reusing its memory (see
    /// [`transposed`](Self::transposed)).
    pub fn refill_transposed(&mut self, w: MatRef<'_>) {
        self.refill(w, true);
    }

    /// Packs `B = b` in place of what this held, reusing its memory (see
    /// [`plain`](Self::plain)).
    pub fn refill_plain(&mut self, b: MatRef<'_>) {
        self.refill(b, false);
    }

    fn empty() -> Self {
        Self {
            repr: PackedRepr::Plain(crate::Mat::zeros(0, 0)),
        }
    }

    /// Packs `B = source` (or `sourceᵀ` when `transposed`): the micro-kernel's panels where
    /// our GEMM runs (reusing the panels' memory), else a row-major copy.
    fn refill(&mut self, source: MatRef<'_>, transposed: bool) {
        #[cfg(feature = "std")]
        if let Some(isa) = crate::gemm::selected()
            && source.rows() > 0
            && source.cols() > 0
        {
            let (data, stride) = source.raw_parts();
            let (rhs, k, m) = if transposed {
                let rhs = crate::gemm::Rhs::Transposed { w: data, stride };
                (rhs, source.cols(), source.rows())
            } else {
                let rhs = crate::gemm::Rhs::Plain { b: data, stride };
                (rhs, source.rows(), source.cols())
            };
            match &mut self.repr {
                PackedRepr::Panels(p) => p.refill(isa, rhs, k, m),
                PackedRepr::Plain(_) => {
                    self.repr = PackedRepr::Panels(crate::gemm::Packed::new(isa, rhs, k, m));
                }
            }
            return;
        }
        let plain = if transposed {
            let mut t = crate::Mat::zeros(source.cols(), source.rows());
            for (i, row) in source.iter_rows().enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    t.row_mut(j)[i] = v;
                }
            }
            t
        } else {
            source.to_mat()
        };
        self.repr = PackedRepr::Plain(plain);
    }

    /// Rows of `B` (the inner dimension `k`).
    pub fn rows(&self) -> usize {
        match &self.repr {
            #[cfg(feature = "std")]
            PackedRepr::Panels(p) => p.k,
            PackedRepr::Plain(m) => m.rows(),
        }
    }

    /// Columns of `B`.
    pub fn cols(&self) -> usize {
        match &self.repr {
            #[cfg(feature = "std")]
            PackedRepr::Panels(p) => p.m,
            PackedRepr::Plain(m) => m.cols(),
        }
    }

    /// Whether [`matmul_packed`] can take the block `B[depth, cols]`: always for the
    /// row-major copy; for panels, blocks that start on the packing's slice boundaries (a
    /// multiple of 256 rows; a multiple of 32 columns within one block of 1024, or running
    /// to the end) and end on one or at the end.
    pub fn fits(&self, depth: &Range<usize>, cols: &Range<usize>) -> bool {
        let inside = depth.start < depth.end
            && depth.end <= self.rows()
            && cols.start < cols.end
            && cols.end <= self.cols();
        match &self.repr {
            #[cfg(feature = "std")]
            PackedRepr::Panels(p) => inside && p.supports(cols, depth),
            PackedRepr::Plain(_) => inside,
        }
    }
}

/// `out = a · B[depth, cols]` (or `+=`, as `store` says) on the calling thread, for a [`PackedMat`] `B`: `a` has
/// `depth.len()` columns, `out` has `a.rows()` rows and `cols.len()` columns. The same
/// arithmetic as [`matmul`] on the unpacked block, bit for bit.
///
/// # Errors
/// [`TensorError::Dim`] for shapes that disagree; [`TensorError::Invalid`] for a block that
/// does not [`fit`](PackedMat::fits).
pub fn matmul_packed(
    a: MatRef<'_>,
    b: &PackedMat,
    depth: Range<usize>,
    cols: Range<usize>,
    #[cfg_attr(
        not(feature = "std"),
        allow(unused_mut, reason = "only the std panel path writes through `out`")
    )]
    mut out: MatMut<'_>,
    store: Store,
) -> Result<(), TensorError> {
    if !b.fits(&depth, &cols) {
        return Err(TensorError::Invalid {
            param: "packed block",
            requirement: "inside B and on the packing's slice boundaries",
        });
    }
    TensorError::check_dim("lhs", "cols", depth.len(), a.cols())?;
    TensorError::check_dim("output", "rows", a.rows(), out.rows())?;
    TensorError::check_dim("output", "cols", cols.len(), out.cols())?;
    match &b.repr {
        #[cfg(feature = "std")]
        PackedRepr::Panels(packed) => {
            if out.rows() == 0 {
                return Ok(());
            }
            let (data, stride) = a.raw_parts();
            let lhs = crate::gemm::Lhs { data, stride };
            let (rows, width) = (out.rows(), out.cols());
            let multiply_adds = rows * width * depth.len();
            let (os, o_stride) = out.raw_parts_mut();
            let dst = crate::gemm::Dst {
                data: os,
                rows,
                cols: width,
                stride: o_stride,
            };
            crate::counters::timed(multiply_adds, 1, || {
                let accumulate = store.accumulates();
                crate::gemm::gemm_packed(dst, lhs, packed, cols, depth, None, accumulate, 1);
            });
            Ok(())
        }
        PackedRepr::Plain(m) => {
            let block = m.as_ref().row_block(depth.start, depth.len())?;
            let block = block.columns(cols.start, cols.len())?;
            matmul(a, block, out, store, Par::Seq)
        }
    }
}

/// The portable `a · b`: axpy rows of `b` into each output row (contiguous inner loop).
#[cfg_attr(
    feature = "std",
    allow(
        dead_code,
        reason = "the std build uses faer; tests still exercise this"
    )
)]
pub(crate) fn portable_matmul(a: MatRef<'_>, b: MatRef<'_>, mut out: MatMut<'_>, accumulate: bool) {
    for i in 0..a.rows() {
        let ai = a.row(i);
        let oi = out.row_mut(i);
        if !accumulate {
            oi.fill(0.0);
        }
        for (p, &s) in ai.iter().enumerate() {
            for (o, &v) in oi.iter_mut().zip(b.row(p)) {
                *o += s * v;
            }
        }
    }
}

/// `dst (+)= lhs · rhs`, then `+ bias` on every row, on up to `par` threads.
///
/// The threads do not share one faer matmul: `dst` is cut into one slab per thread along
/// its longer side (output features for a projection, tokens for a thin output) and each
/// slab is an independent sequential faer matmul on a rayon worker. faer's own parallel
/// matmul deals small tiles to its threads through spinning barriers: at the ViT-L shapes
/// on a busy two-core machine those burn CPU while the other thread is descheduled, and
/// two sequential halves did 5–30 % more work per CPU-second, at the same speed when the
/// machine is idle (`cargo bench -p unicorrn-tensor --bench vit_shapes`). Every output
/// element still sums its products in the same order as the sequential call, so the result
/// does not depend on the thread count. Each thread adds the bias to its own slab.
#[cfg(feature = "std")]
fn faer_matmul(
    dst: faer::MatMut<'_, f32>,
    lhs: faer::MatRef<'_, f32>,
    rhs: faer::MatRef<'_, f32>,
    bias: Option<&[f32]>,
    accumulate: bool,
    par: Par,
) {
    let multiply_adds = dst.nrows() * dst.ncols() * lhs.ncols();
    let threads = if multiply_adds >= PARALLEL_MIN_FLOPS {
        par.degree()
    } else {
        1
    };
    crate::counters::timed(multiply_adds, threads, || {
        slabs(dst, lhs, rhs, bias, accumulate, threads);
    });
}

/// Splits `dst` into `parts` slabs of about equal size and multiplies them in parallel.
#[cfg(feature = "std")]
fn slabs(
    mut dst: faer::MatMut<'_, f32>,
    lhs: faer::MatRef<'_, f32>,
    rhs: faer::MatRef<'_, f32>,
    bias: Option<&[f32]>,
    accumulate: bool,
    parts: usize,
) {
    let long_side = dst.nrows().max(dst.ncols());
    // Slab edges on multiples of 16 rows/columns keep faer's micro-tiles whole.
    let parts = parts.min(long_side / SLAB_ALIGN).max(1);
    if parts == 1 {
        let accum = if accumulate {
            faer::Accum::Add
        } else {
            faer::Accum::Replace
        };
        faer::linalg::matmul::matmul(dst.as_mut(), accum, lhs, rhs, 1.0f32, faer::Par::Seq);
        if let Some(bias) = bias {
            for row in dst.row_iter_mut() {
                let row = row
                    .try_as_row_major_mut()
                    .expect("row-major outputs have contiguous rows");
                for (o, b) in row.as_slice_mut().iter_mut().zip(bias) {
                    *o += *b;
                }
            }
        }
        return;
    }
    let first = parts / 2;
    let cut = (long_side * first / parts)
        .next_multiple_of(SLAB_ALIGN)
        .min(long_side);
    if dst.ncols() >= dst.nrows() {
        let (d0, d1) = dst.split_at_col_mut(cut);
        let (r0, r1) = rhs.split_at_col(cut);
        let (b0, b1) = match bias {
            Some(b) => (Some(&b[..cut]), Some(&b[cut..])),
            None => (None, None),
        };
        rayon::join(
            || slabs(d0, lhs, r0, b0, accumulate, first),
            || slabs(d1, lhs, r1, b1, accumulate, parts - first),
        );
    } else {
        let (d0, d1) = dst.split_at_row_mut(cut);
        let (l0, l1) = lhs.split_at_row(cut);
        rayon::join(
            || slabs(d0, l0, rhs, bias, accumulate, first),
            || slabs(d1, l1, rhs, bias, accumulate, parts - first),
        );
    }
}

/// Our packed GEMM ([`crate::gemm`]) on up to `par` threads when the product is large
/// enough to share, counted by [`crate::counters`].
#[cfg(feature = "std")]
#[allow(
    clippy::too_many_arguments,
    reason = "the product's operands and options"
)]
fn own_gemm(
    isa: crate::gemm::Isa,
    dst: crate::gemm::Dst<'_>,
    lhs: crate::gemm::Lhs<'_>,
    rhs: crate::gemm::Rhs<'_>,
    k: usize,
    bias: Option<&[f32]>,
    accumulate: bool,
    par: Par,
) {
    let multiply_adds = dst.rows * dst.cols * k;
    let threads = if multiply_adds >= PARALLEL_MIN_FLOPS {
        par.degree()
    } else {
        1
    };
    crate::counters::timed(multiply_adds, threads, || {
        crate::gemm::gemm(isa, dst, lhs, rhs, k, bias, accumulate, threads);
    });
}

/// A faer view of a row-major buffer, built as the transpose of a column-major one:
/// faer 0.24.4's `from_row_major_slice_with_stride_mut` swaps the two strides.
#[cfg(feature = "std")]
fn row_major_mut(
    data: &mut [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
) -> faer::MatMut<'_, f32> {
    faer::MatMut::from_column_major_slice_with_stride_mut(data, cols, rows, row_stride)
        .transpose_mut()
}

fn add_bias(mut out: MatMut<'_>, bias: &[f32]) {
    for i in 0..out.rows() {
        for (o, b) in out.row_mut(i).iter_mut().zip(bias) {
            *o += *b;
        }
    }
}

/// The right operand of a product: `b` as stored (`a · b`), or a weight `w (out, in)` used
/// transposed (`x · wᵀ`, as `torch.nn.Linear`).
#[derive(Clone, Copy)]
enum Right<'a> {
    Plain(MatRef<'a>),
    Transposed(MatRef<'a>),
}

/// `out (+)= a · right + bias`, shapes already checked: our GEMM where the CPU has one, else
/// faer (with `std`) or the portable loops.
fn product(
    a: MatRef<'_>,
    right: Right<'_>,
    bias: Option<&[f32]>,
    mut out: MatMut<'_>,
    accumulate: bool,
    par: Par,
) {
    if out.rows() == 0 || out.cols() == 0 {
        return;
    }
    if a.cols() == 0 {
        if !accumulate {
            out.fill(0.0);
        }
        if let Some(b) = bias {
            add_bias(out, b);
        }
        return;
    }
    #[cfg(feature = "std")]
    {
        let (a_data, a_stride) = a.raw_parts();
        let (rows, cols) = (out.rows(), out.cols());
        let (out_data, out_stride) = out.raw_parts_mut();
        let (b, transposed) = match right {
            Right::Plain(b) => (b, false),
            Right::Transposed(w) => (w, true),
        };
        let (b_data, b_stride) = b.raw_parts();
        if let Some(isa) = crate::gemm::selected() {
            let rhs = if transposed {
                crate::gemm::Rhs::Transposed {
                    w: b_data,
                    stride: b_stride,
                }
            } else {
                crate::gemm::Rhs::Plain {
                    b: b_data,
                    stride: b_stride,
                }
            };
            let lhs = crate::gemm::Lhs {
                data: a_data,
                stride: a_stride,
            };
            let dst = crate::gemm::Dst {
                data: out_data,
                rows,
                cols,
                stride: out_stride,
            };
            own_gemm(isa, dst, lhs, rhs, a.cols(), bias, accumulate, par);
            return;
        }
        let lhs =
            faer::MatRef::from_row_major_slice_with_stride(a_data, a.rows(), a.cols(), a_stride);
        let rhs =
            faer::MatRef::from_row_major_slice_with_stride(b_data, b.rows(), b.cols(), b_stride);
        // `Wᵀ` as a view: no copy; faer packs it as it packs any operand.
        let rhs = if transposed { rhs.transpose() } else { rhs };
        let dst = row_major_mut(out_data, rows, cols, out_stride);
        faer_matmul(dst, lhs, rhs, bias, accumulate, par);
    }
    #[cfg(not(feature = "std"))]
    {
        let _ = par;
        match right {
            Right::Plain(b) => portable_matmul(a, b, out.reborrow(), accumulate),
            Right::Transposed(w) => portable_matmul_transposed(a, w, out.reborrow(), accumulate),
        }
        if let Some(b) = bias {
            add_bias(out, b);
        }
    }
}

/// The portable path: one dot product per output, four lanes of partial sums so the
/// compiler can vectorise it.
#[cfg_attr(
    feature = "std",
    allow(
        dead_code,
        reason = "the std build uses faer; tests still exercise this"
    )
)]
pub(crate) fn portable_matmul_transposed(
    x: MatRef<'_>,
    w: MatRef<'_>,
    mut out: MatMut<'_>,
    accumulate: bool,
) {
    for i in 0..x.rows() {
        let xi = x.row(i);
        let oi = out.row_mut(i);
        for (o, j) in oi.iter_mut().zip(0..w.rows()) {
            let d = dot(xi, w.row(j));
            *o = if accumulate { *o + d } else { d };
        }
    }
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = a.len() / 8;
    for c in 0..chunks {
        let (ac, bc) = (&a[c * 8..c * 8 + 8], &b[c * 8..c * 8 + 8]);
        for l in 0..8 {
            acc[l] += ac[l] * bc[l];
        }
    }
    let mut tail = 0.0;
    for k in chunks * 8..a.len() {
        tail += a[k] * b[k];
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mat;

    #[test]
    fn small_linear_matches_hand_computation() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let w = [1.0, 0.0, -1.0, 0.5, 0.5, 0.5];
        let b = [10.0, 20.0];
        let mut out = Mat::zeros(2, 2);
        let xv = MatRef::new(&x, 2, 3).unwrap();
        let wv = MatRef::new(&w, 2, 3).unwrap();
        linear(xv, wv, Some(&b), out.as_mut(), Par::Seq).unwrap();
        assert_eq!(out.data(), &[8.0, 23.0, 8.0, 27.5]);
        let mut acc = Mat::from_vec(alloc::vec![1.0; 4], 2, 2).unwrap();
        linear_store(xv, wv, None, acc.as_mut(), Store::Add, Par::Seq).unwrap();
        assert_eq!(acc.data(), &[-1.0, 4.0, -1.0, 8.5]);
        let mut portable = Mat::zeros(2, 2);
        portable_matmul_transposed(xv, wv, portable.as_mut(), false);
        assert_eq!(portable.data(), &[-2.0, 3.0, -2.0, 7.5]);
        // a · b with b = wᵀ equals x · wᵀ.
        let wt = [1.0, 0.5, 0.0, 0.5, -1.0, 0.5];
        let wtv = MatRef::new(&wt, 3, 2).unwrap();
        let mut plain = Mat::zeros(2, 2);
        matmul(xv, wtv, plain.as_mut(), Store::Overwrite, Par::Seq).unwrap();
        assert_eq!(plain, portable);
        let mut plain_portable = Mat::zeros(2, 2);
        portable_matmul(xv, wtv, plain_portable.as_mut(), false);
        assert_eq!(plain_portable, portable);
    }

    fn filled(rows: usize, cols: usize, seed: u32) -> Mat {
        Mat::pseudo_random(rows, cols, seed)
    }

    /// Above the parallel threshold the product is split into per-thread slabs — by output
    /// columns when the output is wide, by rows when it is tall — and each element must
    /// come out bit for bit as on one thread, into strided outputs and when accumulating.
    #[test]
    fn thread_slabs_give_the_sequential_result_exactly() {
        let two = Par::threads(2);
        // (tokens, in, out): wide (256 columns split), tall (1400 rows split), uneven.
        for (n, k, m) in [(96, 1024, 256), (1400, 200, 64), (333, 530, 121)] {
            assert!(
                n * k * m >= PARALLEL_MIN_FLOPS,
                "{n}x{k}x{m} must take the slab path"
            );
            let x = filled(n, k, 1);
            let w = filled(m, k, 2);
            let b = filled(1, m, 3);
            let mut seq = Mat::zeros(n, m);
            let mut par = Mat::zeros(n, m);
            linear(
                x.as_ref(),
                w.as_ref(),
                Some(b.data()),
                seq.as_mut(),
                Par::Seq,
            )
            .unwrap();
            linear(x.as_ref(), w.as_ref(), Some(b.data()), par.as_mut(), two).unwrap();
            assert_eq!(seq, par, "linear {n}x{k}x{m}");
            // Accumulating into the middle columns of a wider matrix.
            let start = filled(n, m + 7, 4);
            let (mut seq_acc, mut par_acc) = (start.clone(), start);
            for (acc, p) in [(&mut seq_acc, Par::Seq), (&mut par_acc, two)] {
                let mut acc = acc.as_mut();
                let cols = acc.columns_mut(3, m).unwrap();
                linear_store(x.as_ref(), w.as_ref(), None, cols, Store::Add, p).unwrap();
            }
            assert_eq!(seq_acc, par_acc, "linear_store Add {n}x{k}x{m}");
            let wt = filled(k, m, 5);
            let (mut seq_mm, mut par_mm) = (Mat::zeros(n, m), Mat::zeros(n, m));
            matmul(
                x.as_ref(),
                wt.as_ref(),
                seq_mm.as_mut(),
                Store::Overwrite,
                Par::Seq,
            )
            .unwrap();
            matmul(
                x.as_ref(),
                wt.as_ref(),
                par_mm.as_mut(),
                Store::Overwrite,
                two,
            )
            .unwrap();
            assert_eq!(seq_mm, par_mm, "matmul {n}x{k}x{m}");
            let mut portable = Mat::zeros(n, m);
            portable_matmul(x.as_ref(), wt.as_ref(), portable.as_mut(), false);
            for (a, b) in portable.data().iter().zip(par_mm.data()) {
                assert!((a - b).abs() < 1e-3, "matmul {n}x{k}x{m}: {a} vs {b}");
            }
        }
    }

    /// Products from a packed `B` equal the same products from the unpacked block, bit for
    /// bit, for blocks on the slice boundaries (both storage orders, accumulating or not);
    /// blocks off them are refused by name.
    #[test]
    fn packed_products_equal_unpacked_ones() {
        let (k, m) = (600, 1100);
        let b = filled(k, m, 11);
        let bt = {
            let mut t = Mat::zeros(m, k);
            for i in 0..k {
                for j in 0..m {
                    t.row_mut(j)[i] = b.row(i)[j];
                }
            }
            t
        };
        // Refilled from other shapes: the memory is reused, the answers are the same.
        let mut plain = PackedMat::plain(filled(30, 70, 1).as_ref());
        plain.refill_plain(b.as_ref());
        let mut transposed = PackedMat::transposed(filled(9, 3, 2).as_ref());
        transposed.refill_transposed(bt.as_ref());
        assert_eq!((plain.rows(), plain.cols()), (k, m));
        assert_eq!((transposed.rows(), transposed.cols()), (k, m));
        for (depth, cols) in [
            (0..k, 0..m),
            (256..512, 0..1024),
            (512..k, 32..200),
            (0..256, 1024..m),
            (256..k, 992..1024),
        ] {
            let a = filled(37, depth.len(), 12);
            let block = b.as_ref().row_block(depth.start, depth.len()).unwrap();
            let block = block.columns(cols.start, cols.len()).unwrap();
            for store in [Store::Overwrite, Store::Add] {
                let start = filled(37, cols.len(), 13);
                let mut want = start.clone();
                matmul(a.as_ref(), block, want.as_mut(), store, Par::Seq).unwrap();
                for packed in [&plain, &transposed] {
                    assert!(packed.fits(&depth, &cols), "{depth:?} {cols:?}");
                    let mut got = start.clone();
                    matmul_packed(
                        a.as_ref(),
                        packed,
                        depth.clone(),
                        cols.clone(),
                        got.as_mut(),
                        store,
                    )
                    .unwrap();
                    assert_eq!(got, want, "{depth:?} {cols:?} {store:?}");
                }
            }
        }
        if crate::gemm::selected().is_some() {
            for (depth, cols) in [
                (100..300, 0..64),
                (0..300, 0..64),
                (0..k, 5..64),
                (0..k, 1000..1100),
            ] {
                assert!(!plain.fits(&depth, &cols), "{depth:?} {cols:?}");
                let a = filled(3, depth.len(), 1);
                let mut out = Mat::zeros(3, cols.len());
                let err = matmul_packed(
                    a.as_ref(),
                    &plain,
                    depth,
                    cols,
                    out.as_mut(),
                    Store::Overwrite,
                );
                assert!(matches!(
                    err,
                    Err(TensorError::Invalid {
                        param: "packed block",
                        ..
                    })
                ));
            }
        }
    }

    #[test]
    fn shape_errors_name_the_tensor() {
        let x = [0.0; 6];
        let w = [0.0; 4];
        let mut out = Mat::zeros(2, 2);
        let err = linear(
            MatRef::new(&x, 2, 3).unwrap(),
            MatRef::new(&w, 2, 2).unwrap(),
            None,
            out.as_mut(),
            Par::Seq,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            TensorError::Dim {
                tensor: "weight",
                ..
            }
        ));
    }
}
