//! Multi-head self- and cross-attention blocks on the kernels' streaming SDPA, with optional
//! rotary position tables on the queries and keys.

use alloc::vec::Vec;

use unicorrn_attention::{AttentionScratch, SdpaParams, sdpa};
use unicorrn_rope::RopeTable;
use unicorrn_tensor::{MatMut, MatRef, Par, TensorError};

use crate::{ForwardError, Linear, WeightPath, scratch_mat};

/// Working memory of the attention blocks, owned by the caller and reused across calls
/// (it only grows).
#[derive(Debug, Default)]
pub struct AttentionBuffers {
    projected: Vec<f32>,
    keys: Vec<f32>,
    values: Vec<f32>,
    attended: Vec<f32>,
    kernel: AttentionScratch,
}

impl AttentionBuffers {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }
}

/// Self-attention with a fused projection: `qkv (3·dim, dim)` — q, k and v are its column
/// thirds, each head-major — then SDPA with scale `head_dim^-½`, then `proj (dim, dim)`.
#[derive(Clone, Debug)]
pub struct SelfAttention {
    qkv: Linear,
    proj: Linear,
    heads: usize,
}

impl SelfAttention {
    /// Loads `path.qkv` and `path.proj` (both with bias unless `qkv_bias` is false for qkv).
    pub fn load(path: &WeightPath<'_>, dim: usize, heads: usize, qkv_bias: bool) -> Self {
        Self {
            qkv: Linear::load(&path.at("qkv"), dim, 3 * dim, qkv_bias),
            proj: Linear::load(&path.at("proj"), dim, dim, true),
            heads,
        }
    }

    /// Model width.
    pub fn dim(&self) -> usize {
        self.proj.out_features()
    }

    /// Number of heads.
    pub fn heads(&self) -> usize {
        self.heads
    }

    /// The fused q/k/v projection (PTv3's patch attention gathers its rows itself).
    pub fn qkv(&self) -> &Linear {
        &self.qkv
    }

    /// The output projection.
    pub fn proj(&self) -> &Linear {
        &self.proj
    }

    /// `out += proj(SDPA(R q, R k, v))` for the (already normalised) tokens `x`, where `R` is
    /// the rotary table `rope` (one row per token) when given.
    ///
    /// # Errors
    /// [`ForwardError`] naming the tensor whose shape disagrees.
    pub fn forward_add(
        &self,
        x: MatRef<'_>,
        rope: Option<&RopeTable>,
        out: MatMut<'_>,
        buffers: &mut AttentionBuffers,
        par: Par,
    ) -> Result<(), ForwardError> {
        // One sequence of all the rows (at least 1 long, so that no rows is no work).
        self.forward_add_batched(x, x.rows().max(1), rope, out, buffers, par)
    }
}

impl SelfAttention {
    /// [`forward_add`](Self::forward_add) for a batch of sequences of `seq_len` tokens each,
    /// stacked in `x` (and `out`): the projections run once over all rows (one GEMM per
    /// weight), the attention within each sequence. `rope` has one row per token of one
    /// sequence and serves them all (equal positions).
    ///
    /// # Errors
    /// [`ForwardError`] naming the tensor whose shape disagrees, or `x` when its rows are not
    /// a multiple of `seq_len`.
    pub fn forward_add_batched(
        &self,
        x: MatRef<'_>,
        seq_len: usize,
        rope: Option<&RopeTable>,
        mut out: MatMut<'_>,
        buffers: &mut AttentionBuffers,
        par: Par,
    ) -> Result<(), ForwardError> {
        let dim = self.dim();
        let n = x.rows();
        if seq_len == 0 || !n.is_multiple_of(seq_len) {
            return Err(ForwardError::Input {
                input: "x",
                problem: alloc::format!("{n} rows are not whole sequences of {seq_len}"),
            });
        }
        let AttentionBuffers {
            projected,
            attended,
            kernel,
            ..
        } = buffers;
        let mut qkv = scratch_mat(projected, n, 3 * dim)?;
        self.qkv.forward(x, qkv.reborrow(), par)?;
        let params = SdpaParams::for_head_dim(self.heads, head_dim(dim, self.heads)?)
            .with_bf16(self.qkv.bf16_backend());
        let mut o = scratch_mat(attended, n, dim)?;
        for start in (0..n).step_by(seq_len) {
            let mut seq = qkv.row_block_mut(start, seq_len)?;
            if let Some(table) = rope {
                table.apply(seq.columns_mut(0, dim)?, self.heads, par)?;
                table.apply(seq.columns_mut(dim, dim)?, self.heads, par)?;
            }
            let seq = seq.as_ref();
            sdpa(
                seq.columns(0, dim)?,
                seq.columns(dim, dim)?,
                seq.columns(2 * dim, dim)?,
                o.row_block_mut(start, seq_len)?,
                params,
                kernel,
                par,
            )?;
        }
        self.proj.forward_add(o.as_ref(), out.reborrow(), par)?;
        Ok(())
    }
}

