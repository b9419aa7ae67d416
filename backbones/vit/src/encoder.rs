use alloc::format;
use alloc::vec::Vec;

use unicorrn_nn::{ForwardError, LayerNorm, Probe, WeightPath};
use unicorrn_rope::RopeVit2d;
use unicorrn_tensor::{Mat, Par};

use crate::block::EPS;
use crate::{Image, PatchEmbed, VitBlock, VitBlockScratch, VitConfig};

/// The image encoder: patch embedding, `depth` blocks, `enc_norm`.
#[derive(Clone, Debug)]
pub struct ImageEncoder {
    config: VitConfig,
    patch_embed: PatchEmbed,
    blocks: Vec<VitBlock>,
    enc_norm: LayerNorm,
    rope: RopeVit2d,
}

/// Reusable working memory of one encoder forward (grows to the largest image seen).
#[derive(Debug, Default)]
pub struct VitScratch {
    patches: Vec<f32>,
    blocks: VitBlockScratch,
}

impl VitScratch {
    /// Empty scratch.
    pub fn new() -> Self {
        Self::default()
    }
}

/// The encoder's output: `enc_norm` of the last block, one row per patch, row-major.
#[derive(Clone, Debug)]
pub struct EncodedImage {
    /// `(rows · cols, dim)` tokens.
    pub tokens: Mat,
    /// Token grid rows (`H / patch`).
    pub rows: usize,
    /// Token grid columns (`W / patch`).
    pub cols: usize,
}

impl ImageEncoder {
    /// Loads `patch_embed` from `patch_path` (`patch_embed`) and the blocks and `enc_norm`
    /// from `encoder_path` (`img_encoder`).
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"config"`) for inconsistent hyper-parameters (width not a
    /// multiple of the heads, head width not a multiple of 4, zero sizes).
    pub fn load(
        patch_path: &WeightPath<'_>,
        encoder_path: &WeightPath<'_>,
        config: &VitConfig,
    ) -> Result<Self, ForwardError> {
        let bad = |problem| ForwardError::Input {
            input: "config",
            problem,
        };
        if config.patch_size == 0 || config.dim == 0 || config.heads == 0 || config.mlp_hidden == 0
        {
            return Err(bad(format!(
                "image encoder sizes must be positive: {config:?}"
            )));
        }
        if !config.dim.is_multiple_of(config.heads) {
            return Err(bad(format!(
                "EMBED_DIM {} is not a multiple of NUM_HEADS {}",
                config.dim, config.heads
            )));
        }
        let rope = RopeVit2d::with_base(config.head_dim(), config.rope_base)?;
        let blocks_path = encoder_path.at("enc_blocks");
        Ok(Self {
            config: config.clone(),
            patch_embed: PatchEmbed::load(patch_path, config.patch_size, config.dim),
            blocks: (0..config.depth)
                .map(|i| VitBlock::load(&blocks_path.at(i), config))
                .collect(),
            enc_norm: LayerNorm::load(&encoder_path.at("enc_norm"), config.dim, EPS),
            rope,
        })
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &VitConfig {
        &self.config
    }

    /// Encodes one image. `probe` receives `patch_embed.tokens`, `enc.block{i}` and `enc.out`.
    ///
    /// # Errors
    /// [`ForwardError::Input`] for an image that does not tile into patches or is portrait.
    pub fn forward(
        &self,
        image: &Image,
        scratch: &mut VitScratch,
        par: Par,
        probe: &mut dyn Probe,
    ) -> Result<EncodedImage, ForwardError> {
        let (rows, cols) = self.patch_embed.grid(image)?;
        let mut x = Mat::zeros(rows * cols, self.config.dim);
        self.patch_embed
            .forward(image, x.as_mut(), &mut scratch.patches, par)?;
        probe.record("patch_embed.tokens", x.as_ref());
        // One rotary table for every block, head, query and key of this image.
        let rope = self.rope.table(&PatchEmbed::positions(rows, cols), par)?;
        for (i, block) in self.blocks.iter().enumerate() {
            block.forward(x.as_mut(), &rope, &mut scratch.blocks, par)?;
            if probe.enabled() {
                probe.record(&format!("enc.block{i}"), x.as_ref());
            }
        }
        self.enc_norm.forward_inplace(x.as_mut())?;
        probe.record("enc.out", x.as_ref());
        Ok(EncodedImage {
            tokens: x,
            rows,
            cols,
        })
    }

    /// Encodes two images of the same size as one batch: every projection of every block is
    /// one GEMM over both images' tokens (1536 rows for two 512×384 images instead of two
    /// of 768), attention stays within each image. Each output equals [`forward`]'s for
    /// that image (the rows of a GEMM do not interact).
    ///
    /// [`forward`]: Self::forward
    ///
    /// # Errors
    /// As [`forward`](Self::forward), and [`ForwardError::Input`] when the sizes differ.
    pub fn forward_pair(
        &self,
        images: [&Image; 2],
        scratch: &mut VitScratch,
        par: Par,
    ) -> Result<[EncodedImage; 2], ForwardError> {
        let (rows, cols) = self.patch_embed.grid(images[0])?;
        if self.patch_embed.grid(images[1])? != (rows, cols) {
            return Err(ForwardError::Input {
                input: "images",
                problem: format!(
                    "a pair batch needs equal sizes, got {}x{} and {}x{}",
                    images[0].height(),
                    images[0].width(),
                    images[1].height(),
                    images[1].width()
                ),
            });
        }
        let (tokens, dim) = (rows * cols, self.config.dim);
        let mut x = Mat::zeros(2 * tokens, dim);
        for (i, image) in images.into_iter().enumerate() {
            let mut all = x.as_mut();
            let part = all.row_block_mut(i * tokens, tokens)?;
            self.patch_embed
                .forward(image, part, &mut scratch.patches, par)?;
        }
        let rope = self.rope.table(&PatchEmbed::positions(rows, cols), par)?;
        for block in &self.blocks {
            block.forward_batched(x.as_mut(), tokens, &rope, &mut scratch.blocks, par)?;
        }
        self.enc_norm.forward_inplace(x.as_mut())?;
        let mut data = x.into_vec();
        let second = data.split_off(tokens * dim);
        let encoded = |data| -> Result<EncodedImage, ForwardError> {
            Ok(EncodedImage {
                tokens: Mat::from_vec(data, tokens, dim)?,
                rows,
                cols,
            })
        };
        Ok([encoded(data)?, encoded(second)?])
    }
}
