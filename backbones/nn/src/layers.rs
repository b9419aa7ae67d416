//! Linear, LayerNorm and Mlp, loaded by their official names.

use alloc::format;
use alloc::sync::Arc;
use alloc::vec::Vec;

use unicorrn_bf16_gemm::{Backend, Bf16Error, F32View, F32ViewMut, PackedBf16};
use unicorrn_tensor::{
    Mat, MatMut, MatRef, Par, Store, TensorError, gelu_inplace, layer_norm, layer_norm_inplace,
};

use crate::{Param, Precision, WeightPath};

/// `y = x Wᵀ + b`, weight stored `(out, in)` (`weight`, `bias`).
///
/// The weight is f32, or bf16 packed once at load ([`Precision::Bf16`]: the input is
/// rounded to bf16 as the kernel packs it, the products are summed in f32, the bias and
/// the output are f32). A bf16 layer keeps no f32 copy of its weight.
#[derive(Clone, Debug)]
pub struct Linear {
    weight: Weight,
    bias: Option<Param>,
}

/// The weight of a [`Linear`] in the precision it computes in.
#[derive(Clone, Debug)]
enum Weight {
    F32(Param),
    Bf16 {
        /// Shared between clones of the model, as a [`Param`] is.
        packed: Arc<PackedBf16>,
        backend: Backend,
    },
}

impl Linear {
    /// Loads `path.weight` `(out, in)` and, if `bias`, `path.bias` `(out)`, in the load's
    /// precision ([`WeightPath::precision`]): a bf16 load packs the weight and drops the
    /// f32 tensor.
    pub fn load(
        path: &WeightPath<'_>,
        in_features: usize,
        out_features: usize,
        bias: bool,
    ) -> Self {
        let Some(backend) = path.bf16_backend() else {
            return Self::load_f32(path, in_features, out_features, bias);
        };
        let weight = path.param_to_pack("weight", &[out_features, in_features]);
        let bias = bias.then(|| path.param("bias", &[out_features]));
        Self::from_params(weight, bias).packed_or_reported(path, backend)
    }

    /// Loads the layer in f32 whatever the load's precision: for weights that must stay
    /// exact (the invertible position encodings, whose pseudo-inverse decodes positions).
    pub fn load_f32(
        path: &WeightPath<'_>,
        in_features: usize,
        out_features: usize,
        bias: bool,
    ) -> Self {
        Self {
            weight: Weight::F32(path.param("weight", &[out_features, in_features])),
            bias: bias.then(|| path.param("bias", &[out_features])),
        }
    }

    /// An f32 layer from already-loaded parameters; a weight of more than two dimensions (a
    /// convolution's `(out, in, kh, kw)`) acts on its flattened trailing dimensions.
    pub fn from_params(weight: Param, bias: Option<Param>) -> Self {
        Self {
            weight: Weight::F32(weight),
            bias,
        }
    }

    /// [`from_params`](Self::from_params) for parameters loaded below `path`, in the load's
    /// precision (a bf16 load packs the weight).
    pub fn from_params_at(path: &WeightPath<'_>, weight: Param, bias: Option<Param>) -> Self {
        let layer = Self::from_params(weight, bias);
        match path.bf16_backend() {
            Some(backend) => layer.packed_or_reported(path, backend),
            None => layer,
        }
    }

    /// A bf16 layer over an already packed weight.
    ///
    /// # Errors
    /// [`TensorError::Dim`] (`"bias"`) when the bias length is not `out_features`.
    pub fn from_bf16(
        packed: PackedBf16,
        bias: Option<Param>,
        backend: Backend,
    ) -> Result<Self, TensorError> {
        if let Some(b) = &bias {
            TensorError::check_dim("bias", "len", packed.out_features(), b.data().len())?;
        }
        Ok(Self {
            weight: Weight::Bf16 {
                packed: Arc::new(packed),
                backend,
            },
            bias,
        })
    }

    /// This layer with its weight rounded to bf16 and packed, computing on `backend`; the f32
    /// weight is dropped (its memory is freed when nothing else holds it). A bf16 layer is
    /// returned as it is, with `backend`.
    ///
    /// # Errors
    /// [`TensorError::Overflow`] (`"weight"`) if the packed size overflows.
    pub fn into_bf16(self, backend: Backend) -> Result<Self, TensorError> {
        let packed = match self.weight {
            Weight::Bf16 { packed, .. } => packed,
            Weight::F32(w) => {
                let m = w.mat();
                Arc::new(
                    PackedBf16::from_f32(w.data(), m.rows(), m.cols())
                        .map_err(|e| tensor_error(e.named("weight")))?,
                )
            }
        };
        Ok(Self {
            weight: Weight::Bf16 { packed, backend },
            bias: self.bias,
        })
    }

