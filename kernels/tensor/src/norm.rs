//! LayerNorm over the last dimension, as `torch.nn.LayerNorm`: biased variance,
//! `(x − mean) / sqrt(var + eps) · w + b`.

use crate::{MatMut, MatRef, TensorError, math};

fn check(cols: usize, weight: &[f32], bias: &[f32], eps: f32) -> Result<(), TensorError> {
    TensorError::check_dim("layer norm weight", "len", cols, weight.len())?;
    TensorError::check_dim("layer norm bias", "len", cols, bias.len())?;
    if !(eps.is_finite() && eps > 0.0) {
        return Err(TensorError::Invalid {
            param: "eps",
            requirement: "finite and positive",
        });
    }
    Ok(())
}

/// Normalises one row into `out` (mean and variance accumulated in f64, so long rows of
/// large activations keep full f32 accuracy). Two passes, as before; the sums run over
/// [`LANES`] interleaved partial sums so they vectorise (two 4-wide f64 registers on
/// AVX2, see [`math::vectorized`]), which only reorders f64 additions.
fn normalize_row(x: &[f32], weight: &[f32], bias: &[f32], eps: f32, out: &mut [f32]) {
    let lanes = |(x, w, b, eps, out)| normalize_row_lanes(x, w, b, eps, out);
    math::vectorized((x, weight, bias, eps, out), lanes, lanes);
}

/// Partial sums per row pass: one AVX-512 register of f64, two AVX2 ones.
const LANES: usize = 8;

/// `Σ f(v)` over `x` in f64, as [`LANES`] independent partial sums added at the end.
#[inline(always)]
fn lane_sum(x: &[f32], f: impl Fn(f64) -> f64) -> f64 {
    let mut acc = [0.0f64; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for chunk in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(chunk) {
            *a += f(f64::from(v));
        }
    }
    for (a, &v) in acc.iter_mut().zip(chunks.remainder()) {
        *a += f(f64::from(v));
    }
    acc.iter().sum()
}

#[inline(always)]
fn normalize_row_lanes(x: &[f32], weight: &[f32], bias: &[f32], eps: f32, out: &mut [f32]) {
    if x.is_empty() {
        return;
    }
    let n = x.len() as f64;
    let mean = lane_sum(x, |v| v) / n;
    let var = lane_sum(x, |v| (v - mean) * (v - mean)) / n;
    let inv = 1.0 / math::sqrt_f64(var + f64::from(eps));
    for ((o, &v), (&w, &b)) in out.iter_mut().zip(x).zip(weight.iter().zip(bias)) {
        *o = ((f64::from(v) - mean) * inv) as f32 * w + b;
    }
}

/// `out = LayerNorm(x)` row by row.
///
/// # Errors
/// [`TensorError::Dim`] when `weight`, `bias` or `out` disagree with `x`;
/// [`TensorError::Invalid`] for a non-positive `eps`.
pub fn layer_norm(
    x: MatRef<'_>,
    weight: &[f32],
    bias: &[f32],
    eps: f32,
    mut out: MatMut<'_>,
) -> Result<(), TensorError> {
    check(x.cols(), weight, bias, eps)?;
    TensorError::check_dim("output", "rows", x.rows(), out.rows())?;
    TensorError::check_dim("output", "cols", x.cols(), out.cols())?;
    for i in 0..x.rows() {
        normalize_row(x.row(i), weight, bias, eps, out.row_mut(i));
    }
    Ok(())
}

/// LayerNorm in place.
///
/// # Errors
/// As [`layer_norm`].
pub fn layer_norm_inplace(
    mut x: MatMut<'_>,
    weight: &[f32],
    bias: &[f32],
    eps: f32,
) -> Result<(), TensorError> {
    check(x.cols(), weight, bias, eps)?;
    let mut row = alloc::vec![0.0f32; x.cols()];
    for i in 0..x.rows() {
        row.copy_from_slice(x.row(i));
        normalize_row(&row, weight, bias, eps, x.row_mut(i));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mat;

    #[test]
    fn normalises_to_zero_mean_unit_variance() {
        let x = [1.0, 2.0, 3.0, 4.0];
        let mut out = Mat::zeros(1, 4);
        layer_norm(
            MatRef::new(&x, 1, 4).unwrap(),
            &[1.0; 4],
            &[0.0; 4],
            1e-6,
            out.as_mut(),
        )
        .unwrap();
        let expect = [-1.3416, -0.4472, 0.4472, 1.3416];
        for (a, b) in out.data().iter().zip(expect) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
        let mut y = Mat::from_vec(x.to_vec(), 1, 4).unwrap();
        layer_norm_inplace(y.as_mut(), &[1.0; 4], &[0.0; 4], 1e-6).unwrap();
        assert_eq!(y, out);
        assert!(layer_norm_inplace(y.as_mut(), &[1.0; 3], &[0.0; 4], 1e-6).is_err());
        assert!(layer_norm_inplace(y.as_mut(), &[1.0; 4], &[0.0; 4], 0.0).is_err());
    }
}
