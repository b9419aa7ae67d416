//! Submanifold sparse 3D convolution as spconv 2.x `SubMConv3d` computes it.

use alloc::format;
use alloc::sync::Arc;
use alloc::vec::Vec;

use unicorrn_nn::{Bf16Backend, ForwardError, PackedBf16, Param, WeightPath, scratch_mat};
use unicorrn_tensor::{MatMut, MatRef, Par, TensorError};

use crate::NeighbourMap;

/// `SubMConv3d(in → out, kernel K)`: output sites = input sites,
/// `out_p = b + Σ_taps W[:, a, b, c, :] · f_q` with `q` the point at `g_p + (a, b, c) − K/2`
/// (duplicate voxels: see [`NeighbourMap`]).
///
/// * Weight **KRSC** `(out, kx, ky, kz, in)`, as spconv 2.x stores it; kernel axis 0 ↔ x.
/// * The kernel is always centred: spconv ignores the module's `padding` for SubM.
/// * The bias, when present, is added (the spconv CPU build refuses a bias in eval mode; the
///   trained CPE convs have one and the reference adds it).
///
/// Computed tap by tap: gather the input rows of the tap's pairs, one GEMM with that tap's
/// `(out, in)` weight slice, scatter-add into the outputs. A bf16 load packs each tap's
/// weight for the bf16 kernel (the gather and the scatter-add stay f32).
#[derive(Clone, Debug)]
pub struct SparseConv3d {
    weight: ConvWeight,
    bias: Option<Param>,
    kernel: usize,
    in_channels: usize,
    out_channels: usize,
}

/// What loading a [`SparseConv3d`] must know besides its path: the sizes of its tensors and
/// whether it has a bias.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Kernel side `K`.
    pub kernel: usize,
    /// Whether `bias (out)` is loaded.
    pub bias: bool,
}

impl ConvSpec {
    /// The KRSC weight's shape `(out, K, K, K, in)`.
    fn weight_shape(&self) -> [usize; 5] {
        let k = self.kernel;
        [self.out_channels, k, k, k, self.in_channels]
    }
}

/// The KRSC weight, or one packed bf16 `(out, in)` weight per flat tap (no f32 copy kept).
#[derive(Clone, Debug)]
enum ConvWeight {
    F32(Param),
    Bf16 {
        taps: Arc<[PackedBf16]>,
        backend: Bf16Backend,
    },
}

/// Working memory of [`SparseConv3d::forward`] (grows, reused across calls).
#[derive(Clone, Debug, Default)]
pub struct ConvScratch {
    gathered: Vec<f32>,
    product: Vec<f32>,
}

impl SparseConv3d {
    /// Loads `path.weight (out, K, K, K, in)` and, if `spec.bias`, `path.bias (out)`, in the
    /// load's precision: a bf16 load packs every tap and drops the f32 weight.
    pub fn load(path: &WeightPath<'_>, spec: ConvSpec) -> Self {
        let Some(backend) = path.bf16_backend() else {
            return Self::load_f32(path, spec);
        };
        let weight = path.param_to_pack("weight", &spec.weight_shape());
        let conv = Self::with_loaded_bias(path, spec, weight);
        match conv.pack_taps() {
            Ok(taps) => {
                let packed = Self {
                    weight: ConvWeight::Bf16 { taps, backend },
                    bias: conv.bias.clone(),
                    ..conv
                };
                // The checkpoint's pages of the f32 weight are not needed any more.
                if let ConvWeight::F32(w) = conv.weight {
                    w.release();
                }
                packed
            }
            Err(e) => {
                path.report_corrupt("weight", format!("cannot be packed to bf16: {e}"));
                conv
            }
        }
    }

    /// Loads the convolution in f32 whatever the load's precision: for the stem, whose input
    /// is the raw coordinate stream (3 channels, a negligible share of the work).
    pub fn load_f32(path: &WeightPath<'_>, spec: ConvSpec) -> Self {
        let weight = path.param("weight", &spec.weight_shape());
        Self::with_loaded_bias(path, spec, weight)
    }

