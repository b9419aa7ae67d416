//! The PTv3 block (pre-norm): conditional position encoding, serialized attention, MLP.

use alloc::format;
use alloc::vec::Vec;

use unicorrn_nn::{ForwardError, LayerNorm, Linear, Mlp, Probe, WeightPath, scratch_mat};
use unicorrn_rope::RopeTable;
use unicorrn_tensor::{MatMut, MatRef, Par, TensorError};

use crate::attention::{PatchAttentionBuffers, Serialized};
use crate::conv::ConvScratch;
use crate::{ConvSpec, NeighbourMap, Patches, SerializedAttention, SparseConv3d};

/// LayerNorm eps of the encoder's norms (the upsampler's blocks use 1e-6).
pub const ENCODER_EPS: f32 = 1e-5;

/// Kernel side of the conditional position encoding.
pub const CPE_KERNEL: usize = 3;

/// One block, `C` channels:
/// ```text
/// x += LN(Linear(SubMConv3d_3(x)))          cpe.{0, 1, 2}
/// x += Attn(LN1(x))                         norm1.0, attn.{qkv, proj}
/// x += MLP(LN2(x))                          norm2.0, mlp.0.{fc1, fc2}
/// ```
/// Usable on any level: the caller passes the level's neighbour map (kernel 3), patches,
/// serialization row and rotary table. The LayerNorm eps is a parameter (1e-5 in the encoder,
/// 1e-6 in the upsampler).
#[derive(Clone, Debug)]
pub struct PtBlock {
    cpe_conv: SparseConv3d,
    cpe_linear: Linear,
    cpe_norm: LayerNorm,
    norm1: LayerNorm,
    attn: SerializedAttention,
    norm2: LayerNorm,
    mlp: Mlp,
}

/// What a block needs from its level.
#[derive(Clone, Copy, Debug)]
pub struct BlockContext<'a> {
    /// The level's kernel-3 neighbour map.
    pub map: &'a NeighbourMap,
    /// The serialization row of this block (`i % 4`).
    pub row: Serialized<'a>,
    /// The level's patches (cached by the first attention of the level).
    pub patches: &'a Patches,
    /// The rotary table of the row's cached positions.
    pub rope: &'a RopeTable,
}

/// Working memory of a block (grows, reused across calls and levels).
#[derive(Debug, Default)]
pub struct BlockScratch {
    normed: Vec<f32>,
    branch: Vec<f32>,
    conv_out: Vec<f32>,
    hidden: Vec<f32>,
    conv: ConvScratch,
    attention: PatchAttentionBuffers,
}

impl BlockScratch {
    /// Empty scratch.
    pub fn new() -> Self {
        Self::default()
    }
}

impl PtBlock {
    /// Loads the block under `path` (`…enc{s}.block{i}`).
    ///
    /// # Errors
    /// As [`SerializedAttention::load`].
    pub fn load(
        path: &WeightPath<'_>,
        channels: usize,
        heads: usize,
        mlp_hidden: usize,
        qkv_bias: bool,
        eps: f32,
    ) -> Result<Self, ForwardError> {
        let c = channels;
        let cpe = path.at("cpe");
        let mlp = path.at("mlp").at(0);
        Ok(Self {
            cpe_conv: SparseConv3d::load(
                &cpe.at(0),
                ConvSpec {
                    in_channels: c,
                    out_channels: c,
                    kernel: CPE_KERNEL,
                    bias: true,
                },
            ),
            cpe_linear: Linear::load(&cpe.at(1), c, c, true),
            cpe_norm: LayerNorm::load(&cpe.at(2), c, eps),
            norm1: LayerNorm::load(&path.at("norm1").at(0), c, eps),
            attn: SerializedAttention::load(&path.at("attn"), c, heads, qkv_bias)?,
            norm2: LayerNorm::load(&path.at("norm2").at(0), c, eps),
            mlp: Mlp::from_layers(
                Linear::load(&mlp.at("fc1"), c, mlp_hidden, true),
                Linear::load(&mlp.at("fc2"), mlp_hidden, c, true),
            ),
        })
    }

    /// The block's attention (for its rotary tables).
    pub fn attention(&self) -> &SerializedAttention {
        &self.attn
    }

    /// Width `C`.
    pub fn channels(&self) -> usize {
        self.attn.channels()
    }

    /// Updates `x (N, C)` in place. The CPE convolves `cpe_input` when given (the
    /// upsampler's first block convolves the skip features only, spec §4.6), else `x`.
    /// `probe` receives `{name}.cpe`, `{name}.attn`, `{name}.mlp` (branches before their
    /// residual) and `{name}`.
    ///
    /// # Errors
    /// [`ForwardError`] on any shape disagreement between `x`, `cpe_input` and `ctx`.
    #[allow(
        clippy::too_many_arguments,
        reason = "inputs, level context, scratch, threads and probe are all distinct"
    )]
    pub fn forward(
        &self,
        mut x: MatMut<'_>,
        cpe_input: Option<MatRef<'_>>,
        ctx: &BlockContext<'_>,
        scratch: &mut BlockScratch,
        par: Par,
        probe: &mut dyn Probe,
        name: &str,
    ) -> Result<(), ForwardError> {
        let (n, c) = (x.rows(), x.cols());
        TensorError::check_dim("block input", "cols", self.channels(), c)?;
        let mut branch = scratch_mat(&mut scratch.branch, n, c)?;

        // Conditional position encoding.
        let mut conv = scratch_mat(&mut scratch.conv_out, n, c)?;
        let cpe_src = cpe_input.unwrap_or(x.as_ref());
        TensorError::check_dim("cpe input", "rows", n, cpe_src.rows())?;
        self.cpe_conv
            .forward(cpe_src, ctx.map, conv.reborrow(), &mut scratch.conv, par)?;
        self.cpe_linear
            .forward(conv.as_ref(), branch.reborrow(), par)?;
        self.cpe_norm.forward_inplace(branch.reborrow())?;
        record(probe, name, ".cpe", branch.as_ref());
        add(x.reborrow(), branch.as_ref());

        // Serialized attention.
        let mut normed = scratch_mat(&mut scratch.normed, n, c)?;
        self.norm1.forward(x.as_ref(), normed.reborrow())?;
        self.attn.forward(
            normed.as_ref(),
            ctx.row,
            ctx.patches,
            ctx.rope,
            branch.reborrow(),
            &mut scratch.attention,
            par,
        )?;
        record(probe, name, ".attn", branch.as_ref());
        add(x.reborrow(), branch.as_ref());

        // MLP.
        self.norm2.forward(x.as_ref(), normed.reborrow())?;
        self.mlp
            .forward(normed.as_ref(), branch.reborrow(), &mut scratch.hidden, par)?;
        record(probe, name, ".mlp", branch.as_ref());
        add(x.reborrow(), branch.as_ref());
        record(probe, name, "", x.as_ref());
        Ok(())
    }
}

/// `x += y` (same shape, checked by the caller).
fn add(mut x: MatMut<'_>, y: MatRef<'_>) {
    for i in 0..x.rows() {
        for (a, b) in x.row_mut(i).iter_mut().zip(y.row(i)) {
            *a += b;
        }
    }
}

fn record(probe: &mut dyn Probe, name: &str, suffix: &str, t: MatRef<'_>) {
    if probe.enabled() {
        probe.record(&format!("{name}{suffix}"), t);
    }
}
