//! One dual-stream block (spec §6.5): a single Gaussian attention whose weights pool the
//! memory's appearance, position embedding (or the coordinates it is computed from) and raw
//! coordinates, then the two stream updates.

use alloc::vec::Vec;

use unicorrn_abspe::BijectivePosEncoding;
use unicorrn_attention::{AttentionScratch, GaussianMemory, GaussianParams};
use unicorrn_nn::{LayerNorm, Linear, Mlp, WeightPath, scratch_mat};
use unicorrn_rope::RopeTable;
use unicorrn_tensor::{MatMut, MatRef, Par, TensorError, linear};

use crate::matching::{MatchingConfig, MatchingError};

/// Decoder LayerNorm epsilon (`UQD:28`).
pub(crate) const LN_EPS: f32 = 1e-6;

/// The weights of one `DualStreamQueryDecoderBlock`.
#[derive(Clone, Debug)]
pub(crate) struct DecoderBlock {
    norm_tgt: LayerNorm,
    norm_mem: LayerNorm,
    projq: Linear,
    projk: Linear,
    projv: Linear,
    proj: Linear,
    proj_res: Linear,
    norm_hidden_ca: LayerNorm,
    norm_hidden_mlp: LayerNorm,
    mlp_hidden: Mlp,
    norm_tgt_ca: LayerNorm,
    mlp_tgt: Mlp,
}

/// The query-independent half of a layer: rotated keys and values of the memory.
#[derive(Default)]
pub(crate) struct MemorySide {
    normed: Vec<f32>,
    keys: Vec<f32>,
    values: Vec<f32>,
    rows: usize,
    dim: usize,
    heads: usize,
    /// The backend of the bf16 products, in a bf16 model (that of the key projection).
    bf16: Option<unicorrn_nn::Bf16Backend>,
}

impl MemorySide {
    /// The layer's attention memory for every chunk of queries: keys, and the value streams
    /// `positions` asks for (appearance, then the position codes, raw coordinates, or
    /// per-head coordinates), validated and packed once into `scratch`.
    pub(crate) fn prepare<'a>(
        &'a self,
        positions: &PositionValues<'a>,
        gm_values: MatRef<'a>,
        scratch: &mut AttentionScratch,
        par: Par,
    ) -> Result<GaussianMemory<'a>, MatchingError> {
        let values = self.values()?;
        let streams = match positions {
            PositionValues::Codes(res) => alloc::vec![values, *res, gm_values],
            PositionValues::Pooled(_) => alloc::vec![values, gm_values],
            PositionValues::PooledPerHead { coords, .. } => alloc::vec![values, gm_values, *coords],
        };
        let params =
            GaussianParams::for_head_dim(self.heads, self.dim / self.heads).with_bf16(self.bf16);
        Ok(GaussianMemory::prepare(
            self.keys()?,
            &streams,
            params,
            scratch,
            par,
        )?)
    }

    fn keys(&self) -> Result<MatRef<'_>, MatchingError> {
        Ok(MatRef::new(
            &self.keys[..self.rows * self.dim],
            self.rows,
            self.dim,
        )?)
    }

    fn values(&self) -> Result<MatRef<'_>, MatchingError> {
        Ok(MatRef::new(
            &self.values[..self.rows * self.dim],
            self.rows,
            self.dim,
        )?)
    }
}

/// Per-chunk buffers, reused across chunks and layers.
#[derive(Default)]
pub(crate) struct ChunkScratch {
    t: Vec<f32>,
    q_proj: Vec<f32>,
    x_acc: Vec<f32>,
    r_acc: Vec<f32>,
    coord_acc: Vec<f32>,
    h_copy: Vec<f32>,
    mlp: Vec<f32>,
    pub(crate) attention: AttentionScratch,
}

/// What the position stream is made from.
pub(crate) enum PositionValues<'a> {
    /// `res = E(memory positions)`, pooled as a value stream.
    Codes(MatRef<'a>),
    /// One head: encode the pooled raw coordinates `gm` instead
    /// (`A·(x Wᵀ + b) = (A·x) Wᵀ + b`).
    Pooled(&'a BijectivePosEncoding),
    /// `H > 1` heads: every value stream is split across the heads, so the 4-wide `gm` gives
    /// head `h` only its columns `h·4/H ..`. `coords (N, H·c)` repeats the coordinates once
    /// per head instead; head `h`'s pooled block is encoded with its rows `h·R/H ..` of `W`
    /// and `b`, which is exactly the block of `A_h·res` the reference pools.
    PooledPerHead {
        encoding: &'a BijectivePosEncoding,
        coords: MatRef<'a>,
    },
}

/// One chunk of the query state and where the layer's other outputs go.
pub(crate) struct ChunkState<'a> {
    /// `(c, D)` query stream, updated in place.
    pub(crate) q: MatMut<'a>,
    /// `(c, R)` hidden (position) stream, updated in place (overwritten in layer 0).
    pub(crate) h: MatMut<'a>,
    /// `(c, 4)` pooled raw coordinates.
    pub(crate) gm: MatMut<'a>,
    /// The query RoPE of this chunk; `None` in the appearance-only layer 0.
    pub(crate) rope: Option<&'a RopeTable>,
}

