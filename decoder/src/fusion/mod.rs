//! The feature-fusion encoder (`feat_encoder`, spec §4.1–4.4): modal input projections,
//! cross-view blocks applied in both directions with shared weights, then `dec_norm`.
//!
//! * [`FusionConfig`]: the hyper-parameters (`FEAT_ENCODER.*`).
//! * [`FusionEncoder`]: `decoder_embed_{img,pcd}`, `dec_blocks.{i}.decoder_block`, `dec_norm`.
//! * [`FusionSide`]: one side of the pair — an image's backbone tokens, or an encoded point
//!   batch whose last level is fused (its position cache is extended, first writer wins).
//! * [`cell_centres`]: the normalised `(x, y)` cell-centre map both RoPEs of image tokens use.

mod block;
mod coords;
mod side;

use alloc::format;
use alloc::vec::Vec;

// The side-by-side updates (std only: they need threads) run without a probe.
#[cfg(feature = "std")]
use unicorrn_nn::NoProbe;
use unicorrn_nn::{AttentionBuffers, ForwardError, LayerNorm, Linear, Probe, WeightPath};
use unicorrn_ptv3::EncodedCloud;
use unicorrn_tensor::{Mat, MatRef, Par, about_equal};

use block::FusionBlock;
pub use coords::cell_centres;
use side::Side;

/// LayerNorm eps of every norm of the feature encoder (and of both upsamplers).
pub const FUSION_EPS: f32 = 1e-6;

/// The fusion encoder's hyper-parameters (official `FEAT_ENCODER.*`, `PATCH_SIZE`).
#[derive(Clone, Debug, PartialEq)]
pub struct FusionConfig {
    /// Width of the image backbone tokens (`IMG_ENC_EMBED_DIM`, LARGE 1024).
    pub image_channels: usize,
    /// Width of the point encoder's last level (`PCD_ENC_EMBED_DIM`, LARGE 512).
    pub point_channels: usize,
    /// Fusion width (`DEC_EMBED_DIM`, LARGE 768).
    pub dim: usize,
    /// Number of blocks (`DEC_DEPTH`, LARGE 12).
    pub depth: usize,
    /// Attention heads (`NUM_HEADS`, LARGE 16; the head width must be a multiple of 4).
    pub heads: usize,
    /// MLP hidden width (`DEC_EMBED_DIM · MLP_RATIO`).
    pub mlp_hidden: usize,
    /// Whether the self-attention's fused qkv has a bias (`QKV_BIAS`).
    pub qkv_bias: bool,
    /// Length of `POINT_ORDER`: block `i` uses serialization row `i % order_rows`.
    pub order_rows: usize,
    /// Maximum point patch (`POINT_CLOUD_PATCH_SIZE`); must agree with the encoder's last
    /// stage, whose `pad`/`unpad` the fusion reuses.
    pub patch_size: usize,
    /// Pixels per image token (`PATCH_SIZE`, 16): the cell size of [`cell_centres`].
    pub image_patch: usize,
    /// `MODAL_NORM`: a LayerNorm after each modality's embedding (the released stage-2
    /// model); without it (the stage-1 configs) the embedding is the Linear alone and the
    /// checkpoint has no `decoder_embed_{img,pcd}.1.*`.
    pub modal_norm: bool,
}

impl FusionConfig {
    /// The released LARGE stage-2 fusion encoder (12 blocks of width 768); the model's LARGE
    /// preset is built from it.
    pub const LARGE: Self = Self {
        image_channels: 1024,
        point_channels: 512,
        dim: 768,
        depth: 12,
        heads: 16,
        mlp_hidden: 3072,
        qkv_bias: true,
        order_rows: 4,
        patch_size: 1024,
        image_patch: 16,
        modal_norm: true,
    };

    /// Checks sizes the layers cannot check themselves.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"config"`) naming the inconsistency.
    pub fn check(&self) -> Result<(), ForwardError> {
        let bad = |problem| {
            Err(ForwardError::Input {
                input: "config",
                problem,
            })
        };
        if self.heads == 0 || !self.dim.is_multiple_of(self.heads) {
            return bad(format!(
                "fusion width {} does not split into {} heads",
                self.dim, self.heads
            ));
        }
        if !(self.dim / self.heads).is_multiple_of(4) {
            return bad(format!(
                "fusion head width {} is not a multiple of 4 (continuous 2D RoPE)",
                self.dim / self.heads
            ));
        }
        for (name, v) in [
            ("IMG_ENC_EMBED_DIM", self.image_channels),
            ("PCD_ENC_EMBED_DIM", self.point_channels),
            ("MLP hidden width", self.mlp_hidden),
            ("POINT_ORDER length", self.order_rows),
            ("POINT_CLOUD_PATCH_SIZE", self.patch_size),
            ("PATCH_SIZE", self.image_patch),
        ] {
            if v == 0 {
                return bad(format!("{name} is 0"));
            }
        }
        Ok(())
    }

