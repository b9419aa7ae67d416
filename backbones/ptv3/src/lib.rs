//! The Point Transformer v3 encoder of UniCorrn, on CPU, with the official weights and
//! conventions (spec §3).
//!
//! * [`PointBatch`]: coordinates, grid coordinates, per-cloud offsets and features, checked
//!   once ([`PointBatchError`] names what is wrong).
//! * [`NeighbourMap`] and [`SparseConv3d`]: spconv 2.x's submanifold convolution (KRSC
//!   weights, centred kernel, bias added), tap by tap as gather → GEMM → scatter. The map is
//!   built once per level and kernel and shared; duplicate voxels follow spconv-CPU's rule
//!   (documented on [`NeighbourMap`]).
//! * [`Patches`], [`SerializedAttention`]: the official patch size `K = min(n_min, patch)`,
//!   pad/unpad, RoPE 3D on the level's integer grid coordinates, softmax attention per patch
//!   and head.
//! * [`PtBlock`] (CPE + attention + MLP, pre-norm, eps as a parameter), [`SerializedPooling`]
//!   (stride 2), [`PtEncoder`] (stem + stages) → [`EncodedCloud`] (every [`Level`] and the
//!   [`PositionCache`]).
//! * [`PtConfig`]: the hyper-parameters; [`PtConfig::large`] and [`large_stage2_shapes`]: the
//!   released LARGE encoder.
//! * [`OrderSchedule`]: which curve each serialization row follows at each level.
//!
//! # Order selection
//! The reference shuffles the four curve rows with `torch.randperm(4)` at every level (level
//! 0 only if `SHUFFLE_ORDERS`; every pooling always), even in eval mode, so its output is
//! random whenever a level has more points than a patch. Ours is deterministic by design:
//! [`OrderSchedule::Seeded`] draws reproducible permutations from a seed (same input and
//! seed ⇒ the same output, bit for bit), and [`OrderSchedule::Explicit`] takes the exact
//! permutations (reference mode: a fixture's `stage{s}.randperm`).
//!
//! # Caches as values
//! The reference caches `pad`/`unpad` and the RoPE positions `pos_{row}` in its Point dict,
//! filled by the first module that needs them. Here they are fields of the returned
//! [`Level`]s and the [`PositionCache`] (first writer wins); the fusion encoder and the
//! upsampler read them from there.
//!
//! # Differences from the reference, all within the parity tolerance
//! * Serialization orders are stable sorts: tied codes (duplicate voxels) may come out
//!   swapped relative to torch's non-stable `argsort`; the tied points share a voxel and
//!   (in practice) a patch, so only summation order changes.
//! * Pooled coordinates are summed in ascending point order (≤ 1 ulp from the reference).
//!
//! # Features
//! * `std` (default): the kernels' threaded and faer paths. Without it the crate is
//!   `no_std` + `alloc` and computes the same up to rounding.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod attention;
mod batch;
mod block;
mod cache;
mod config;
mod conv;
mod encoder;
mod neighbours;
mod patches;
mod pooling;
mod schedule;

pub use attention::{PatchAttentionBuffers, Serialized, SerializedAttention, slot_positions};
pub use batch::{MAX_GRID_COORDINATE, MIN_POINTS_PER_CLOUD, PointBatch, PointBatchError};
pub use block::{BlockContext, BlockScratch, CPE_KERNEL, ENCODER_EPS, PtBlock};
pub use cache::{PositionCache, Positions};
pub use config::{BATCH_NORM_EPS, DownNorm, PtConfig, large_stage2_shapes};
pub use conv::{ConvScratch, ConvSpec, SparseConv3d};
pub use encoder::{EncodedCloud, Level, PtEncoder, PtScratch, STEM_KERNEL};
pub use neighbours::{MAX_KERNEL, NeighbourMap, Tap};
pub use patches::Patches;
pub use pooling::{Pooled, SerializedPooling};
pub use schedule::{IDENTITY, OrderSchedule, ROWS, RowPermutation};
// What `PointBatchError::Offsets` carries, so that a caller needs no other crate to match it.
pub use unicorrn_serialize::OffsetsError;
