use core::fmt;

use unicorrn_tensor::TensorError;

/// Why a singular value decomposition or pseudo-inverse could not be computed.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum SvdError {
    /// The matrix has no rows or no columns.
    Empty,
    /// The buffer does not hold `rows * cols` elements.
    Length {
        /// Elements the shape needs.
        expected: usize,
        /// Elements the buffer holds.
        actual: usize,
    },
    /// `rows * cols` overflows `usize`.
    Overflow,
    /// An element is NaN or infinite.
    NonFinite {
        /// Row-major index of the first such element.
        index: usize,
    },
    /// The cutoff `rcond` is negative or not finite.
    InvalidRcond {
        /// The value given.
        rcond: f64,
    },
    /// The Jacobi rotations did not converge.
    NoConvergence {
        /// Sweeps performed.
        sweeps: usize,
    },
}

impl fmt::Display for SvdError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => write!(f, "cannot decompose an empty matrix"),
            Self::Length { expected, actual } => write!(
                f,
                "matrix shape needs {expected} elements but the buffer holds {actual}"
            ),
            Self::Overflow => write!(f, "matrix element count overflows"),
            Self::NonFinite { index } => write!(f, "matrix element {index} is not finite"),
            Self::InvalidRcond { rcond } => {
                write!(f, "rcond must be finite and non-negative, got {rcond}")
            }
            Self::NoConvergence { sweeps } => {
                write!(f, "Jacobi SVD did not converge in {sweeps} sweeps")
            }
        }
    }
}

impl core::error::Error for SvdError {}

/// Why a position encoding could not be built or applied.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum AbsPeError {
    /// A shape mismatch, an empty weight or a non-finite value, naming the tensor
    /// (`"weight"`, `"bias"`, `"coords"`, `"codes"`, `"output"`).
    Tensor(TensorError),
    /// The pseudo-inverse of the weight could not be computed.
    Svd(SvdError),
}

impl From<TensorError> for AbsPeError {
    fn from(e: TensorError) -> Self {
        Self::Tensor(e)
    }
}

impl From<SvdError> for AbsPeError {
    fn from(e: SvdError) -> Self {
        Self::Svd(e)
    }
}

impl fmt::Display for AbsPeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Tensor(e) => e.fmt(f),
            Self::Svd(e) => write!(f, "position-encoding weight: {e}"),
        }
    }
}

impl core::error::Error for AbsPeError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Tensor(e) => Some(e),
            Self::Svd(e) => Some(e),
        }
    }
}
