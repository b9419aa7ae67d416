//! The layers every UniCorrn network shares, and weights by their official names.
//!
//! * Weights: [`WeightSource`] (a checkpoint), [`Loader`] and [`WeightPath`] (scoped paths that
//!   mirror the official state-dict keys, with a shape check per tensor), [`LoadReport`]
//!   (missing, unused, mis-shaped, mistyped keys — all errors), [`Param`] (an immutable tensor,
//!   zero-copy from a memory map where possible), [`MemoryWeights`] (tensors in memory, and
//!   random weights with any shapes for benchmarks; [`parse_shapes`] reads a shape list).
//! * Layers: [`Linear`], [`LayerNorm`], [`Mlp`], [`SelfAttention`], [`CrossAttention`]
//!   (with caller-owned [`AttentionBuffers`]); errors of a forward pass: [`ForwardError`].
//! * [`Precision`]: f32 (the default, the parity path) or bf16 Linear layers, chosen at load
//!   ([`Loader::bf16`]): the weight is packed once ([`PackedBf16`]) and the f32 tensor
//!   dropped; [`bf16_linear`] is the product (timed by `unicorrn_tensor::counters`).
//! * [`Probe`]: receives named intermediates during a forward pass (parity tests record
//!   them; production passes [`NoProbe`]).
//!
//! Modules are immutable after loading and `Sync`: `forward(&self, …)` takes inputs and
//! scratch, never `&mut self`, so one loaded model serves many requests at once.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod attention;
mod error;
mod layers;
mod memory;
mod param;
mod precision;
mod probe;
mod weights;

pub use attention::{AttentionBuffers, CrossAttention, CrossRope, SelfAttention};
pub use error::ForwardError;
pub use layers::{BatchNorm, LayerNorm, Linear, Mlp, bf16_linear, scratch_mat};
pub use memory::{MemoryWeights, RandomWeights, parse_shapes};
pub use param::{Param, Storage};
pub use precision::{Precision, UnknownPrecision};
pub use probe::{NoProbe, Probe};
/// The bf16 kernel's backend and packed weight, for callers that choose or build them.
pub use unicorrn_bf16_gemm::{Backend as Bf16Backend, PackedBf16, round_to_bf16};
pub use weights::{
    DType, LoadError, LoadKind, LoadReport, Loaded, Loader, Problem, SourceError, WeightPath,
    WeightSource,
};
