use alloc::string::String;
use alloc::vec::Vec;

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
    /// The released LARGE stage-2 image encoder (a ViT-L: 24 blocks of width 1024); the
    /// model's LARGE preset is built from it.
    pub const LARGE: Self = Self {
        patch_size: 16,
        dim: 1024,
        depth: 24,
        heads: 16,
        mlp_hidden: 4096,
        qkv_bias: true,
        rope_base: 100.0,
    };

    /// Width of one attention head.
    pub fn head_dim(&self) -> usize {
        self.dim / self.heads.max(1)
    }
}

/// The keys and shapes of the LARGE stage-2 state dict this crate loads (`patch_embed.*`,
/// `img_encoder.*`; 292 tensors, in registration order), for random weights of the released
/// shapes without a download.
pub fn large_stage2_shapes() -> Vec<(String, Vec<usize>)> {
    unicorrn_nn::parse_shapes(include_str!("../presets/large-stage2-state-dict.txt"))
}