    /// An f32 convolution over the loaded `weight`, with the bias (if `spec.bias`) read from
    /// `path`.
    fn with_loaded_bias(path: &WeightPath<'_>, spec: ConvSpec, weight: Param) -> Self {
        Self {
            weight: ConvWeight::F32(weight),
            bias: spec.bias.then(|| path.param("bias", &[spec.out_channels])),
            kernel: spec.kernel,
            in_channels: spec.in_channels,
            out_channels: spec.out_channels,
        }
    }

    /// This convolution with every tap's weight rounded to bf16 and packed, computing on
    /// `backend`; the f32 weight is dropped. A bf16 convolution is returned as it is.
    ///
    /// # Errors
    /// [`TensorError`] naming `"sparse conv weight"` if a tap cannot be packed.
    pub fn into_bf16(self, backend: Bf16Backend) -> Result<Self, TensorError> {
        let taps = match &self.weight {
            ConvWeight::Bf16 { taps, .. } => Arc::clone(taps),
            ConvWeight::F32(_) => self.pack_taps()?,
        };
        Ok(Self {
            weight: ConvWeight::Bf16 { taps, backend },
            bias: self.bias.map(Param::detached),
            ..self
        })
    }

    /// Each flat tap's `(out, in)` weight, packed for the bf16 kernel.
    fn pack_taps(&self) -> Result<Arc<[PackedBf16]>, TensorError> {
        let volume = self.kernel * self.kernel * self.kernel;
        let mut slice = Vec::with_capacity(self.out_channels * self.in_channels);
        (0..volume)
            .map(|t| {
                let w = self.tap_weight(t)?;
                slice.clear();
                for row in w.iter_rows() {
                    slice.extend_from_slice(row);
                }
                PackedBf16::from_f32(&slice, self.out_channels, self.in_channels).map_err(|_| {
                    TensorError::Overflow {
                        tensor: "sparse conv weight",
                    }
                })
            })
            .collect()
    }

    /// A convolution from parameters: `weight` of shape `(out, K, K, K, in)`, `bias (out)`.
    ///
    /// # Errors
    /// [`TensorError::Dim`] when the shapes are not of that form.
    pub fn from_params(weight: Param, bias: Option<Param>) -> Result<Self, TensorError> {
        let s = weight.shape();
        if s.len() != 5 || s[1] != s[2] || s[2] != s[3] {
            return Err(TensorError::Invalid {
                param: "weight",
                requirement: "of shape (out, K, K, K, in)",
            });
        }
        let (out_channels, kernel, in_channels) = (s[0], s[1], s[4]);
        if let Some(b) = &bias {
            TensorError::check_dim("bias", "len", out_channels, b.data().len())?;
        }
        Ok(Self {
            weight: ConvWeight::F32(weight),
            bias,
            kernel,
            in_channels,
            out_channels,
        })
    }

    /// Kernel side.
    pub fn kernel(&self) -> usize {
        self.kernel
    }

    /// Input channels.
    pub fn in_channels(&self) -> usize {
        self.in_channels
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.out_channels
    }

    /// Whether the taps are bf16 (a bf16 load) or f32.
    pub fn precision(&self) -> unicorrn_nn::Precision {
        match self.weight {
            ConvWeight::F32(_) => unicorrn_nn::Precision::F32,
            ConvWeight::Bf16 { .. } => unicorrn_nn::Precision::Bf16,
        }
    }

