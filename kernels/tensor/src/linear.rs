//! `y = x Wᵀ + b` with the weight stored `(out, in)`, as `torch.nn.Linear`.

use crate::{MatMut, MatRef, Par, TensorError};

/// Below this many multiply-adds a matmul runs on one thread: on small products the
/// thread hand-off costs more than it saves (measured with faer on 2 cores).
#[cfg(feature = "std")]
const PARALLEL_MIN_FLOPS: usize = 1 << 24;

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

/// `out = x Wᵀ + b`: `x (n, in)`, `weight (out, in)`, `bias (out)`, `out (n, out)`.
///
/// # Errors
/// [`TensorError::Dim`] naming `weight`, `bias` or `output` when the shapes disagree.
pub fn linear(
    x: MatRef<'_>,
    weight: MatRef<'_>,
    bias: Option<&[f32]>,
    mut out: MatMut<'_>,
    par: Par,
) -> Result<(), TensorError> {
    check(&x, &weight, bias, &out)?;
    matmul_transposed(x, weight, out.reborrow(), false, par);
    if let Some(b) = bias {
        add_bias(out, b);
    }
    Ok(())
}

/// `out += x Wᵀ + b`, the residual form `x = x + proj(y)`, without a temporary.
///
/// # Errors
/// As [`linear`].
pub fn linear_add(
    x: MatRef<'_>,
    weight: MatRef<'_>,
    bias: Option<&[f32]>,
    mut out: MatMut<'_>,
    par: Par,
) -> Result<(), TensorError> {
    check(&x, &weight, bias, &out)?;
    matmul_transposed(x, weight, out.reborrow(), true, par);
    if let Some(b) = bias {
        add_bias(out, b);
    }
    Ok(())
}

/// `out = a · b`: `a (n, k)`, `b (k, m)`, `out (n, m)` — the plain product, for attention's
/// `P · V`. (`linear` is the `x · Wᵀ` form.)
///
/// # Errors
/// [`TensorError::Dim`] naming `rhs` or `output` when the shapes disagree.
pub fn matmul(a: MatRef<'_>, b: MatRef<'_>, out: MatMut<'_>, par: Par) -> Result<(), TensorError> {
    check_plain(&a, &b, &out)?;
    matmul_plain(a, b, out, false, par);
    Ok(())
}

/// `out += a · b`; see [`matmul`].
///
/// # Errors
/// As [`matmul`].
pub fn matmul_add(
    a: MatRef<'_>,
    b: MatRef<'_>,
    out: MatMut<'_>,
    par: Par,
) -> Result<(), TensorError> {
    check_plain(&a, &b, &out)?;
    matmul_plain(a, b, out, true, par);
    Ok(())
}

fn check_plain(a: &MatRef<'_>, b: &MatRef<'_>, out: &MatMut<'_>) -> Result<(), TensorError> {
    TensorError::check_dim("rhs", "rows", a.cols(), b.rows())?;
    TensorError::check_dim("output", "rows", a.rows(), out.rows())?;
    TensorError::check_dim("output", "cols", b.cols(), out.cols())
}

fn matmul_plain(a: MatRef<'_>, b: MatRef<'_>, mut out: MatMut<'_>, accumulate: bool, par: Par) {
    if out.rows() == 0 || out.cols() == 0 {
        return;
    }
    if a.cols() == 0 {
        if !accumulate {
            out.fill(0.0);
        }
        return;
    }
    #[cfg(feature = "std")]
    {
        let flops = a.rows() * a.cols() * b.cols();
        let par = match par {
            Par::Threads(n) if flops >= PARALLEL_MIN_FLOPS => faer::Par::Rayon(n),
            _ => faer::Par::Seq,
        };
        let (as_, a_stride) = a.raw_parts();
        let (bs, b_stride) = b.raw_parts();
        let (rows, cols) = (out.rows(), out.cols());
        let (os, o_stride) = out.raw_parts_mut();
        let lhs = faer::MatRef::from_row_major_slice_with_stride(as_, a.rows(), a.cols(), a_stride);
        let rhs = faer::MatRef::from_row_major_slice_with_stride(bs, b.rows(), b.cols(), b_stride);
        let dst = row_major_mut(os, rows, cols, o_stride);
        let accum = if accumulate {
            faer::Accum::Add
        } else {
            faer::Accum::Replace
        };
        faer::linalg::matmul::matmul(dst, accum, lhs, rhs, 1.0f32, par);
    }
    #[cfg(not(feature = "std"))]
    {
        let _ = par;
        portable_matmul(a, b, out, accumulate);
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

/// `out (+)= x · wᵀ`, shapes already checked.
fn matmul_transposed(
    x: MatRef<'_>,
    w: MatRef<'_>,
    mut out: MatMut<'_>,
    accumulate: bool,
    par: Par,
) {
    if out.rows() == 0 || out.cols() == 0 {
        return;
    }
    if x.cols() == 0 {
        if !accumulate {
            out.fill(0.0);
        }
        return;
    }
    #[cfg(feature = "std")]
    {
        let flops = x.rows() * x.cols() * w.rows();
        let par = match par {
            Par::Threads(n) if flops >= PARALLEL_MIN_FLOPS => faer::Par::Rayon(n),
            _ => faer::Par::Seq,
        };
        let (xs, x_stride) = x.raw_parts();
        let (ws, w_stride) = w.raw_parts();
        let (rows, cols) = (out.rows(), out.cols());
        let (os, o_stride) = out.raw_parts_mut();
        let lhs = faer::MatRef::from_row_major_slice_with_stride(xs, x.rows(), x.cols(), x_stride);
        let rhs = faer::MatRef::from_row_major_slice_with_stride(ws, w.rows(), w.cols(), w_stride)
            .transpose();
        let dst = row_major_mut(os, rows, cols, o_stride);
        let accum = if accumulate {
            faer::Accum::Add
        } else {
            faer::Accum::Replace
        };
        faer::linalg::matmul::matmul(dst, accum, lhs, rhs, 1.0f32, par);
    }
    #[cfg(not(feature = "std"))]
    {
        let _ = par;
        portable_matmul_transposed(x, w, out, accumulate);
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
        linear_add(xv, wv, None, acc.as_mut(), Par::Seq).unwrap();
        assert_eq!(acc.data(), &[-1.0, 4.0, -1.0, 8.5]);
        let mut portable = Mat::zeros(2, 2);
        portable_matmul_transposed(xv, wv, portable.as_mut(), false);
        assert_eq!(portable.data(), &[-2.0, 3.0, -2.0, 7.5]);
        // a · b with b = wᵀ equals x · wᵀ.
        let wt = [1.0, 0.5, 0.0, 0.5, -1.0, 0.5];
        let wtv = MatRef::new(&wt, 3, 2).unwrap();
        let mut plain = Mat::zeros(2, 2);
        matmul(xv, wtv, plain.as_mut(), Par::Seq).unwrap();
        assert_eq!(plain, portable);
        let mut plain_portable = Mat::zeros(2, 2);
        portable_matmul(xv, wtv, plain_portable.as_mut(), false);
        assert_eq!(plain_portable, portable);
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
