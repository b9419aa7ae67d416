//! The encoder: stem, then per stage an optional pooling and its blocks (spec §3.5, §3.7).

use alloc::format;
use alloc::vec::Vec;

use unicorrn_nn::{ForwardError, Probe, WeightPath};
use unicorrn_serialize::{CURVES, Serialization, SerializeError, serialize};
use unicorrn_tensor::{Mat, Par, gelu_inplace};

use crate::attention::{Serialized, slot_positions};
use crate::block::{BlockContext, BlockScratch, CPE_KERNEL, ENCODER_EPS};
use crate::conv::ConvScratch;
use crate::pooling::Norm;
use crate::schedule::RowPermutation;
use crate::{
    ConvSpec, NeighbourMap, OrderSchedule, Patches, PointBatch, PositionCache, Positions, PtBlock,
    PtConfig, SerializedPooling, SparseConv3d,
};

/// Kernel side of the stem convolution.
pub const STEM_KERNEL: usize = 5;

/// The PTv3 encoder (`pcd_encoder`): `embedding.stem` (SubMConv3d k5 without bias →
/// LayerNorm → GELU), then stage 0's blocks, then for every later stage a
/// [`SerializedPooling`] (`enc.enc{s}.down`) and its blocks (`enc.enc{s}.block{i}`).
#[derive(Clone, Debug)]
pub struct PtEncoder {
    config: PtConfig,
    stem_conv: SparseConv3d,
    stem_norm: Norm,
    stages: Vec<Stage>,
}

#[derive(Clone, Debug)]
struct Stage {
    down: Option<SerializedPooling>,
    blocks: Vec<PtBlock>,
}

/// Working memory of [`PtEncoder::forward`] (grows, reused across calls).
#[derive(Debug, Default)]
pub struct PtScratch {
    block: BlockScratch,
    conv: ConvScratch,
}

impl PtScratch {
    /// Empty scratch.
    pub fn new() -> Self {
        Self::default()
    }
}

/// One level of the encoded batch (the official Point of that level after its blocks).
#[derive(Clone, Debug)]
pub struct Level {
    /// `(N_s, C_s)` features after the level's last block.
    pub feat: Mat,
    /// Point coordinates (level 0: the input; later: means of the members).
    pub coord: Vec<[f32; 3]>,
    /// Integer grid coordinates of this level (`>> 1` per pooling).
    pub grid: Vec<[i32; 3]>,
    /// Cumulative cloud ends.
    pub offsets: Vec<usize>,
    /// Codes, orders and inverses per row, rows in their shuffled order.
    pub serialization: Serialization,
    /// The row permutation drawn at this level.
    pub permutation: RowPermutation,
    /// `pooling_inverse`: the point of this level each point of the previous level went to
    /// (`None` at level 0). The upsampler unpools with it.
    pub pooling_inverse: Option<Vec<usize>>,
    /// The level's `pad`/`unpad`/`cu_seqlens`, if one of its attentions ran (first writer).
    pub patches: Option<Patches>,
    /// The level's kernel-3 neighbour map, if one of its blocks ran.
    pub neighbours: Option<NeighbourMap>,
}

impl Level {
    /// Bytes of everything it holds: features, coordinates, serialization, pooling map,
    /// patches and neighbour map.
    pub fn heap_bytes(&self) -> usize {
        size_of_val(self.feat.data())
            + size_of_val(&*self.coord)
            + size_of_val(&*self.grid)
            + size_of_val(&*self.offsets)
            + self.serialization.heap_bytes()
            + self.pooling_inverse.as_deref().map_or(0, size_of_val)
            + self.patches.as_ref().map_or(0, Patches::heap_bytes)
            + self.neighbours.as_ref().map_or(0, NeighbourMap::heap_bytes)
    }

    /// `order_perm`: the index in [`CURVES`] of every row's curve.
    pub fn order_perm(&self) -> [usize; 4] {
        let mut out = [0; 4];
        for (o, curve) in out.iter_mut().zip(self.serialization.curves()) {
            *o = CURVES.iter().position(|&c| c == curve).unwrap_or(0);
        }
        out
    }
}

/// The encoder's result: every level, and the position cache its blocks filled.
#[derive(Clone, Debug)]
pub struct EncodedCloud {
    /// Level 0 (input resolution) to the last level; the last one's `feat` is the output.
    pub levels: Vec<Level>,
    /// `(level, row) → positions` of every block's RoPE, first writer wins. Later modules
    /// (fusion, upsampler) read and extend it.
    pub positions: PositionCache,
}

impl EncodedCloud {
    /// Bytes of every level and the position cache (what keeping it costs).
    pub fn heap_bytes(&self) -> usize {
        self.levels.iter().map(Level::heap_bytes).sum::<usize>() + self.positions.heap_bytes()
    }

    /// The last level (`enc.out`).
    pub fn output(&self) -> Option<&Level> {
        self.levels.last()
    }
}

fn serialize_error(e: SerializeError) -> ForwardError {
    ForwardError::Input {
        input: "points",
        problem: format!("{e}"),
    }
}