    /// `out = x W_tᵀ (+ b)` for flat tap `t`, in the convolution's precision.
    fn tap_product(
        &self,
        t: usize,
        x: MatRef<'_>,
        bias: Option<&[f32]>,
        out: MatMut<'_>,
        par: Par,
    ) -> Result<(), TensorError> {
        match &self.weight {
            ConvWeight::F32(_) => unicorrn_tensor::linear(x, self.tap_weight(t)?, bias, out, par),
            ConvWeight::Bf16 { taps, backend } => {
                let w = taps.get(t).ok_or(TensorError::Invalid {
                    param: "sparse conv tap",
                    requirement: "below the kernel volume",
                })?;
                unicorrn_nn::bf16_linear(x, w, bias, out, false, *backend, par)
            }
        }
    }

    /// The `(out, in)` weight of flat tap `t`, a strided view into the KRSC tensor (empty
    /// for a bf16 convolution, which keeps no f32 weight).
    fn tap_weight(&self, t: usize) -> Result<MatRef<'_>, TensorError> {
        let volume = self.kernel * self.kernel * self.kernel;
        let data = match &self.weight {
            ConvWeight::F32(w) => w.data(),
            ConvWeight::Bf16 { .. } => &[],
        };
        let start = t * self.in_channels;
        MatRef::with_row_stride(
            data.get(start..).unwrap_or(&[]),
            self.out_channels,
            self.in_channels,
            volume * self.in_channels,
        )
        .map_err(|e| e.named("sparse conv weight"))
    }

    /// `out = SubMConv3d(x)` over the sites of `map`.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"neighbour map"`) when the map has another kernel size or
    /// point count; [`TensorError`] when `x` or `out` have the wrong shape.
    pub fn forward(
        &self,
        x: MatRef<'_>,
        map: &NeighbourMap,
        out: MatMut<'_>,
        scratch: &mut ConvScratch,
        par: Par,
    ) -> Result<(), ForwardError> {
        if map.kernel() != self.kernel || map.points() != x.rows() {
            return Err(ForwardError::Input {
                input: "neighbour map",
                problem: alloc::format!(
                    "map for kernel {} over {} points, convolution has kernel {} and {} points",
                    map.kernel(),
                    map.points(),
                    self.kernel,
                    x.rows()
                ),
            });
        }
        TensorError::check_dim("sparse conv input", "cols", self.in_channels, x.cols())?;
        TensorError::check_dim("sparse conv output", "rows", x.rows(), out.rows())?;
        TensorError::check_dim("sparse conv output", "cols", self.out_channels, out.cols())?;
        let pairs = x.rows() + map.taps().iter().map(|t| t.input.len()).sum::<usize>();
        let multiply_adds = pairs
            .saturating_mul(self.in_channels)
            .saturating_mul(self.out_channels);
        unicorrn_tensor::counters::count_sparse_conv(multiply_adds, || {
            self.gather_multiply_scatter(x, map, out, scratch, par)
        })
    }

    /// The body of [`forward`](Self::forward), shapes checked.
    fn gather_multiply_scatter(
        &self,
        x: MatRef<'_>,
        map: &NeighbourMap,
        mut out: MatMut<'_>,
        scratch: &mut ConvScratch,
        par: Par,
    ) -> Result<(), ForwardError> {
        // Centre tap: every point reads itself; this also initialises `out` with the bias.
        let bias = self.bias.as_ref().map(Param::data);
        self.tap_product(map.centre(), x, bias, out.reborrow(), par)?;
        for (t, tap) in map.taps().iter().enumerate() {
            let m = tap.input.len();
            if m == 0 {
                continue;
            }
            let mut g = scratch_mat(&mut scratch.gathered, m, self.in_channels)?;
            for (r, &j) in tap.input.iter().enumerate() {
                g.row_mut(r).copy_from_slice(x.row(j));
            }
            let mut y = scratch_mat(&mut scratch.product, m, self.out_channels)?;
            self.tap_product(t, g.as_ref(), None, y.reborrow(), par)?;
            for (r, &i) in tap.output.iter().enumerate() {
                for (o, v) in out.row_mut(i).iter_mut().zip(y.row(r)) {
                    *o += v;
                }
            }
        }
        Ok(())
    }
}
