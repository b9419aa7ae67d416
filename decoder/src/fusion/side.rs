//! What one side of the fused pair brings to every block: its tokens' rotary tables, and for
//! point tokens the level's serialization, patches and position cache.

use alloc::format;
use alloc::vec::Vec;
use core::ops::Range;

use unicorrn_nn::ForwardError;
use unicorrn_ptv3::{EncodedCloud, Level, Patches, PositionCache, Positions};
use unicorrn_rope::{Rope3d, RopeContinuous2d, RopeTable};
use unicorrn_tensor::{Mat, MatRef, Par, TensorError};

use super::block::FusionBlock;
use super::{FusionConfig, FusionSide, cell_centres};

fn input(input: &'static str, problem: alloc::string::String) -> ForwardError {
    ForwardError::Input { input, problem }
}

/// A side, prepared once per forward.
pub(super) enum Side<'a> {
    Image {
        tokens: MatRef<'a>,
        coord_map: Mat,
        rope: RopeTable,
        segments: Vec<Range<usize>>,
    },
    Points(PointSide<'a>),
}

/// A point side: the encoder's last level and what every block reads of it.
pub(super) struct PointSide<'a> {
    level: &'a Level,
    level_index: usize,
    patches: &'a Patches,
    positions: &'a mut PositionCache,
    rope3d: Rope3d,
    /// RoPE 3D of the float coordinates, one table per cloud, point order.
    cross: Vec<RopeTable>,
    segments: Vec<Range<usize>>,
}

/// A side as one block sees it.
pub(super) struct LayerSide<'a> {
    /// Row range of every image / cloud (in point order, and equally in any curve order:
    /// the cloud id sits in the codes' high bits).
    pub segments: &'a [Range<usize>],
    /// Rotary table of each segment's tokens for cross-attention (point order).
    pub cross: &'a [RopeTable],
    pub kind: LayerKind<'a>,
}

pub(super) enum LayerKind<'a> {
    Image {
        rope: &'a RopeTable,
    },
    Points {
        order: &'a [usize],
        inverse: &'a [usize],
        patches: &'a Patches,
        /// The cached positions of this row (§4.4), one per padded slot.
        self_rope: RopeTable,
        /// RoPE 3D of `coord[order]`, per cloud (pcd2pcd only, §4.4.1).
        cross_sorted: Vec<RopeTable>,
    },
}

impl<'a> Side<'a> {
    pub(super) fn new(
        side: FusionSide<'a>,
        config: &FusionConfig,
        par: Par,
    ) -> Result<Self, ForwardError> {
        let head_dim = config.head_dim();
        match side {
            FusionSide::Image {
                tokens,
                height,
                width,
            } => {
                let n = height.checked_mul(width).ok_or(TensorError::Overflow {
                    tensor: "image grid",
                })?;
                TensorError::check_dim("image tokens", "rows", n, tokens.rows())?;
                if n == 0 {
                    return Err(TensorError::Empty {
                        tensor: "image tokens",
                    }
                    .into());
                }
                let centres = cell_centres(height, width, config.image_patch);
                let rope = RopeContinuous2d::new(head_dim)?.table(&centres, par)?;
                let flat: Vec<f32> = centres.iter().flatten().copied().collect();
                Ok(Self::Image {
                    tokens,
                    coord_map: Mat::from_vec(flat, n, 2)?,
                    rope,
                    segments: core::iter::once(0..n).collect(),
                })
            }
            FusionSide::Points(cloud) => Self::points(cloud, config, par),
        }
    }

