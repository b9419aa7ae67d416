/// The image encoder's hyper-parameters (official config: `PATCH_SIZE`, `IMG_POS_EMBED`,
/// `BACKBONE.IMAGE.{DEPTH, EMBED_DIM, NUM_HEADS, MLP_RATIO, QKV_BIAS}`).
#[derive(Clone, Debug, PartialEq)]
pub struct VitConfig {
    /// Side of the square patches (16).
    pub patch_size: usize,
    /// Token width (1024 LARGE).
    pub dim: usize,
    /// Number of blocks (24 LARGE).
    pub depth: usize,
    /// Attention heads (16 LARGE).
    pub heads: usize,
    /// MLP hidden width, `dim · MLP_RATIO` (4096 LARGE).
    pub mlp_hidden: usize,
    /// Whether the fused qkv projection has a bias.
    pub qkv_bias: bool,
    /// RoPE base (`"RoPE100"` → 100).
    pub rope_base: f32,
}

impl VitConfig {
    /// Width of one attention head.
    pub fn head_dim(&self) -> usize {
        self.dim / self.heads.max(1)
    }
}
