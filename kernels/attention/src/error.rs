//! What can be wrong with the arguments of an attention call.

use core::fmt;

use unicorrn_bf16_gemm::Bf16Error;
use unicorrn_tensor::TensorError;

/// Which argument of an attention call an error is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Operand {
    /// The queries `q`.
    Query,
    /// The keys `k`.
    Key,
    /// Value stream `i` (0-based, the index into `values`; [`sdpa`](crate::sdpa)'s `v` is
    /// stream 0).
    Value(usize),
    /// The output of value stream `i` (0-based; [`sdpa`](crate::sdpa)'s `out` is stream 0).
    Output(usize),
}

impl fmt::Display for Operand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Query => f.write_str("query"),
            Self::Key => f.write_str("key"),
            Self::Value(i) => write!(f, "value stream {i}"),
            Self::Output(i) => write!(f, "output stream {i}"),
        }
    }
}

/// Why an attention call was refused. Every variant names the offending argument.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum AttentionError {
    /// `heads` is zero.
    NoHeads,
    /// `q` and `k` have no columns, so a head has no dimensions.
    ZeroHeadDim,
    /// A width is not a multiple of the number of heads.
    NotDivisible {
        /// The tensor whose columns are split into heads.
        operand: Operand,
        /// Its number of columns.
        cols: usize,
        /// The number of heads.
        heads: usize,
    },
    /// A dimension disagrees with the one another argument fixes.
    Dim {
        /// The tensor with the wrong dimension.
        operand: Operand,
        /// `"rows"` or `"cols"`.
        dim: &'static str,
        /// The size the other arguments require.
        expected: usize,
        /// The size it has.
        actual: usize,
    },
    /// There are no keys: a softmax over nothing has no value.
    NoKeys,
    /// A prepared memory met a scratch that has since been prepared for other keys and
    /// values (or never was): prepare it again with that scratch.
    StaleMemory,
    /// `values` and `outputs` hold different numbers of streams.
    StreamCount {
        /// Number of value streams.
        values: usize,
        /// Number of output streams.
        outputs: usize,
    },
    /// The Gaussian divisor `D` or the SDPA scale is out of range.
    Parameter {
        /// `"divisor"` or `"scale"`.
        name: &'static str,
        /// The value given.
        value: f32,
        /// What it must satisfy.
        requirement: &'static str,
    },
    /// A block size of [`AttentionScratch`](crate::AttentionScratch) is zero.
    ZeroBlock {
        /// `"query_block"` or `"key_block"`.
        which: &'static str,
    },
    /// An input element is NaN or infinite.
    NonFinite {
        /// The tensor holding it.
        operand: Operand,
        /// Its row.
        row: usize,
        /// Its column.
        col: usize,
    },
    /// An input is finite but so large that the logits or the weighted sums could overflow
    /// (see [`MAX_ROW_SQUARED_NORM`](crate::MAX_ROW_SQUARED_NORM)).
    TooLarge {
        /// The tensor.
        operand: Operand,
        /// The offending row.
        row: usize,
        /// `"squared norm"` (queries, keys) or `"element magnitude"` (values).
        what: &'static str,
        /// The bound it exceeds.
        limit: f32,
    },
    /// A view could not be formed. Validation rules this out; the variant exists so the
    /// kernel can propagate instead of panicking.
    Tensor(TensorError),
    /// The bf16 products refused: the backend asked for cannot run on this CPU (checked
    /// before any work), or a block could not be formed (ruled out by validation).
    Bf16(Bf16Error),
}

impl From<Bf16Error> for AttentionError {
    fn from(e: Bf16Error) -> Self {
        Self::Bf16(e)
    }
}

impl From<TensorError> for AttentionError {
    fn from(e: TensorError) -> Self {
        Self::Tensor(e)
    }
}

impl fmt::Display for AttentionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoHeads => f.write_str("attention needs at least one head"),
            Self::ZeroHeadDim => f.write_str("query: no columns, so the head dim is zero"),
            Self::NotDivisible {
                operand,
                cols,
                heads,
            } => write!(
                f,
                "{operand}: {cols} columns cannot be split into {heads} heads"
            ),
            Self::Dim {
                operand,
                dim,
                expected,
                actual,
            } => write!(f, "{operand}: {dim} is {actual}, expected {expected}"),
            Self::NoKeys => f.write_str("key: no keys, so the softmax is over nothing"),
            Self::StaleMemory => f.write_str(
                "prepared memory: the scratch now holds other keys and values; prepare the \
                 memory again with this scratch",
            ),
            Self::StreamCount { values, outputs } => {
                write!(f, "{values} value streams but {outputs} output streams")
            }
            Self::Parameter {
                name,
                value,
                requirement,
            } => write!(f, "parameter `{name}` is {value}, must be {requirement}"),
            Self::ZeroBlock { which } => write!(f, "attention scratch: `{which}` is zero"),
            Self::NonFinite { operand, row, col } => {
                write!(f, "{operand}: element ({row}, {col}) is not finite")
            }
            Self::TooLarge {
                operand,
                row,
                what,
                limit,
            } => write!(f, "{operand}: row {row} has a {what} above {limit:e}"),
            Self::Tensor(e) => write!(f, "attention: {e}"),
            Self::Bf16(e) => write!(f, "attention in bf16: {e}"),
        }
    }
}

impl core::error::Error for AttentionError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Tensor(e) => Some(e),
            Self::Bf16(e) => Some(e),
            _ => None,
        }
    }
}
