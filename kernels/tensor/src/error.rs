use core::fmt;

/// What is wrong with the tensors handed to a kernel.
///
/// Every variant names the tensor (by the role it plays in the call, e.g. `"key"`) so that a
/// caller several layers up can tell which input was malformed.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum TensorError {
    /// A buffer is shorter or longer than the shape it is said to have.
    Length {
        /// The tensor's role in the call.
        tensor: &'static str,
        /// Elements the shape needs.
        expected: usize,
        /// Elements the buffer holds.
        actual: usize,
    },
    /// A dimension disagrees with the one another argument fixes.
    Dim {
        /// The tensor's role in the call.
        tensor: &'static str,
        /// Which dimension (`"rows"`, `"cols"`, `"head dim"`, …).
        dim: &'static str,
        /// The size the other arguments require.
        expected: usize,
        /// The size it has.
        actual: usize,
    },
    /// A dimension must be a multiple of some number and is not.
    NotMultiple {
        /// The tensor's role in the call.
        tensor: &'static str,
        /// Which dimension.
        dim: &'static str,
        /// The required divisor.
        of: usize,
        /// The size it has.
        actual: usize,
    },
    /// A tensor that must hold at least one row or column is empty.
    Empty {
        /// The tensor's role in the call.
        tensor: &'static str,
    },
    /// A shape whose element count overflows `usize`.
    Overflow {
        /// The tensor's role in the call.
        tensor: &'static str,
    },
    /// A value that must be finite is NaN or infinite.
    NonFinite {
        /// The tensor's role in the call.
        tensor: &'static str,
        /// Flat index of the first offending element.
        index: usize,
    },
    /// A parameter is outside the range the op accepts.
    Invalid {
        /// The parameter's name.
        param: &'static str,
        /// What it must satisfy.
        requirement: &'static str,
    },
}

impl TensorError {
    /// The same error, attributed to another tensor name. Views are made before their role
    /// is known; kernels rename the error when they find out.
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
            Self::NotMultiple {
                dim, of, actual, ..
            } => Self::NotMultiple {
                tensor: name,
                dim,
                of,
                actual,
            },
            Self::Empty { .. } => Self::Empty { tensor: name },
            Self::Overflow { .. } => Self::Overflow { tensor: name },
            Self::NonFinite { index, .. } => Self::NonFinite {
                tensor: name,
                index,
            },
            other @ Self::Invalid { .. } => other,
        }
    }

    /// Checks that `actual == expected` for dimension `dim` of `tensor`.
    pub fn check_dim(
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

    /// Checks that every value of `values` is finite.
    pub fn check_finite(tensor: &'static str, values: &[f32]) -> Result<(), Self> {
        match values.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(index) => Err(Self::NonFinite { tensor, index }),
        }
    }
}

impl fmt::Display for TensorError {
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
            } => {
                write!(
                    f,
                    "tensor `{tensor}`: {dim} is {actual}, expected {expected}"
                )
            }
            Self::NotMultiple {
                tensor,
                dim,
                of,
                actual,
            } => {
                write!(
                    f,
                    "tensor `{tensor}`: {dim} is {actual}, not a multiple of {of}"
                )
            }
            Self::Empty { tensor } => write!(f, "tensor `{tensor}` is empty"),
            Self::Overflow { tensor } => write!(f, "tensor `{tensor}`: element count overflows"),
            Self::NonFinite { tensor, index } => {
                write!(f, "tensor `{tensor}`: element {index} is not finite")
            }
            Self::Invalid { param, requirement } => {
                write!(f, "parameter `{param}` must be {requirement}")
            }
        }
    }
}

impl core::error::Error for TensorError {}