impl DecoderBlock {
    pub(crate) fn load(path: &WeightPath<'_>, c: &MatchingConfig) -> Self {
        let (d, r) = (c.query_dim, c.pos_dim);
        let ca = path.at("cross_attn");
        Self {
            norm_tgt: LayerNorm::load(&path.at("norm_tgt"), d, LN_EPS),
            norm_mem: LayerNorm::load(&path.at("norm_mem"), d, LN_EPS),
            projq: Linear::load(&ca.at("projq"), d, d, true),
            projk: Linear::load(&ca.at("projk"), d, d, true),
            projv: Linear::load(&ca.at("projv"), d, d, true),
            proj: Linear::load(&ca.at("proj"), d, d, true),
            proj_res: Linear::load(&ca.at("proj_res"), r, r, true),
            norm_hidden_ca: LayerNorm::load(&path.at("norm_hidden_ca"), r, LN_EPS),
            norm_hidden_mlp: LayerNorm::load(&path.at("norm_hidden_mlp"), r, LN_EPS),
            mlp_hidden: Mlp::load(&path.at("mlp_hidden"), r, c.mlp_hidden_hidden(), r),
            norm_tgt_ca: LayerNorm::load(&path.at("norm_tgt_ca"), d, LN_EPS),
            mlp_tgt: Mlp::load(&path.at("mlp_tgt"), d, c.mlp_tgt_hidden(), d),
        }
    }

    /// `K_ = projk(LN_mem(m))` (rotated by `key_rope` from layer 1 on) and
    /// `V_ = projv(LN_mem(m))`: once per layer, shared by every query chunk.
    pub(crate) fn prepare_memory(
        &self,
        memory: MatRef<'_>,
        key_rope: Option<&RopeTable>,
        heads: usize,
        side: &mut MemorySide,
        par: Par,
    ) -> Result<(), MatchingError> {
        let (n, d) = (memory.rows(), memory.cols());
        let mut normed = scratch_mat(&mut side.normed, n, d)?;
        self.norm_mem.forward(memory, normed.reborrow())?;
        let mut keys = scratch_mat(&mut side.keys, n, d)?;
        self.projk.forward(normed.as_ref(), keys.reborrow(), par)?;
        if let Some(rope) = key_rope {
            rope.apply(keys, heads, par)?;
        }
        let values = scratch_mat(&mut side.values, n, d)?;
        self.projv.forward(normed.as_ref(), values, par)?;
        side.rows = n;
        side.dim = d;
        side.heads = heads;
        side.bf16 = self.projk.bf16_backend();
        Ok(())
    }

    /// The block on one chunk of queries (pseudo-code of spec §6.5).
    pub(crate) fn forward_chunk(
        &self,
        state: ChunkState<'_>,
        memory: &GaussianMemory<'_>,
        heads: usize,
        positions: &PositionValues<'_>,
        s: &mut ChunkScratch,
        par: Par,
    ) -> Result<(), MatchingError> {
        let ChunkState {
            mut q,
            mut h,
            mut gm,
            rope,
        } = state;
        let (c, d, r) = (q.rows(), q.cols(), h.cols());
        let mut t = scratch_mat(&mut s.t, c, d)?;
        self.norm_tgt.forward(q.as_ref(), t.reborrow())?;
        let mut q_proj = scratch_mat(&mut s.q_proj, c, d)?;
        self.projq.forward(t.as_ref(), q_proj.reborrow(), par)?;
        if let Some(rope) = rope {
            rope.apply(q_proj.reborrow(), heads, par)?;
        }

        // One softmax, three value streams (prepared with the memory, in this order). From
        // pooled coordinates, the `R`-wide position stream becomes `c` columns per head, or
        // none with one head (it reads `gm`).
        let mut x_acc = scratch_mat(&mut s.x_acc, c, d)?;
        let mut r_acc = scratch_mat(&mut s.r_acc, c, r)?;
        let attention = &mut s.attention;
        match positions {
            PositionValues::Codes(_) => memory.attend(
                q_proj.as_ref(),
                &mut [x_acc.reborrow(), r_acc.reborrow(), gm.reborrow()],
                attention,
                par,
            )?,
            PositionValues::Pooled(encoding) => {
                memory.attend(
                    q_proj.as_ref(),
                    &mut [x_acc.reborrow(), gm.reborrow()],
                    attention,
                    par,
                )?;
                let pooled = gm.as_ref().columns(0, encoding.coord_dim())?;
                encoding.encode(pooled, r_acc.reborrow())?;
            }
            PositionValues::PooledPerHead { encoding, coords } => {
                let mut pooled = scratch_mat(&mut s.coord_acc, c, coords.cols())?;
                memory.attend(
                    q_proj.as_ref(),
                    &mut [x_acc.reborrow(), gm.reborrow(), pooled.reborrow()],
                    attention,
                    par,
                )?;
                encode_per_head(encoding, pooled.as_ref(), heads, r_acc.reborrow(), par)?;
            }
        }

        // Position stream: layer 0 takes the pooled embedding as is.
        match rope {
            None => self.proj_res.forward(r_acc.as_ref(), h.reborrow(), par)?,
            Some(_) => {
                self.proj_res
                    .forward_add(r_acc.as_ref(), h.reborrow(), par)?;
                self.norm_hidden_ca.forward_inplace(h.reborrow())?;
            }
        }
        let mut h_copy = scratch_mat(&mut s.h_copy, c, r)?;
        h_copy.copy_from(h.as_ref())?;
        self.mlp_hidden
            .forward_add(h_copy.as_ref(), h.reborrow(), &mut s.mlp, par)?;
        self.norm_hidden_mlp.forward_inplace(h)?;

        // Query stream: the residual goes onto the *normalised* query, no norm after the Mlp.
        self.proj.forward_add(x_acc.as_ref(), t.reborrow(), par)?;
        self.norm_tgt_ca.forward_inplace(t.reborrow())?;
        q.copy_from(t.as_ref())?;
        self.mlp_tgt.forward_add(t.as_ref(), q, &mut s.mlp, par)?;
        Ok(())
    }
}