    fn points(
        cloud: &'a mut EncodedCloud,
        config: &FusionConfig,
        par: Par,
    ) -> Result<Self, ForwardError> {
        let EncodedCloud { levels, positions } = cloud;
        let level_index = levels
            .len()
            .checked_sub(1)
            .ok_or_else(|| input("point cloud", "no levels".into()))?;
        let level = &mut levels[level_index];
        let n = level.feat.rows();
        if level.coord.len() != n
            || level.serialization.len() != n
            || level.offsets.last() != Some(&n)
        {
            return Err(input(
                "point cloud",
                format!(
                    "last level: {n} features, {} coordinates, {} serialized points, \
                     offsets {:?}",
                    level.coord.len(),
                    level.serialization.len(),
                    level.offsets.last()
                ),
            ));
        }
        // The reference reuses the level's cached pad/unpad (written by the encoder's last
        // stage), computing its own only when none is cached.
        let fresh = Patches::new(&level.offsets, config.patch_size)?;
        match &level.patches {
            Some(cached) if cached.size() != fresh.size() => {
                return Err(input(
                    "point cloud",
                    format!(
                        "the level's cached patch size is {}, the fusion's {} \
                         (POINT_CLOUD_PATCH_SIZE must equal the last ENC_PATCH_SIZE)",
                        cached.size(),
                        fresh.size()
                    ),
                ));
            }
            Some(_) => {}
            None => level.patches = Some(fresh),
        }
        let levels: &'a [Level] = levels;
        let level = &levels[level_index];
        let patches = level
            .patches
            .as_ref()
            .ok_or_else(|| input("point cloud", "no patches".into()))?;
        let segments: Vec<Range<usize>> = level
            .offsets
            .iter()
            .scan(0, |start, &end| {
                let r = *start..end;
                *start = end;
                Some(r)
            })
            .collect();
        let rope3d = Rope3d::new(config.head_dim())?;
        let cross = segments
            .iter()
            .map(|r| rope3d.table(&level.coord[r.clone()], par))
            .collect::<Result<_, _>>()?;
        Ok(Self::Points(PointSide {
            level,
            level_index,
            patches,
            positions,
            rope3d,
            cross,
            segments,
        }))
    }

    pub(super) fn is_points(&self) -> bool {
        matches!(self, Self::Points(_))
    }

    /// The tokens entering the input projection.
    pub(super) fn input(&self) -> MatRef<'_> {
        match self {
            Self::Image { tokens, .. } => *tokens,
            Self::Points(p) => p.level.feat.as_ref(),
        }
    }

    pub(super) fn coord_map(&self) -> Option<&Mat> {
        match self {
            Self::Image { coord_map, .. } => Some(coord_map),
            Self::Points(_) => None,
        }
    }

    fn segments(&self) -> &[Range<usize>] {
        match self {
            Self::Image { segments, .. } => segments,
            Self::Points(p) => &p.segments,
        }
    }

    /// The side as `block` sees it; fills the position cache of the block's row if empty.
    pub(super) fn layer(
        &mut self,
        block: &FusionBlock,
        sorted_cross: bool,
        par: Par,
    ) -> Result<LayerSide<'_>, ForwardError> {
        match self {
            Self::Image { rope, segments, .. } => Ok(LayerSide {
                segments,
                cross: core::slice::from_ref(rope),
                kind: LayerKind::Image { rope },
            }),
            Self::Points(p) => p.layer(block, sorted_cross, par),
        }
    }
}

impl PointSide<'_> {
    /// [`Side::layer`] of a point side.
    fn layer(
        &mut self,
        block: &FusionBlock,
        sorted_cross: bool,
        par: Par,
    ) -> Result<LayerSide<'_>, ForwardError> {
        let level = self.level;
        let rows = level.serialization.rows();
        let row = rows.get(block.row()).ok_or_else(|| {
            input(
                "point cloud",
                format!("no serialization row {} ({} rows)", block.row(), rows.len()),
            )
        })?;
        let (order, inverse) = (row.order(), row.inverse());
        let patches = self.patches;
        let cached =
            self.positions
                .try_get_or_insert_with(self.level_index, block.row(), || {
                    patches
                        .pad()
                        .iter()
                        .map(|&s| order.get(s).and_then(|&p| level.coord.get(p)).copied())
                        .collect::<Option<Vec<_>>>()
                        .map(Positions::Coord)
                        .ok_or_else(|| input("serialized order", "index out of range".into()))
                })?;
        let self_rope = block.serialized().rope_table(cached, par)?;
        let cross_sorted = if sorted_cross {
            self.segments
                .iter()
                .map(|r| {
                    let c = order[r.clone()]
                        .iter()
                        .map(|&p| level.coord.get(p).copied())
                        .collect::<Option<Vec<_>>>()
                        .ok_or_else(|| input("serialized order", "index out of range".into()))?;
                    Ok(self.rope3d.table(&c, par)?)
                })
                .collect::<Result<_, ForwardError>>()?
        } else {
            Vec::new()
        };
        Ok(LayerSide {
            segments: &self.segments,
            cross: &self.cross,
            kind: LayerKind::Points {
                order,
                inverse,
                patches,
                self_rope,
                cross_sorted,
            },
        })
    }
}

/// Image `b` / cloud `b` of one side attends to image / cloud `b` of the other.
pub(super) fn check_pairing(src: &Side<'_>, tgt: &Side<'_>) -> Result<(), ForwardError> {
    let (a, b) = (src.segments().len(), tgt.segments().len());
    if a != b {
        return Err(input(
            "fusion pair",
            format!("the source holds {a} images/clouds, the target {b}"),
        ));
    }
    Ok(())
}
