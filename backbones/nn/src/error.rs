use core::fmt;

use unicorrn_attention::AttentionError;
use unicorrn_tensor::TensorError;

/// A forward pass refused its inputs. The inner error names the tensor.
#[derive(Clone, Debug, PartialEq)]
pub enum ForwardError {
    /// A dense op (Linear, LayerNorm, RoPE, …) refused a shape or a value.
    Tensor(TensorError),
    /// An attention kernel refused its arguments.
    Attention(AttentionError),
    /// A module-level input check failed.
    Input {
        /// Which input (`"image"`, `"queries"`, …).
        input: &'static str,
        /// What is wrong with it.
        problem: alloc::string::String,
    },
}

impl fmt::Display for ForwardError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Tensor(e) => e.fmt(f),
            Self::Attention(e) => e.fmt(f),
            Self::Input { input, problem } => write!(f, "input `{input}`: {problem}"),
        }
    }
}

impl core::error::Error for ForwardError {}

impl From<TensorError> for ForwardError {
    fn from(e: TensorError) -> Self {
        Self::Tensor(e)
    }
}

impl From<AttentionError> for ForwardError {
    fn from(e: AttentionError) -> Self {
        Self::Attention(e)
    }
}