/// `out (c, R)` column block `h` (width `R/H`) = `pooled_h W_hᵀ + b_h`, where `pooled_h` is
/// column block `h` (width `c`) of `pooled (c, H·c)` and `W_h`, `b_h` are the rows
/// `h·R/H .. (h+1)·R/H` of the encoding's weight and bias.
///
/// # Errors
/// [`MatchingError::Tensor`] naming `"pooled coordinates"` or `"position codes"` if their
/// widths are not `heads` blocks of `c` and `R/H`.
fn encode_per_head(
    encoding: &BijectivePosEncoding,
    pooled: MatRef<'_>,
    heads: usize,
    mut out: MatMut<'_>,
    par: Par,
) -> Result<(), MatchingError> {
    let (cd, rh) = (encoding.coord_dim(), encoding.code_dim() / heads.max(1));
    TensorError::check_dim("pooled coordinates", "cols", heads * cd, pooled.cols())?;
    TensorError::check_dim("position codes", "cols", heads * rh, out.cols())?;
    let (weight, bias) = (encoding.weight(), encoding.bias());
    for h in 0..heads {
        let rows = h * rh..(h + 1) * rh;
        // An empty bias is reported by `linear` as a length mismatch.
        let b = bias.get(rows).unwrap_or_default();
        linear(
            pooled.columns(h * cd, cd)?,
            weight.row_block(h * rh, rh)?,
            Some(b),
            out.columns_mut(h * rh, rh)?,
            par,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use unicorrn_tensor::Mat;

    use super::*;

    fn encoding() -> BijectivePosEncoding {
        let w: Vec<f32> = (0..8 * 3).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..8).map(|i| 0.1 * i as f32 - 0.3).collect();
        let w = MatRef::new(&w, 8, 3).unwrap();
        BijectivePosEncoding::new(w, &b).unwrap()
    }

    #[test]
    fn head_blocks_take_their_own_coordinates_and_rows() {
        let enc = encoding();
        let x = [[0.5f32, -1.0, 2.0], [0.25, 0.75, -0.5]];
        let mut pooled = Mat::zeros(1, 6);
        pooled.row_mut(0).copy_from_slice(&[x[0], x[1]].concat());
        let mut out = Mat::zeros(1, 8);
        encode_per_head(&enc, pooled.as_ref(), 2, out.as_mut(), Par::Seq).unwrap();
        // Head h's block is `E(x_h)` restricted to its rows.
        for (h, xh) in x.iter().enumerate() {
            let mut full = Mat::zeros(1, 8);
            enc.encode(MatRef::new(xh, 1, 3).unwrap(), full.as_mut())
                .unwrap();
            for j in 4 * h..4 * h + 4 {
                let (a, b) = (out.row(0)[j], full.row(0)[j]);
                assert!((a - b).abs() <= 1e-6, "head {h}, code {j}: {a} vs {b}");
            }
        }
        let narrow = Mat::zeros(1, 5);
        let err = encode_per_head(&enc, narrow.as_ref(), 2, out.as_mut(), Par::Seq);
        assert!(
            matches!(
                err,
                Err(MatchingError::Tensor(TensorError::Dim {
                    tensor: "pooled coordinates",
                    ..
                }))
            ),
            "{err:?}"
        );
    }
}