    /// [`into_bf16`](Self::into_bf16) for a load: the bias is detached from the checkpoint;
    /// a weight that cannot be packed is reported for [`Loader::finish`](crate::Loader::finish)
    /// (which then refuses the model) and kept in f32.
    fn packed_or_reported(self, path: &WeightPath<'_>, backend: Backend) -> Self {
        let f32_weight = match &self.weight {
            Weight::F32(w) => w.clone(),
            Weight::Bf16 { .. } => return self,
        };
        match self.clone().into_bf16(backend) {
            Ok(layer) => {
                // The checkpoint's pages of this weight are not needed any more.
                f32_weight.release();
                Self {
                    bias: layer.bias.map(Param::detached),
                    ..layer
                }
            }
            Err(e) => {
                path.report_corrupt("weight", format!("cannot be packed to bf16: {e}"));
                self
            }
        }
    }

    /// The precision this layer computes in.
    pub fn precision(&self) -> Precision {
        match self.weight {
            Weight::F32(_) => Precision::F32,
            Weight::Bf16 { .. } => Precision::Bf16,
        }
    }

    /// Input width.
    pub fn in_features(&self) -> usize {
        match &self.weight {
            Weight::F32(w) => w.mat().cols(),
            Weight::Bf16 { packed, .. } => packed.in_features(),
        }
    }

    /// Output width.
    pub fn out_features(&self) -> usize {
        match &self.weight {
            Weight::F32(w) => w.mat().rows(),
            Weight::Bf16 { packed, .. } => packed.out_features(),
        }
    }

