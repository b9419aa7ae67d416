//! The decoder's error: the kernel errors it passes on, plus its own input checks.

use alloc::string::String;
use core::fmt;

use unicorrn_abspe::AbsPeError;
use unicorrn_attention::AttentionError;
use unicorrn_knn::KnnError;
use unicorrn_tensor::TensorError;

/// The matching decoder refused its weights, config or inputs.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum MatchingError {
    /// A dense op (Linear, LayerNorm, RoPE, grid sampling) refused a shape or value.
    Tensor(TensorError),
    /// The Gaussian attention refused its arguments.
    Attention(AttentionError),
    /// A position embedding could not be built or applied.
    PosEncoding(AbsPeError),
    /// The 3D descriptor sampling refused its arguments.
    Knn(KnnError),
    /// A config field is unusable.
    Config {
        /// The official field name.
        field: &'static str,
        /// What it must satisfy.
        problem: &'static str,
    },
    /// An input does not fit the decoder.
    Input {
        /// Which input (`"queries"`, `"memory positions"`, …).
        input: &'static str,
        /// What is wrong with it.
        problem: String,
    },
}

impl fmt::Display for MatchingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Tensor(e) => e.fmt(f),
            Self::Attention(e) => e.fmt(f),
            Self::PosEncoding(e) => e.fmt(f),
            Self::Knn(e) => e.fmt(f),
            Self::Config { field, problem } => write!(f, "config field `{field}`: {problem}"),
            Self::Input { input, problem } => write!(f, "input `{input}`: {problem}"),
        }
    }
}

impl core::error::Error for MatchingError {}

impl From<TensorError> for MatchingError {
    fn from(e: TensorError) -> Self {
        Self::Tensor(e)
    }
}

impl From<AttentionError> for MatchingError {
    fn from(e: AttentionError) -> Self {
        Self::Attention(e)
    }
}

impl From<AbsPeError> for MatchingError {
    fn from(e: AbsPeError) -> Self {
        Self::PosEncoding(e)
    }
}

impl From<KnnError> for MatchingError {
    fn from(e: KnnError) -> Self {
        Self::Knn(e)
    }
}
