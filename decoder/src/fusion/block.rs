//! One fusion block (`MMDecoderBlock`, spec §4.3–4.4.1) and the update of one stream by the
//! other.

use alloc::vec::Vec;

use unicorrn_nn::{
    CrossAttention, CrossRope, ForwardError, LayerNorm, Mlp, Probe, SelfAttention, WeightPath,
};
use unicorrn_ptv3::{Serialized, SerializedAttention};
use unicorrn_tensor::{Mat, MatMut, MatRef, Par, TensorError};

use super::side::{LayerKind, LayerSide};
use super::{FUSION_EPS, FusionConfig, SideScratch};

/// `dec_blocks.{i}.decoder_block`: `self_attn.{qkv, proj}` (image tokens: plain attention
/// with continuous 2D RoPE; point tokens: serialized patch attention with the same
/// weights), `cross_attn.{projq, projk, projv, proj}`, `norm1..3`, `norm_tgt`, `mlp`.
#[derive(Clone, Debug)]
pub(super) struct FusionBlock {
    self_attn: SelfAttention,
    serialized: SerializedAttention,
    cross_attn: CrossAttention,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
    norm_tgt: LayerNorm,
    mlp: Mlp,
    row: usize,
}

impl FusionBlock {
    pub(super) fn load(
        path: &WeightPath<'_>,
        config: &FusionConfig,
        row: usize,
    ) -> Result<Self, ForwardError> {
        let d = config.dim;
        let self_attn =
            SelfAttention::load(&path.at("self_attn"), d, config.heads, config.qkv_bias);
        let serialized = SerializedAttention::from_layers(
            self_attn.qkv().clone(),
            self_attn.proj().clone(),
            config.heads,
        )?;
        let norm = |name: &str| LayerNorm::load(&path.at(name), d, FUSION_EPS);
        Ok(Self {
            serialized,
            cross_attn: CrossAttention::load(&path.at("cross_attn"), d, config.heads),
            norm1: norm("norm1"),
            norm2: norm("norm2"),
            norm3: norm("norm3"),
            norm_tgt: norm("norm_tgt"),
            mlp: Mlp::load(&path.at("mlp"), d, config.mlp_hidden, d),
            self_attn,
            row,
        })
    }

    /// The serialization row this block's point self-attention follows.
    pub(super) fn row(&self) -> usize {
        self.row
    }

    /// The point self-attention (for its rotary tables).
    pub(super) fn serialized(&self) -> &SerializedAttention {
        &self.serialized
    }