    /// The f32 weight as an `(out, in)` matrix; `None` for a bf16 layer (which keeps only
    /// its packed weight: [`bf16_weight`](Self::bf16_weight)).
    pub fn weight(&self) -> Option<MatRef<'_>> {
        match &self.weight {
            Weight::F32(w) => Some(w.mat()),
            Weight::Bf16 { .. } => None,
        }
    }

    /// The packed bf16 weight and its backend; `None` for an f32 layer.
    pub fn bf16_weight(&self) -> Option<(&PackedBf16, Backend)> {
        match &self.weight {
            Weight::F32(_) => None,
            Weight::Bf16 { packed, backend } => Some((packed, *backend)),
        }
    }

    /// The bf16 backend of a bf16 layer (`None` for f32): the attention around a bf16
    /// projection runs its products on the same backend.
    pub fn bf16_backend(&self) -> Option<Backend> {
        self.bf16_weight().map(|(_, backend)| backend)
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
        match &self.weight {
            Weight::F32(w) => unicorrn_tensor::linear(x, w.mat(), self.bias(), out, par),
            Weight::Bf16 { packed, backend } => {
                bf16_linear(x, packed, self.bias(), out, false, *backend, par)
            }
        }
    }

    /// `out += x Wᵀ + b` (a residual connection without a temporary).
    ///
    /// # Errors
    /// As [`Linear::forward`].
    pub fn forward_add(&self, x: MatRef<'_>, out: MatMut<'_>, par: Par) -> Result<(), TensorError> {
        match &self.weight {
            Weight::F32(w) => {
                unicorrn_tensor::linear_store(x, w.mat(), self.bias(), out, Store::Add, par)
            }
            Weight::Bf16 { packed, backend } => {
                bf16_linear(x, packed, self.bias(), out, true, *backend, par)
            }
        }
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

/// `out (+)= x Wᵀ + b` with a packed bf16 weight, on up to `par.degree()` threads (one
/// without `std`).
///
/// # Errors
/// [`TensorError`] naming `x` (`"input"`), `output` or `bias` when the shapes disagree.
pub fn bf16_linear(
    x: MatRef<'_>,
    weight: &PackedBf16,
    bias: Option<&[f32]>,
    mut out: MatMut<'_>,
    accumulate: bool,
    backend: Backend,
    par: Par,
) -> Result<(), TensorError> {
    let (xs, x_stride) = x.raw_parts();
    let x = F32View::with_row_stride(xs, x.rows(), x.cols(), x_stride)
        .map_err(|e| tensor_error(e.named("input")))?;
    let (rows, cols) = (out.rows(), out.cols());
    let (os, o_stride) = out.raw_parts_mut();
    let out = F32ViewMut::with_row_stride(os, rows, cols, o_stride)
        .map_err(|e| tensor_error(e.named("output")))?;
    let multiply_adds = rows * cols * weight.in_features();
    unicorrn_tensor::counters::count_bf16(multiply_adds, || {
        #[cfg(feature = "std")]
        let done = unicorrn_bf16_gemm::linear_bf16_par(
            x,
            weight,
            bias,
            out,
            accumulate,
            backend,
            par.degree(),
        );
        #[cfg(not(feature = "std"))]
        let done = {
            let _ = par;
            unicorrn_bf16_gemm::linear_bf16(x, weight, bias, out, accumulate, backend)
        };
        done.map_err(tensor_error)
    })
}

/// The kernel's error as the tensor error every layer returns (same names, same fields).
fn tensor_error(e: Bf16Error) -> TensorError {
    match e {
        Bf16Error::Length {
            tensor,
            expected,
            actual,
        } => TensorError::Length {
            tensor,
            expected,
            actual,
        },
        Bf16Error::Dim {
            tensor,
            dim,
            expected,
            actual,
        } => TensorError::Dim {
            tensor,
            dim,
            expected,
            actual,
        },
        Bf16Error::Stride { tensor, .. } => TensorError::Invalid {
            param: tensor,
            requirement: "a view whose row stride is at least its column count",
        },
        Bf16Error::Overflow { tensor } => TensorError::Overflow { tensor },
        Bf16Error::Invalid { param, requirement } => TensorError::Invalid { param, requirement },
        // The load checked the backend: only a layer built by hand gets here.
        Bf16Error::Unsupported { .. } => TensorError::Invalid {
            param: "bf16 backend",
            requirement: "one this CPU supports (`Backend::check`)",
        },
        _ => TensorError::Invalid {
            param: "bf16 backend",
            requirement: "one of amx, avx512bf16, avx2, portable",
        },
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

/// `BatchNorm1d` in eval mode over the columns of `(N, C)` rows: per channel,
/// `x · α + β` with `α = weight / sqrt(running_var + eps)` and `β = bias − running_mean · α`,
/// in f32 as torch's CPU inference kernel folds them.
#[derive(Clone, Debug)]
pub struct BatchNorm {
    alpha: Vec<f32>,
    beta: Vec<f32>,
}

impl BatchNorm {
    /// Loads `path.weight`, `path.bias`, `path.running_mean` and `path.running_var`, all
    /// `(dim)`. The int64 `path.num_batches_tracked` is a training counter the eval forward
    /// does not read: taken as seen, present or not.
    pub fn load(path: &WeightPath<'_>, dim: usize, eps: f32) -> Self {
        let weight = path.param("weight", &[dim]);
        let bias = path.param("bias", &[dim]);
        let mean = path.param("running_mean", &[dim]);
        let var = path.param("running_var", &[dim]);
        path.skip("num_batches_tracked");
        Self::from_stats(weight.data(), bias.data(), mean.data(), var.data(), eps)
    }

    /// From the four per-channel vectors (of one length; the shortest sets it).
    pub fn from_stats(weight: &[f32], bias: &[f32], mean: &[f32], var: &[f32], eps: f32) -> Self {
        let (alpha, beta) = weight
            .iter()
            .zip(bias)
            .zip(mean.iter().zip(var))
            .map(|((&w, &b), (&m, &v))| {
                let alpha = w * (1.0 / unicorrn_tensor::math::sqrt(v + eps));
                (alpha, b - m * alpha)
            })
            .unzip();
        Self { alpha, beta }
    }

    /// Normalised width.
    pub fn dim(&self) -> usize {
        self.alpha.len()
    }

    /// `x = BN(x)` in place.
    ///
    /// # Errors
    /// [`TensorError::Dim`] when `x` is not `dim` wide.
    pub fn forward_inplace(&self, mut x: MatMut<'_>) -> Result<(), TensorError> {
        TensorError::check_dim("x", "cols", self.dim(), x.cols())?;
        for r in 0..x.rows() {
            for ((v, a), b) in x.row_mut(r).iter_mut().zip(&self.alpha).zip(&self.beta) {
                *v = *v * a + b;
            }
        }
        Ok(())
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
