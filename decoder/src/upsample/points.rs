//! PTv3Upsampler3D (spec §4.6): serialized unpooling onto the parent level, then PTv3 blocks
//! on that level with its cached serialization, patches and positions.

use alloc::format;

use unicorrn_nn::{ForwardError, LayerNorm, Linear, Probe, WeightPath};
use unicorrn_ptv3::{
    BlockContext, BlockScratch, CPE_KERNEL, EncodedCloud, NeighbourMap, Patches, Positions,
    PtBlock, Serialized, slot_positions,
};
use unicorrn_tensor::{Mat, MatRef, Par, TensorError, gelu_inplace};

use crate::fusion::FUSION_EPS;

/// `FEAT_ENCODER.PCD_UPSAMPLER.*` (one decoder stage, as in every shipped config).
#[derive(Clone, Debug, PartialEq)]
pub struct PointUpsamplerConfig {
    /// Width of the parent level's encoder features (`BBONE_DIMS[0]`, LARGE 128).
    pub backbone_channels: usize,
    /// Width of the fused tokens (`ENC_EMBED_DIM`, LARGE 768).
    pub fused_channels: usize,
    /// Output width (`DEC_DIMS[0]`, LARGE 512).
    pub channels: usize,
    /// Blocks after the unpooling (`DEC_DEPTHS[0]`, LARGE 3).
    pub depth: usize,
    /// Heads of the blocks (`NUM_HEADS[0]`, LARGE 32).
    pub heads: usize,
    /// MLP hidden width of the blocks (`DEC_DIMS[0] · MLP_RATIO`).
    pub mlp_hidden: usize,
    /// Whether the blocks' qkv has a bias (`QKV_BIAS`).
    pub qkv_bias: bool,
    /// Maximum patch (`PATCH_SIZE[0]`); must agree with the encoder's parent stage.
    pub patch_size: usize,
    /// Length of `POINT_ORDER`: block `i` uses row `i % order_rows`.
    pub order_rows: usize,
}

impl PointUpsamplerConfig {
    /// The released LARGE stage-2 point upsampler (level 1 to 512 channels, 3 blocks).
    pub const LARGE: Self = Self {
        backbone_channels: 128,
        fused_channels: 768,
        channels: 512,
        depth: 3,
        heads: 32,
        mlp_hidden: 2048,
        qkv_bias: true,
        patch_size: 1024,
        order_rows: 4,
    };
}

/// Working memory of [`PointUpsampler::forward`].
#[derive(Debug, Default)]
pub struct PointUpsamplerScratch {
    block: BlockScratch,
}

impl PointUpsamplerScratch {
    /// Empty scratch.
    pub fn new() -> Self {
        Self::default()
    }
}

/// `pcd_upsampler.dec.dec0`: `up.{proj, proj_skip}.{0: Linear, 1: LN}` and `block{i}`
/// (PTv3 blocks, LayerNorm eps 1e-6).
#[derive(Clone, Debug)]
pub struct PointUpsampler {
    config: PointUpsamplerConfig,
    proj: (Linear, LayerNorm),
    proj_skip: (Linear, LayerNorm),
    blocks: alloc::vec::Vec<PtBlock>,
}

fn input(input: &'static str, problem: alloc::string::String) -> ForwardError {
    ForwardError::Input { input, problem }
}