    /// The updated stream `A` after attending to the memory stream `m` (both the layer's
    /// inputs). `pcd2pcd` selects the doubly permuted point update of §4.4.1. `probe`
    /// receives `{name}.self_attn` and `{name}.cross_attn`.
    #[allow(
        clippy::too_many_arguments,
        reason = "both streams, their contexts, scratch, threads and probe are all distinct"
    )]
    pub(super) fn update(
        &self,
        a: MatRef<'_>,
        a_side: &LayerSide<'_>,
        m: MatRef<'_>,
        m_side: &LayerSide<'_>,
        pcd2pcd: bool,
        scratch: &mut SideScratch,
        par: Par,
        probe: &mut dyn Probe,
        name: &str,
    ) -> Result<Mat, ForwardError> {
        let (n, d) = (a.rows(), a.cols());
        let memory = self.norm_tgt.apply(m)?;
        let mut branch = Mat::zeros(n, d);
        // The reference sorts pcd2pcd's point features along the curve *and* serialises them
        // again inside the attention; the positions are sorted once (§4.4.1, pitfall 1).
        let sorted = match &a_side.kind {
            LayerKind::Points {
                order,
                inverse,
                cross_sorted,
                ..
            } if pcd2pcd => Some((*order, *inverse, cross_sorted.as_slice())),
            _ => None,
        };
        let mut x = match sorted {
            Some((order, ..)) => gather(a, order)?,
            None => a.to_mat(),
        };
        let normed = self.norm1.apply(x.as_ref())?;
        match &a_side.kind {
            LayerKind::Image { rope } => self.self_attn.forward_add(
                normed.as_ref(),
                Some(rope),
                branch.as_mut(),
                &mut scratch.attention,
                par,
            )?,
            LayerKind::Points {
                order,
                inverse,
                patches,
                self_rope,
                ..
            } => self.serialized.forward(
                normed.as_ref(),
                Serialized { order, inverse },
                patches,
                self_rope,
                branch.as_mut(),
                &mut scratch.serialized,
                par,
            )?,
        }
        record(probe, name, ".self_attn", branch.as_ref());
        add(x.as_mut(), branch.as_ref());
        let q_rope = sorted.map_or(a_side.cross, |(.., cross)| cross);
        self.cross(
            &mut x,
            a_side,
            q_rope,
            &memory,
            m_side,
            &mut branch,
            scratch,
            par,
        )?;
        match &a_side.kind {
            // The reference computes the other point update's cross branch in curve order
            // and records it so.
            LayerKind::Points { order, .. } if sorted.is_none() => {
                if probe.enabled() {
                    let in_curve_order = gather(branch.as_ref(), order)?;
                    record(probe, name, ".cross_attn", in_curve_order.as_ref());
                }
            }
            _ => record(probe, name, ".cross_attn", branch.as_ref()),
        }
        add(x.as_mut(), branch.as_ref());
        if let Some((_, inverse, _)) = sorted {
            x = gather(x.as_ref(), inverse)?;
        }
        let normed = self.norm3.apply(x.as_ref())?;
        self.mlp
            .forward_add(normed.as_ref(), x.as_mut(), &mut scratch.hidden, par)?;
        Ok(x)
    }

    /// `branch = CrossAttn(LN2(x), memory)`, segment `b` of `x` (rotated by `q_rope[b]`)
    /// attending to segment `b` of the memory (rotated by the memory side's table).
    #[allow(
        clippy::too_many_arguments,
        reason = "queries, their tables, memory, its side, output, scratch and threads"
    )]
    fn cross(
        &self,
        x: &mut Mat,
        a_side: &LayerSide<'_>,
        q_rope: &[unicorrn_rope::RopeTable],
        memory: &Mat,
        m_side: &LayerSide<'_>,
        branch: &mut Mat,
        scratch: &mut SideScratch,
        par: Par,
    ) -> Result<(), ForwardError> {
        let queries = self.norm2.apply(x.as_ref())?;
        branch.as_mut().fill(0.0);
        for (b, (qr, mr)) in a_side.segments.iter().zip(m_side.segments).enumerate() {
            let rope = CrossRope {
                query: q_rope.get(b),
                key: m_side.cross.get(b),
            };
            if rope.query.is_none() || rope.key.is_none() {
                return Err(ForwardError::Input {
                    input: "fusion pair",
                    problem: alloc::format!("no rotary table for segment {b}"),
                });
            }
            let mut out = branch.as_mut();
            self.cross_attn.forward_add(
                queries.as_ref().row_block(qr.start, qr.len())?,
                memory.as_ref().row_block(mr.start, mr.len())?,
                rope,
                out.row_block_mut(qr.start, qr.len())?,
                &mut scratch.attention,
                par,
            )?;
        }
        Ok(())
    }
}

/// `out[j] = x[index[j]]`.
fn gather(x: MatRef<'_>, index: &[usize]) -> Result<Mat, ForwardError> {
    TensorError::check_dim("serialized order", "len", x.rows(), index.len())?;
    let mut data = Vec::with_capacity(x.rows() * x.cols());
    for &i in index {
        if i >= x.rows() {
            return Err(ForwardError::Input {
                input: "serialized order",
                problem: "index out of range".into(),
            });
        }
        data.extend_from_slice(x.row(i));
    }
    Ok(Mat::from_vec(data, x.rows(), x.cols())?)
}

/// `x += y` (same shape, made so by the caller).
fn add(mut x: MatMut<'_>, y: MatRef<'_>) {
    for i in 0..x.rows() {
        for (a, b) in x.row_mut(i).iter_mut().zip(y.row(i)) {
            *a += b;
        }
    }
}

fn record(probe: &mut dyn Probe, name: &str, suffix: &str, t: MatRef<'_>) {
    if probe.enabled() {
        probe.record(&alloc::format!("{name}{suffix}"), t);
    }
}
