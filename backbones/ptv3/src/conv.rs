//! Submanifold sparse 3D convolution as spconv 2.x `SubMConv3d` computes it.

use alloc::vec::Vec;

use unicorrn_nn::{ForwardError, Param, WeightPath, scratch_mat};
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
/// `(out, in)` weight slice, scatter-add into the outputs.
#[derive(Clone, Debug)]
pub struct SparseConv3d {
    weight: Param,
    bias: Option<Param>,
    kernel: usize,
    in_channels: usize,
    out_channels: usize,
}

/// Working memory of [`SparseConv3d::forward`] (grows, reused across calls).
#[derive(Clone, Debug, Default)]
pub struct ConvScratch {
    gathered: Vec<f32>,
    product: Vec<f32>,
}

impl SparseConv3d {
    /// Loads `path.weight (out, K, K, K, in)` and, if `bias`, `path.bias (out)`.
    pub fn load(
        path: &WeightPath<'_>,
        in_channels: usize,
        out_channels: usize,
        kernel: usize,
        bias: bool,
    ) -> Self {
        let weight = path.param(
            "weight",
            &[out_channels, kernel, kernel, kernel, in_channels],
        );
        let bias = bias.then(|| path.param("bias", &[out_channels]));
        Self {
            weight,
            bias,
            kernel,
            in_channels,
            out_channels,
        }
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
            weight,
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

    /// The `(out, in)` weight of flat tap `t`, a strided view into the KRSC tensor.
    fn tap_weight(&self, t: usize) -> Result<MatRef<'_>, TensorError> {
        let volume = self.kernel * self.kernel * self.kernel;
        let data = self.weight.data();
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
        mut out: MatMut<'_>,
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
        // Centre tap: every point reads itself; this also initialises `out` with the bias.
        let bias = self.bias.as_ref().map(Param::data);
        unicorrn_tensor::linear(x, self.tap_weight(map.centre())?, bias, out.reborrow(), par)?;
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
            unicorrn_tensor::linear(g.as_ref(), self.tap_weight(t)?, None, y.reborrow(), par)?;
            for (r, &i) in tap.output.iter().enumerate() {
                for (o, v) in out.row_mut(i).iter_mut().zip(y.row(r)) {
                    *o += v;
                }
            }
        }
        Ok(())
    }
}