/// The rotary tables of a cross-attention: queries and keys live in different spaces (an
/// image query may meet point-cloud keys), so each side has its own table, or none.
#[derive(Clone, Copy, Debug, Default)]
pub struct CrossRope<'a> {
    /// One row per query token.
    pub query: Option<&'a RopeTable>,
    /// One row per memory token.
    pub key: Option<&'a RopeTable>,
}

/// Cross-attention with separate projections `projq`, `projk`, `projv` and `proj`, all
/// `(dim, dim)` with bias: queries from one token set, keys and values from another.
#[derive(Clone, Debug)]
pub struct CrossAttention {
    projq: Linear,
    projk: Linear,
    projv: Linear,
    proj: Linear,
    heads: usize,
}

impl CrossAttention {
    /// Loads `path.{projq, projk, projv, proj}`.
    pub fn load(path: &WeightPath<'_>, dim: usize, heads: usize) -> Self {
        let l = |name: &str| Linear::load(&path.at(name), dim, dim, true);
        Self {
            projq: l("projq"),
            projk: l("projk"),
            projv: l("projv"),
            proj: l("proj"),
            heads,
        }
    }

    /// Model width.
    pub fn dim(&self) -> usize {
        self.proj.out_features()
    }

    /// `out += proj(SDPA(Rq projq(x), Rk projk(memory), projv(memory)))`, with the rotary
    /// tables of `rope` (one row per query token, one per memory token).
    ///
    /// # Errors
    /// [`ForwardError`] naming the tensor whose shape disagrees.
    pub fn forward_add(
        &self,
        x: MatRef<'_>,
        memory: MatRef<'_>,
        rope: CrossRope<'_>,
        out: MatMut<'_>,
        buffers: &mut AttentionBuffers,
        par: Par,
    ) -> Result<(), ForwardError> {
        let dim = self.dim();
        let AttentionBuffers {
            projected,
            keys,
            values,
            attended,
            kernel,
        } = buffers;
        let mut q = scratch_mat(projected, x.rows(), dim)?;
        self.projq.forward(x, q.reborrow(), par)?;
        let mut k = scratch_mat(keys, memory.rows(), dim)?;
        self.projk.forward(memory, k.reborrow(), par)?;
        let mut v = scratch_mat(values, memory.rows(), dim)?;
        self.projv.forward(memory, v.reborrow(), par)?;
        if let Some(t) = rope.query {
            t.apply(q.reborrow(), self.heads, par)?;
        }
        if let Some(t) = rope.key {
            t.apply(k.reborrow(), self.heads, par)?;
        }
        let mut o = scratch_mat(attended, x.rows(), dim)?;
        let params = SdpaParams::for_head_dim(self.heads, head_dim(dim, self.heads)?)
            .with_bf16(self.projq.bf16_backend());
        sdpa(
            q.as_ref(),
            k.as_ref(),
            v.as_ref(),
            o.reborrow(),
            params,
            kernel,
            par,
        )?;
        self.proj.forward_add(o.as_ref(), out, par)?;
        Ok(())
    }
}

fn head_dim(dim: usize, heads: usize) -> Result<usize, TensorError> {
    if heads == 0 || !dim.is_multiple_of(heads) {
        return Err(TensorError::NotMultiple {
            tensor: "attention width",
            dim: "cols",
            of: heads.max(1),
            actual: dim,
        });
    }
    Ok(dim / heads)
}
