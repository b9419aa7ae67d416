//! Linear, LayerNorm and Mlp, loaded by their official names.

use alloc::vec::Vec;

use unicorrn_tensor::{
    Mat, MatMut, MatRef, Par, TensorError, gelu_inplace, layer_norm, layer_norm_inplace,
};

use crate::{Param, WeightPath};

/// `y = x Wᵀ + b`, weight stored `(out, in)` (`weight`, `bias`).
#[derive(Clone, Debug)]
pub struct Linear {
    weight: Param,
    bias: Option<Param>,
}

impl Linear {
    /// Loads `path.weight` `(out, in)` and, if `bias`, `path.bias` `(out)`.
    pub fn load(
        path: &WeightPath<'_>,
        in_features: usize,
        out_features: usize,
        bias: bool,
    ) -> Self {
        Self {
            weight: path.param("weight", &[out_features, in_features]),
            bias: bias.then(|| path.param("bias", &[out_features])),
        }
    }

    /// A layer from already-loaded parameters; a weight of more than two dimensions (a
    /// convolution's `(out, in, kh, kw)`) acts on its flattened trailing dimensions.
    pub fn from_params(weight: Param, bias: Option<Param>) -> Self {
        Self { weight, bias }
    }

    /// Input width.
    pub fn in_features(&self) -> usize {
        self.weight.mat().cols()
    }

    /// Output width.
    pub fn out_features(&self) -> usize {
        self.weight.mat().rows()
    }

    /// The weight as an `(out, in)` matrix.
    pub fn weight(&self) -> MatRef<'_> {
        self.weight.mat()
    }

    /// The bias, if any.
    pub fn bias(&self) -> Option<&[f32]> {
        self.bias.as_ref().map(Param::data)
    }

    /// `out = x Wᵀ + b`.
    ///
    /// # Errors
    /// [`TensorError`] when `x` or `out` have the wrong width or row count.
    pub fn forward(&self, x: MatRef<'_>, out: MatMut<'_>, par: Par) -> Result<(), TensorError> {
        unicorrn_tensor::linear(x, self.weight(), self.bias(), out, par)
    }

    /// `out += x Wᵀ + b` (a residual connection without a temporary).
    ///
    /// # Errors
    /// As [`Linear::forward`].
    pub fn forward_add(&self, x: MatRef<'_>, out: MatMut<'_>, par: Par) -> Result<(), TensorError> {
        unicorrn_tensor::linear_add(x, self.weight(), self.bias(), out, par)
    }

    /// `x Wᵀ + b` into a new matrix.
    ///
    /// # Errors
    /// As [`Linear::forward`].
    pub fn apply(&self, x: MatRef<'_>, par: Par) -> Result<Mat, TensorError> {
        let mut out = Mat::zeros(x.rows(), self.out_features());
        self.forward(x, out.as_mut(), par)?;
        Ok(out)
    }
}

/// LayerNorm over the last dimension with an explicit epsilon (`weight`, `bias`).
#[derive(Clone, Debug)]
pub struct LayerNorm {
    weight: Param,
    bias: Param,
    eps: f32,
}

impl LayerNorm {
    /// Loads `path.weight` and `path.bias`, both `(dim)`.
    pub fn load(path: &WeightPath<'_>, dim: usize, eps: f32) -> Self {
        Self {
            weight: path.param("weight", &[dim]),
            bias: path.param("bias", &[dim]),
            eps,
        }
    }

    /// Normalised width.
    pub fn dim(&self) -> usize {
        self.weight.data().len()
    }

    /// `out = LN(x)`.
    ///
    /// # Errors
    /// [`TensorError`] on a width or row mismatch.
    pub fn forward(&self, x: MatRef<'_>, out: MatMut<'_>) -> Result<(), TensorError> {
        layer_norm(x, self.weight.data(), self.bias.data(), self.eps, out)
    }

    /// `x = LN(x)` in place.
    ///
    /// # Errors
    /// [`TensorError`] on a width mismatch.
    pub fn forward_inplace(&self, x: MatMut<'_>) -> Result<(), TensorError> {
        layer_norm_inplace(x, self.weight.data(), self.bias.data(), self.eps)
    }

    /// `LN(x)` into a new matrix.
    ///
    /// # Errors
    /// As [`LayerNorm::forward`].
    pub fn apply(&self, x: MatRef<'_>) -> Result<Mat, TensorError> {
        let mut out = Mat::zeros(x.rows(), x.cols());
        self.forward(x, out.as_mut())?;
        Ok(out)
    }
}

/// `fc2(GELU(fc1(x)))` (exact GELU).
#[derive(Clone, Debug)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    /// Loads `path.fc1` `(hidden, in)` and `path.fc2` `(out, hidden)`, both with bias.
    pub fn load(
        path: &WeightPath<'_>,
        in_features: usize,
        hidden: usize,
        out_features: usize,
    ) -> Self {
        Self::from_layers(
            Linear::load(&path.at("fc1"), in_features, hidden, true),
            Linear::load(&path.at("fc2"), hidden, out_features, true),
        )
    }

    /// An Mlp from its two layers (PTv3 names them differently).
    pub fn from_layers(fc1: Linear, fc2: Linear) -> Self {
        Self { fc1, fc2 }
    }

    /// Hidden width.
    pub fn hidden(&self) -> usize {
        self.fc1.out_features()
    }

    /// `out += Mlp(x)` — the residual form every block uses. `hidden` is scratch, resized as
    /// needed and reusable across calls.
    ///
    /// # Errors
    /// [`TensorError`] on a width or row mismatch.
    pub fn forward_add(
        &self,
        x: MatRef<'_>,
        out: MatMut<'_>,
        hidden: &mut Vec<f32>,
        par: Par,
    ) -> Result<(), TensorError> {
        let mut h = scratch_mat(hidden, x.rows(), self.hidden())?;
        self.fc1.forward(x, h.reborrow(), par)?;
        // GELU is a tenth of a block's time on one thread: spread its rows over `par`.
        unicorrn_tensor::par_rows(par, h.reborrow(), |mut rows| {
            for i in 0..rows.rows() {
                gelu_inplace(rows.row_mut(i));
            }
        });
        self.fc2.forward_add(h.as_ref(), out, par)
    }

    /// `out = Mlp(x)`.
    ///
    /// # Errors
    /// As [`Mlp::forward_add`].
    pub fn forward(
        &self,
        x: MatRef<'_>,
        mut out: MatMut<'_>,
        hidden: &mut Vec<f32>,
        par: Par,
    ) -> Result<(), TensorError> {
        out.fill(0.0);
        self.forward_add(x, out, hidden, par)
    }
}

/// A `rows × cols` matrix view over a reusable scratch buffer (grown, never shrunk).
///
/// # Errors
/// [`TensorError::Overflow`] when `rows × cols` overflows.
pub fn scratch_mat(
    buf: &mut Vec<f32>,
    rows: usize,
    cols: usize,
) -> Result<MatMut<'_>, TensorError> {
    let n = rows
        .checked_mul(cols)
        .ok_or(TensorError::Overflow { tensor: "scratch" })?;
    if buf.len() < n {
        buf.resize(n, 0.0);
    }
    MatMut::new(&mut buf[..n], rows, cols)
}
