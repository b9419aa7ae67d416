use alloc::string::String;
use core::fmt;

use crate::Backend;

/// What is wrong with a call: a malformed argument or a backend this CPU cannot run.
///
/// Tensor variants name the argument by its role (`"x"`, `"weight"`, `"bias"`, `"output"`).
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Bf16Error {
    /// A buffer is shorter or longer than the shape it is said to have.
    Length {
        /// The argument's role in the call.
        tensor: &'static str,
        /// Elements the shape needs.
        expected: usize,
        /// Elements the buffer holds.
        actual: usize,
    },
    /// A dimension disagrees with the one another argument fixes.
    Dim {
        /// The argument's role in the call.
        tensor: &'static str,
        /// Which dimension (`"rows"`, `"cols (in features)"`, …).
        dim: &'static str,
        /// The size the other arguments require.
        expected: usize,
        /// The size it has.
        actual: usize,
    },
    /// A row stride smaller than the row (with more than one row).
    Stride {
        /// The argument's role in the call.
        tensor: &'static str,
        /// The stride given.
        stride: usize,
        /// The number of columns, the least stride allowed.
        cols: usize,
    },
    /// A shape whose element or byte count overflows `usize`.
    Overflow {
        /// The argument's role in the call.
        tensor: &'static str,
    },
    /// A parameter is outside the range the call accepts.
    Invalid {
        /// The parameter's name.
        param: &'static str,
        /// What it must satisfy.
        requirement: &'static str,
    },
    /// The backend asked for cannot run on this CPU (or this build).
    Unsupported {
        /// The backend asked for.
        backend: Backend,
        /// What is missing (a CPU feature, the OS permission, the `std` feature).
        missing: &'static str,
    },
    /// `UNICORRN_BF16_BACKEND` (or a string parsed as a [`Backend`]) names no backend.
    UnknownBackend {
        /// The text given.
        value: String,
    },
}

impl Bf16Error {
    pub(crate) fn check_dim(
        tensor: &'static str,
        dim: &'static str,
        expected: usize,
        actual: usize,
    ) -> Result<(), Self> {
        if expected == actual {
            Ok(())
        } else {
            Err(Self::Dim {
                tensor,
                dim,
                expected,
                actual,
            })
        }
    }

    /// The same error, attributed to another argument. Views are made before their role
    /// is known; the kernel renames the error when it finds out.
    #[must_use]
    pub fn named(self, name: &'static str) -> Self {
        match self {
            Self::Length {
                expected, actual, ..
            } => Self::Length {
                tensor: name,
                expected,
                actual,
            },
            Self::Dim {
                dim,
                expected,
                actual,
                ..
            } => Self::Dim {
                tensor: name,
                dim,
                expected,
                actual,
            },
            Self::Stride { stride, cols, .. } => Self::Stride {
                tensor: name,
                stride,
                cols,
            },
            Self::Overflow { .. } => Self::Overflow { tensor: name },
            other => other,
        }
    }
}

impl fmt::Display for Bf16Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Length {
                tensor,
                expected,
                actual,
            } => write!(
                f,
                "tensor `{tensor}`: its shape needs {expected} elements but the buffer holds {actual}"
            ),
            Self::Dim {
                tensor,
                dim,
                expected,
                actual,
            } => write!(
                f,
                "tensor `{tensor}`: {dim} is {actual}, expected {expected}"
            ),
            Self::Stride {
                tensor,
                stride,
                cols,
            } => write!(
                f,
                "tensor `{tensor}`: row stride {stride} is smaller than its {cols} columns"
            ),
            Self::Overflow { tensor } => {
                write!(f, "tensor `{tensor}`: element count overflows")
            }
            Self::Invalid { param, requirement } => {
                write!(f, "parameter `{param}` must be {requirement}")
            }
            Self::Unsupported { backend, missing } => write!(
                f,
                "bf16 backend `{backend}` cannot run here: {missing} is missing"
            ),
            Self::UnknownBackend { value } => write!(
                f,
                "unknown bf16 backend `{value}` (expected `amx`, `avx512bf16`, `avx2` or `portable`)"
            ),
        }
    }
}

impl core::error::Error for Bf16Error {}
