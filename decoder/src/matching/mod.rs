//! The dual-stream matching decoder (`QueryMatchingDecoder`, spec §6).
//!
//! Each query starts from its descriptor sampled in the source features (bilinear in the
//! image grid, Gaussian kNN in the cloud). Every block runs one Gaussian-kernel attention
//! over the memory whose weights pool three value streams: the memory's appearance (updates
//! the query stream), its position embedding (updates the hidden position stream) and its
//! raw coordinates (recorded only). By default the position stream is computed from pooled
//! coordinates instead of the `R`-wide embedding, which is equal since the embedding is
//! affine ([`PositionStream`]). From layer 1 on, queries and keys are rotated by RoPE at
//! the query's decoded position and the memory positions. The final hidden state decodes to
//! the correspondence through the target modality's invertible position embedding.
//!
//! * [`config`](MatchingConfig): the `DECODER.*` shape and the run-time [`RunOptions`].
//! * [`inputs`](Source): what each side hands over ([`Source`], [`Memory`]), and with the
//!   queries, what one call decodes ([`DecoderInputs`]).
//! * `sample`: the starting descriptors. `block`: one dual-stream block.
//! * [`QueryDecoder`]: loading, the chunked driver, the output heads.

mod block;
mod config;
mod decoder;
mod error;
mod inputs;
mod sample;

pub(crate) use config::GM_WIDTH;
pub use config::{MatchingConfig, PositionStream, RunOptions};
pub use decoder::{DecoderScratch, Matches, QueryDecoder, corr_to_pixels};
pub use error::MatchingError;
pub use inputs::{DecoderInputs, Memory, Modality, Source};
/// The distance form of the 3D descriptor sampling ([`RunOptions::knn_distance`]).
pub use unicorrn_knn::Distance;