    /// Width of one attention head.
    pub fn head_dim(&self) -> usize {
        self.dim.checked_div(self.heads).unwrap_or(0)
    }
}

/// One side of the fused pair.
#[derive(Debug)]
pub enum FusionSide<'a> {
    /// One image's backbone tokens `(height · width, IMG_ENC_EMBED_DIM)` (after `enc_norm`),
    /// row-major over its `height × width` token grid.
    Image {
        /// The tokens.
        tokens: MatRef<'a>,
        /// Token rows (image height / `PATCH_SIZE`).
        height: usize,
        /// Token columns (image width / `PATCH_SIZE`).
        width: usize,
    },
    /// An encoded point batch: its last level is fused; its `pad`/`unpad` and position
    /// cache are read and, where absent, filled (as the reference's Point dict is).
    Points(&'a mut EncodedCloud),
}

/// The fused tokens of both sides after `dec_norm`, in each side's own token order (image
/// tokens row-major, points in point order of the last level).
#[derive(Clone, Debug, PartialEq)]
pub struct Fused {
    /// `(N_src, dim)`.
    pub src: Mat,
    /// `(N_tgt, dim)`.
    pub tgt: Mat,
}

/// Working memory of [`FusionEncoder::forward`] (grows, reused across calls): one set per
/// side, as the two sides of a block may be updated side by side.
#[derive(Debug, Default)]
pub struct FusionScratch {
    src: SideScratch,
    tgt: SideScratch,
}

/// The working memory of one side's update.
#[derive(Debug, Default)]
struct SideScratch {
    attention: AttentionBuffers,
    serialized: unicorrn_ptv3::PatchAttentionBuffers,
    hidden: Vec<f32>,
}

impl FusionScratch {
    /// Empty scratch.
    pub fn new() -> Self {
        Self::default()
    }
}

/// `feat_encoder` without its upsamplers: `decoder_embed_{img,pcd}` (Linear → LN, or the
/// Linear alone without `modal_norm`), the
/// bidirectional blocks, `dec_norm`.
#[derive(Clone, Debug)]
pub struct FusionEncoder {
    config: FusionConfig,
    embed_img: (Linear, Option<LayerNorm>),
    embed_pcd: (Linear, Option<LayerNorm>),
    blocks: Vec<FusionBlock>,
    dec_norm: LayerNorm,
}

