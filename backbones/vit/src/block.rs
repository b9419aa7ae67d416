use alloc::vec::Vec;

use unicorrn_nn::{
    AttentionBuffers, ForwardError, LayerNorm, Mlp, SelfAttention, WeightPath, scratch_mat,
};
use unicorrn_rope::RopeTable;
use unicorrn_tensor::{MatMut, Par};

use crate::VitConfig;

/// LayerNorm eps of every norm in the image encoder.
pub(crate) const EPS: f32 = 1e-6;

/// The working memory of [`VitBlock::forward`] (grows to the largest input, then reused by
/// every block and call).
#[derive(Debug, Default)]
pub struct VitBlockScratch {
    /// The LayerNorm outputs.
    normed: Vec<f32>,
    /// The Mlp's hidden activations.
    hidden: Vec<f32>,
    attention: AttentionBuffers,
}

/// One pre-norm ViT block: `x += Attn(LN1 x)`, `x += Mlp(LN2 x)`.
#[derive(Clone, Debug)]
pub struct VitBlock {
    norm1: LayerNorm,
    attn: SelfAttention,
    norm2: LayerNorm,
    mlp: Mlp,
}

impl VitBlock {
    /// Loads `path.{norm1, attn.qkv, attn.proj, norm2, mlp.fc1, mlp.fc2}`.
    pub fn load(path: &WeightPath<'_>, config: &VitConfig) -> Self {
        let d = config.dim;
        Self {
            norm1: LayerNorm::load(&path.at("norm1"), d, EPS),
            attn: SelfAttention::load(&path.at("attn"), d, config.heads, config.qkv_bias),
            norm2: LayerNorm::load(&path.at("norm2"), d, EPS),
            mlp: Mlp::load(&path.at("mlp"), d, config.mlp_hidden, d),
        }
    }

    /// Updates the tokens `x` in place; `rope` holds one row per token.
    ///
    /// # Errors
    /// [`ForwardError`] on a shape mismatch.
    pub fn forward(
        &self,
        x: MatMut<'_>,
        rope: &RopeTable,
        scratch: &mut VitBlockScratch,
        par: Par,
    ) -> Result<(), ForwardError> {
        // One image of all the rows (at least 1 long, so that no rows is no work).
        let tokens = x.rows().max(1);
        self.forward_batched(x, tokens, rope, scratch, par)
    }

    /// [`forward`](Self::forward) for several images of `tokens` tokens each, stacked in `x`:
    /// every projection is one GEMM over all of them; attention stays within each image.
    ///
    /// # Errors
    /// [`ForwardError`] on a shape mismatch.
    pub fn forward_batched(
        &self,
        mut x: MatMut<'_>,
        tokens: usize,
        rope: &RopeTable,
        scratch: &mut VitBlockScratch,
        par: Par,
    ) -> Result<(), ForwardError> {
        let VitBlockScratch {
            normed,
            hidden,
            attention,
        } = scratch;
        let mut n = scratch_mat(normed, x.rows(), x.cols())?;
        self.norm1.forward(x.as_ref(), n.reborrow())?;
        self.attn.forward_add_batched(
            n.as_ref(),
            tokens,
            Some(rope),
            x.reborrow(),
            attention,
            par,
        )?;
        self.norm2.forward(x.as_ref(), n.reborrow())?;
        self.mlp.forward_add(n.as_ref(), x, hidden, par)?;
        Ok(())
    }
}
