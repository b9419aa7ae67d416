//! `SerializedPooling` with stride 2 (spec §3.6).

use alloc::vec::Vec;

use unicorrn_nn::{BatchNorm, ForwardError, LayerNorm, Linear, WeightPath};
use unicorrn_serialize::Serialization;
use unicorrn_tensor::{Mat, MatMut, MatRef, Par, TensorError, gelu_inplace};

use crate::schedule::RowPermutation;
use crate::{BATCH_NORM_EPS, DownNorm};

/// One level down: clusters of points sharing `(cloud, grid >> 1)` become one point.
///
/// * Clusters = unique values of `code[0] >> 3` (row 0 *after* the level's shuffle), ranked
///   ascending: the new point index is the cluster rank.
/// * `feat = GELU(norm(segment_max(Linear(feat))))` — projection before the max; the norm
///   is LayerNorm or BatchNorm ([`DownNorm`]).
/// * `coord` = mean of the members' coordinates (summed in ascending point order; the
///   reference sums in a non-stable sort's order, ≤ 1 ulp apart); `grid = grid(head) >> 1`.
/// * The coarse serialization keeps the parent's (shuffled) row order and is then shuffled
///   again by this level's permutation.
#[derive(Clone, Debug)]
pub struct SerializedPooling {
    proj: Linear,
    norm: Norm,
}

/// A loaded [`DownNorm`]: the stem's and every pooling's norm.
#[derive(Clone, Debug)]
pub(crate) enum Norm {
    Layer(LayerNorm),
    Batch(BatchNorm),
}

impl Norm {
    /// Loads the norm of kind `kind` at `path`, `dim` wide (LayerNorm with `eps`, BatchNorm
    /// with [`BATCH_NORM_EPS`]).
    pub(crate) fn load(path: &WeightPath<'_>, kind: DownNorm, dim: usize, eps: f32) -> Self {
        match kind {
            DownNorm::Layer => Self::Layer(LayerNorm::load(path, dim, eps)),
            DownNorm::Batch => Self::Batch(BatchNorm::load(path, dim, BATCH_NORM_EPS)),
        }
    }

    pub(crate) fn forward_inplace(&self, x: MatMut<'_>) -> Result<(), TensorError> {
        match self {
            Self::Layer(n) => n.forward_inplace(x),
            Self::Batch(n) => n.forward_inplace(x),
        }
    }
}

/// A level made by pooling.
#[derive(Clone, Debug)]
pub struct Pooled {
    /// `(N', C_out)` features.
    pub feat: Mat,
    /// Mean coordinates.
    pub coord: Vec<[f32; 3]>,
    /// `grid(head) >> 1`.
    pub grid: Vec<[i32; 3]>,
    /// Cumulative cloud ends.
    pub offsets: Vec<usize>,
    /// The coarse serialization, rows shuffled by the level's permutation.
    pub serialization: Serialization,
    /// `pooling_inverse`: the coarse point of every parent point.
    pub pooling_inverse: Vec<usize>,
}

impl SerializedPooling {
    /// Loads `path.proj (C_out, C_in)` and the `norm` kind at `path.norm.0 (C_out)`
    /// (LayerNorm with `eps`).
    pub fn load(
        path: &WeightPath<'_>,
        in_channels: usize,
        out_channels: usize,
        norm: DownNorm,
        eps: f32,
    ) -> Self {
        Self {
            proj: Linear::load(&path.at("proj"), in_channels, out_channels, true),
            norm: Norm::load(&path.at("norm").at(0), norm, out_channels, eps),
        }
    }

    /// Output width.
    pub fn out_channels(&self) -> usize {
        self.proj.out_features()
    }

    /// Pools a level (`feat`, `coord`, `grid` with one row per point of `serialization`).
    ///
    /// # Errors
    /// [`ForwardError`] when the lengths disagree or `perm` is not a permutation.
    pub fn forward(
        &self,
        feat: MatRef<'_>,
        coord: &[[f32; 3]],
        grid: &[[i32; 3]],
        serialization: &Serialization,
        perm: RowPermutation,
        par: Par,
    ) -> Result<Pooled, ForwardError> {
        let n = serialization.len();
        for (what, len) in [("feat", feat.rows()), ("coord", coord.len())] {
            unicorrn_tensor::TensorError::check_dim(what, "rows", n, len)?;
        }
        let serialize_err = |e: unicorrn_serialize::SerializeError| ForwardError::Input {
            input: "pooling",
            problem: alloc::format!("{e}"),
        };
        let pooling = serialization.pool();
        let grid = pooling.coarse_grid(grid).map_err(serialize_err)?;
        let projected = self.proj.apply(feat, par)?;
        let clusters = pooling.clusters();
        let mut feat = Mat::zeros(clusters, self.out_channels());
        let mut coord_new = Vec::with_capacity(clusters);
        for c in 0..clusters {
            let members = pooling.members(c).unwrap_or(&[]);
            let out = feat.row_mut(c);
            out.fill(f32::NEG_INFINITY);
            let mut sum = [0.0f32; 3];
            for &m in members {
                for (o, &v) in out.iter_mut().zip(projected.row(m)) {
                    *o = o.max(v);
                }
                for (s, v) in sum.iter_mut().zip(coord[m]) {
                    *s += v;
                }
            }
            let count = members.len() as f32;
            coord_new.push(sum.map(|s| s / count));
        }
        self.norm.forward_inplace(feat.as_mut())?;
        gelu_inplace(feat.data_mut());
        let pooling_inverse = pooling.cluster().to_vec();
        let mut coarse = pooling.into_coarse();
        coarse.permute_rows(&perm).map_err(serialize_err)?;
        Ok(Pooled {
            feat,
            coord: coord_new,
            grid,
            offsets: coarse.offsets().to_vec(),
            serialization: coarse,
            pooling_inverse,
        })
    }
}