impl FusionEncoder {
    /// Loads the encoder under `path` (`feat_encoder`).
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"config"`) for an inconsistent config.
    pub fn load(path: &WeightPath<'_>, config: &FusionConfig) -> Result<Self, ForwardError> {
        config.check()?;
        let d = config.dim;
        let embed = |name: &str, c_in: usize| {
            let p = path.at(name);
            (
                Linear::load(&p.at(0), c_in, d, true),
                config
                    .modal_norm
                    .then(|| LayerNorm::load(&p.at(1), d, FUSION_EPS)),
            )
        };
        let blocks = (0..config.depth)
            .map(|i| {
                FusionBlock::load(
                    &path.at("dec_blocks").at(i).at("decoder_block"),
                    config,
                    i % config.order_rows,
                )
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            embed_img: embed("decoder_embed_img", config.image_channels),
            embed_pcd: embed("decoder_embed_pcd", config.point_channels),
            blocks,
            dec_norm: LayerNorm::load(&path.at("dec_norm"), d, FUSION_EPS),
            config: config.clone(),
        })
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &FusionConfig {
        &self.config
    }

    /// Fuses `src` with `tgt` (any of img2img, img2pcd, pcd2img, pcd2pcd).
    ///
    /// `probe` receives the fixture's names: `fenc.patch_coord_map` (when a side is an
    /// image), `fenc.embed.{src,tgt}`, `fenc.block{i}.{src,tgt}_update.{self_attn,cross_attn}`
    /// (branches before their residual), `fenc.block{i}.{src,tgt}`, `fenc.norm.{src,tgt}`.
    /// Point rows are in point order, except where the reference computes in curve order
    /// (`serialized_order[i % 4]`) and records so: `cross_attn` always, and `self_attn` too in
    /// pcd2pcd, whose self-attention input is already curve-ordered (§4.4.1).
    ///
    /// An image meets exactly one point cloud; two point batches must hold the same number
    /// of clouds (cloud `b` attends to cloud `b`).
    ///
    /// # Errors
    /// [`ForwardError`]: token widths or grid sizes that disagree, batches that do not pair,
    /// a level without serialization rows, a cached patch size other than this module's.
    pub fn forward(
        &self,
        src: FusionSide<'_>,
        tgt: FusionSide<'_>,
        scratch: &mut FusionScratch,
        par: Par,
        probe: &mut dyn Probe,
    ) -> Result<Fused, ForwardError> {
        let mut src = Side::new(src, &self.config, par)?;
        let mut tgt = Side::new(tgt, &self.config, par)?;
        side::check_pairing(&src, &tgt)?;
        for s in [&src, &tgt] {
            if let Some(map) = s.coord_map() {
                probe.record("fenc.patch_coord_map", map.as_ref());
                break;
            }
        }
        let mut x_src = self.embed(&src, par)?;
        let mut x_tgt = self.embed(&tgt, par)?;
        probe.record("fenc.embed.src", x_src.as_ref());
        probe.record("fenc.embed.tgt", x_tgt.as_ref());
        let both_points = src.is_points() && tgt.is_points();
        // The two updates of a block read only the block's inputs (the target update reads
        // the *input* source, not the new one, §4.3), so with several threads and sides of
        // about one size they run side by side, each on half of the threads.
        // Side by side only with threads to split (a build without them has none).
        let side_by_side = par.halves().filter(|_| {
            cfg!(feature = "std") && !probe.enabled() && about_equal(x_src.rows(), x_tgt.rows())
        });
        for (i, block) in self.blocks.iter().enumerate() {
            let ls = src.layer(block, both_points, par)?;
            let lt = tgt.layer(block, both_points, par)?;
            let name = |role: &str| format!("fenc.block{i}.{role}_update");
            let FusionScratch {
                src: src_scratch,
                tgt: tgt_scratch,
            } = scratch;
            let (new_src, new_tgt) = match side_by_side {
                #[cfg(feature = "std")]
                Some((par_src, par_tgt)) => {
                    let (new_src, new_tgt) = rayon::join(
                        || {
                            let (a, m) = (x_src.as_ref(), x_tgt.as_ref());
                            block.update(
                                a,
                                &ls,
                                m,
                                &lt,
                                both_points,
                                src_scratch,
                                par_src,
                                &mut NoProbe,
                                "",
                            )
                        },
                        || {
                            let (a, m) = (x_tgt.as_ref(), x_src.as_ref());
                            block.update(
                                a,
                                &lt,
                                m,
                                &ls,
                                both_points,
                                tgt_scratch,
                                par_tgt,
                                &mut NoProbe,
                                "",
                            )
                        },
                    );
                    (new_src?, new_tgt?)
                }
                _ => {
                    let new_src = block.update(
                        x_src.as_ref(),
                        &ls,
                        x_tgt.as_ref(),
                        &lt,
                        both_points,
                        src_scratch,
                        par,
                        probe,
                        &name("src"),
                    )?;
                    let new_tgt = block.update(
                        x_tgt.as_ref(),
                        &lt,
                        x_src.as_ref(),
                        &ls,
                        both_points,
                        tgt_scratch,
                        par,
                        probe,
                        &name("tgt"),
                    )?;
                    (new_src, new_tgt)
                }
            };
            x_src = new_src;
            x_tgt = new_tgt;
            probe.record(&format!("fenc.block{i}.src"), x_src.as_ref());
            probe.record(&format!("fenc.block{i}.tgt"), x_tgt.as_ref());
        }
        self.dec_norm.forward_inplace(x_src.as_mut())?;
        self.dec_norm.forward_inplace(x_tgt.as_mut())?;
        probe.record("fenc.norm.src", x_src.as_ref());
        probe.record("fenc.norm.tgt", x_tgt.as_ref());
        Ok(Fused {
            src: x_src,
            tgt: x_tgt,
        })
    }

    fn embed(&self, side: &Side<'_>, par: Par) -> Result<Mat, ForwardError> {
        let (linear, norm) = if side.is_points() {
            &self.embed_pcd
        } else {
            &self.embed_img
        };
        let input = side.input();
        unicorrn_tensor::TensorError::check_dim(
            if side.is_points() {
                "point features"
            } else {
                "image tokens"
            },
            "cols",
            linear.in_features(),
            input.cols(),
        )?;
        let mut x = Mat::zeros(input.rows(), self.config.dim);
        linear.forward(input, x.as_mut(), par)?;
        if let Some(norm) = norm {
            norm.forward_inplace(x.as_mut())?;
        }
        Ok(x)
    }
}
