use core::fmt;

use unicorrn_tensor::TensorError;

/// Why a kNN search or pooling call was rejected.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum KnnError {
    /// A shape mismatch, naming the tensor (`"points"`, `"queries"`, `"features"`,
    /// `"output"`, `"indices"`, `"distances"`).
    Tensor(TensorError),
    /// The point set is empty: there is nothing to pool from.
    NoPoints,
    /// More points than a `u32` index can address.
    TooManyPoints {
        /// Points given.
        count: usize,
    },
    /// `k` must be at least 1.
    ZeroK,
    /// `σ` must be finite and non-zero, with `2σ²` neither zero nor infinite in f32.
    InvalidSigma {
        /// The value given.
        sigma: f32,
    },
    /// A coordinate is NaN, infinite, or so large (`|x| > 1e18`) that squared distances
    /// would overflow f32.
    InvalidCoordinate {
        /// `"points"` or `"queries"`.
        tensor: &'static str,
        /// Row of the offending point or query.
        row: usize,
    },
}

impl From<TensorError> for KnnError {
    fn from(e: TensorError) -> Self {
        Self::Tensor(e)
    }
}

impl fmt::Display for KnnError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Tensor(e) => e.fmt(f),
            Self::NoPoints => write!(f, "the point set is empty"),
            Self::TooManyPoints { count } => {
                write!(f, "{count} points exceed the u32 index range")
            }
            Self::ZeroK => write!(f, "k must be at least 1"),
            Self::InvalidSigma { sigma } => {
                write!(
                    f,
                    "sigma must be finite and non-zero (2σ² representable), got {sigma}"
                )
            }
            Self::InvalidCoordinate { tensor, row } => write!(
                f,
                "tensor `{tensor}`: row {row} has a coordinate that is not finite or exceeds 1e18"
            ),
        }
    }
}

impl core::error::Error for KnnError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Tensor(e) => Some(e),
            _ => None,
        }
    }
}