impl PtEncoder {
    /// Loads the encoder under `path` (`pcd_encoder`).
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"config"`) for an inconsistent config.
    pub fn load(path: &WeightPath<'_>, config: &PtConfig) -> Result<Self, ForwardError> {
        config.check()?;
        let stem = path.at("embedding").at("stem");
        let c0 = config.channels[0];
        let enc = path.at("enc");
        let mut stages = Vec::with_capacity(config.stages());
        for s in 0..config.stages() {
            let stage = enc.at(format!("enc{s}"));
            let c = config.channels[s];
            let down = (s > 0).then(|| {
                SerializedPooling::load(
                    &stage.at("down"),
                    config.channels[s - 1],
                    c,
                    config.down_norm,
                    ENCODER_EPS,
                )
            });
            let blocks = (0..config.depths[s])
                .map(|i| {
                    PtBlock::load(
                        &stage.at(format!("block{i}")),
                        c,
                        config.heads[s],
                        config.mlp_hidden(s),
                        config.qkv_bias,
                        ENCODER_EPS,
                    )
                })
                .collect::<Result<_, _>>()?;
            stages.push(Stage { down, blocks });
        }
        Ok(Self {
            config: config.clone(),
            // The stem reads the raw coordinates: f32 in every precision.
            stem_conv: SparseConv3d::load_f32(
                &stem.at("conv"),
                ConvSpec {
                    in_channels: config.in_channels,
                    out_channels: c0,
                    kernel: STEM_KERNEL,
                    bias: false,
                },
            ),
            stem_norm: Norm::load(&stem.at("norm"), config.down_norm, c0, ENCODER_EPS),
            stages,
        })
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &PtConfig {
        &self.config
    }

    /// Encodes a batch. `schedule` gives the row permutation of every level. `probe` receives
    /// `embedding.conv`, `embedding`, `enc.enc{s}.down`, `enc.enc{s}.block{i}` (and its
    /// `.cpe`, `.attn`, `.mlp` branches) and `enc.out.feat`.
    ///
    /// # Errors
    /// [`ForwardError`]: input features of the wrong width, an order schedule without an
    /// entry for a level, serialization limits (code bits).
    pub fn forward(
        &self,
        batch: &PointBatch,
        schedule: &OrderSchedule,
        scratch: &mut PtScratch,
        par: Par,
        probe: &mut dyn Probe,
    ) -> Result<EncodedCloud, ForwardError> {
        let shuffle = self.config.shuffle_orders;
        let mut serialization =
            serialize(batch.grid(), batch.offsets(), &CURVES).map_err(serialize_error)?;
        let permutation = schedule.permutation(0, shuffle)?;
        serialization
            .permute_rows(&permutation)
            .map_err(serialize_error)?;

        let stem_map = NeighbourMap::build(batch.grid(), batch.offsets(), STEM_KERNEL)?;
        let mut feat = Mat::zeros(batch.len(), self.config.channels[0]);
        self.stem_conv.forward(
            batch.feat().as_ref(),
            &stem_map,
            feat.as_mut(),
            &mut scratch.conv,
            par,
        )?;
        probe.record("embedding.conv", feat.as_ref());
        self.stem_norm.forward_inplace(feat.as_mut())?;
        gelu_inplace(feat.data_mut());
        probe.record("embedding", feat.as_ref());

        let mut current = Level {
            feat,
            coord: batch.coord().to_vec(),
            grid: batch.grid().to_vec(),
            offsets: batch.offsets().to_vec(),
            serialization,
            permutation,
            pooling_inverse: None,
            patches: None,
            neighbours: None,
        };
        let mut levels = Vec::with_capacity(self.stages.len());
        let mut positions = PositionCache::new();
        for (s, stage) in self.stages.iter().enumerate() {
            if let Some(down) = &stage.down {
                let permutation = schedule.permutation(s, shuffle)?;
                let pooled = down.forward(
                    current.feat.as_ref(),
                    &current.coord,
                    &current.grid,
                    &current.serialization,
                    permutation,
                    par,
                )?;
                if probe.enabled() {
                    probe.record(&format!("enc.enc{s}.down"), pooled.feat.as_ref());
                }
                levels.push(current);
                current = Level {
                    feat: pooled.feat,
                    coord: pooled.coord,
                    grid: pooled.grid,
                    offsets: pooled.offsets,
                    serialization: pooled.serialization,
                    permutation,
                    pooling_inverse: Some(pooled.pooling_inverse),
                    patches: None,
                    neighbours: None,
                };
            }
            if stage.blocks.is_empty() {
                continue;
            }
            let map = NeighbourMap::build(&current.grid, &current.offsets, CPE_KERNEL)?;
            let patches = Patches::new(&current.offsets, self.config.patch_sizes[s])?;
            for (i, block) in stage.blocks.iter().enumerate() {
                let rows = current.serialization.rows();
                let row = rows.get(i % rows.len()).ok_or(ForwardError::Input {
                    input: "serialization",
                    problem: "no rows".into(),
                })?;
                let r = i % rows.len();
                let cached = positions.try_get_or_insert_with(s, r, || {
                    slot_positions(&current.grid, row.order(), &patches).map(Positions::Grid)
                })?;
                let rope = block.attention().rope_table(cached, par)?;
                let ctx = BlockContext {
                    map: &map,
                    row: Serialized {
                        order: row.order(),
                        inverse: row.inverse(),
                    },
                    patches: &patches,
                    rope: &rope,
                };
                block.forward(
                    current.feat.as_mut(),
                    None,
                    &ctx,
                    &mut scratch.block,
                    par,
                    probe,
                    &format!("enc.enc{s}.block{i}"),
                )?;
            }
            current.neighbours = Some(map);
            current.patches = Some(patches);
        }
        probe.record("enc.out.feat", current.feat.as_ref());
        levels.push(current);
        Ok(EncodedCloud { levels, positions })
    }
}