impl PointUpsampler {
    /// Loads the upsampler under `path` (`feat_encoder.pcd_upsampler`).
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"config"`) for an inconsistent config.
    pub fn load(
        path: &WeightPath<'_>,
        config: &PointUpsamplerConfig,
    ) -> Result<Self, ForwardError> {
        let c = config;
        if [
            c.backbone_channels,
            c.fused_channels,
            c.channels,
            c.order_rows,
            c.patch_size,
        ]
        .contains(&0)
        {
            return Err(input(
                "config",
                format!("point upsampler sizes must be positive: {c:?}"),
            ));
        }
        let dec = path.at("dec").at("dec0");
        let up = dec.at("up");
        let pair = |name: &str, c_in: usize| {
            let p = up.at(name);
            (
                Linear::load(&p.at(0), c_in, c.channels, true),
                LayerNorm::load(&p.at(1), c.channels, FUSION_EPS),
            )
        };
        let blocks = (0..c.depth)
            .map(|i| {
                PtBlock::load(
                    &dec.at(format!("block{i}")),
                    c.channels,
                    c.heads,
                    c.mlp_hidden,
                    c.qkv_bias,
                    FUSION_EPS,
                )
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            proj: pair("proj", c.fused_channels),
            proj_skip: pair("proj_skip", c.backbone_channels),
            blocks,
            config: config.clone(),
        })
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &PointUpsamplerConfig {
        &self.config
    }

    /// Upsamples the fused tokens `fused (N_last, ENC_EMBED_DIM)` of `cloud`'s last level
    /// onto its parent level; returns the parent's new features `(N_parent, DEC_DIMS[0])`
    /// (their coordinates and offsets are the parent level's). The parent's patches,
    /// neighbour map and position cache are reused, or filled where absent.
    ///
    /// `probe` receives `up.dec.dec0.up` (`skip + up[pooling_inverse]`),
    /// `up.dec.dec0.block{i}` (+ `.cpe`, `.attn`, `.mlp`) and `up.out.feat`.
    ///
    /// # Errors
    /// [`ForwardError`] for a cloud with fewer than two levels, widths or point counts that
    /// disagree, a cached patch size other than this module's.
    pub fn forward(
        &self,
        fused: MatRef<'_>,
        cloud: &mut EncodedCloud,
        scratch: &mut PointUpsamplerScratch,
        par: Par,
        probe: &mut dyn Probe,
    ) -> Result<Mat, ForwardError> {
        let EncodedCloud { levels, positions } = cloud;
        let last = levels
            .len()
            .checked_sub(1)
            .filter(|&l| l >= 1)
            .ok_or_else(|| {
                input(
                    "point cloud",
                    "the upsampler needs at least two levels".into(),
                )
            })?;
        let parent = last - 1;
        let (lower, upper) = levels.split_at_mut(last);
        let child = &upper[0];
        let level = &mut lower[parent];
        TensorError::check_dim("fused tokens", "rows", child.feat.rows(), fused.rows())?;
        let inverse = child.pooling_inverse.as_deref().ok_or_else(|| {
            input(
                "point cloud",
                "the last level has no pooling inverse".into(),
            )
        })?;
        let n = level.feat.rows();
        TensorError::check_dim("pooling inverse", "len", n, inverse.len())?;

        // Serialized unpooling: parent = GELU(LN(proj_skip(parent))) + GELU(LN(proj(g)))[inverse].
        let up = project(&self.proj, fused, par)?;
        let skip = project(&self.proj_skip, level.feat.as_ref(), par)?;
        let mut x = skip.clone();
        for (p, &cluster) in inverse.iter().enumerate() {
            if cluster >= up.rows() {
                return Err(input(
                    "pooling inverse",
                    format!("cluster {cluster} out of range"),
                ));
            }
            for (a, b) in x.row_mut(p).iter_mut().zip(up.row(cluster)) {
                *a += b;
            }
        }
        probe.record("up.dec.dec0.up", x.as_ref());

        let fresh = Patches::new(&level.offsets, self.config.patch_size)?;
        match &level.patches {
            Some(cached) if cached.size() != fresh.size() => {
                return Err(input(
                    "point cloud",
                    format!(
                        "the parent level's cached patch size is {}, the upsampler's {}",
                        cached.size(),
                        fresh.size()
                    ),
                ));
            }
            Some(_) => {}
            None => level.patches = Some(fresh),
        }
        if level.neighbours.is_none() {
            level.neighbours = Some(NeighbourMap::build(
                &level.grid,
                &level.offsets,
                CPE_KERNEL,
            )?);
        }
        let level = &*level;
        let (Some(patches), Some(map)) = (&level.patches, &level.neighbours) else {
            return Err(input("point cloud", "parent level caches missing".into()));
        };
        let rows = level.serialization.rows();
        for (i, block) in self.blocks.iter().enumerate() {
            let r = i % self.config.order_rows;
            let row = rows.get(r).ok_or_else(|| {
                input(
                    "point cloud",
                    format!("no serialization row {r} ({} rows)", rows.len()),
                )
            })?;
            let cached = positions.try_get_or_insert_with(parent, r, || {
                slot_positions(&level.grid, row.order(), patches).map(Positions::Grid)
            })?;
            let rope = block.attention().rope_table(cached, par)?;
            let ctx = BlockContext {
                map,
                row: Serialized {
                    order: row.order(),
                    inverse: row.inverse(),
                },
                patches,
                rope: &rope,
            };
            // Block 0's CPE convolves `skip` only: the reference's sparse tensor was synced
            // to `skip` before `up` was added (§4.6, pitfall 4).
            let cpe_input = (i == 0).then(|| skip.as_ref());
            block.forward(
                x.as_mut(),
                cpe_input,
                &ctx,
                &mut scratch.block,
                par,
                probe,
                &format!("up.dec.dec0.block{i}"),
            )?;
        }
        probe.record("up.out.feat", x.as_ref());
        Ok(x)
    }
}

/// `GELU(LN(Linear(x)))`.
fn project(layers: &(Linear, LayerNorm), x: MatRef<'_>, par: Par) -> Result<Mat, ForwardError> {
    let (linear, norm) = layers;
    TensorError::check_dim("unpooling input", "cols", linear.in_features(), x.cols())?;
    let mut out = Mat::zeros(x.rows(), linear.out_features());
    linear.forward(x, out.as_mut(), par)?;
    norm.forward_inplace(out.as_mut())?;
    gelu_inplace(out.data_mut());
    Ok(out)
}
