//! The one error type of the crate: every variant names the input or parameter at fault.

use core::fmt;

/// Why a geometric estimate could not be made.
///
/// Every public function validates its input and returns one of these instead of panicking;
/// the `&'static str` fields name the argument (`"source"`, `"pixels"`, …).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum GeometryError {
    /// Two inputs that pair up element by element have different lengths.
    LengthMismatch {
        /// Name of the first input.
        left: &'static str,
        /// Its length.
        left_len: usize,
        /// Name of the second input.
        right: &'static str,
        /// Its length.
        right_len: usize,
    },
    /// Fewer correspondences (or points) than the solver's minimal set.
    TooFewCorrespondences {
        /// How many the solver needs at least.
        needed: usize,
        /// How many were given.
        got: usize,
    },
    /// A coordinate, weight or matrix entry is NaN or infinite.
    NonFinite {
        /// Name of the input.
        input: &'static str,
        /// Index of the first offending element.
        index: usize,
    },
    /// All points of an input coincide, so no pose is determined.
    CoincidentPoints {
        /// Name of the input.
        input: &'static str,
    },
    /// The points of an input lie on one line, so a rotation about it is not determined.
    CollinearPoints {
        /// Name of the input.
        input: &'static str,
    },
    /// A parameter is out of its documented range.
    InvalidParameter {
        /// Name of the parameter.
        name: &'static str,
        /// The value given (integers are converted).
        value: f64,
    },
    /// RANSAC found no model supported by at least a minimal set of correspondences.
    NoConsensus {
        /// Hypotheses drawn before giving up.
        iterations: usize,
    },
    /// A solver found no valid solution for this (degenerate) configuration.
    NoSolution {
        /// Name of the solver.
        solver: &'static str,
    },
    /// A matrix decomposition did not converge.
    Decomposition {
        /// Which decomposition.
        what: &'static str,
    },
    /// A coordinate is finite but so large that the arithmetic on it would overflow (the
    /// squared distances of [`crate::normalize_coord`], for instance).
    CoordinateTooLarge {
        /// Name of the input.
        input: &'static str,
        /// Index of the first offending element (a point, for a cloud).
        index: usize,
        /// The offending value.
        value: f64,
        /// The largest magnitude accepted.
        bound: f64,
    },
    /// A grid coordinate does not fit in an `i32`.
    GridOverflow {
        /// Index of the first offending point.
        index: usize,
    },
    /// Intrinsics text (`fx,fy,cx,cy`, [`crate::Intrinsics`]'s `FromStr`) that is not four
    /// comma-separated numbers.
    IntrinsicsText {
        /// How many comma-separated fields it holds.
        fields: usize,
        /// The first of four fields that is not a number (`"fx"`, …), if any.
        not_a_number: Option<&'static str>,
    },
}

impl fmt::Display for GeometryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::LengthMismatch {
                left,
                left_len,
                right,
                right_len,
            } => write!(
                f,
                "`{left}` has {left_len} elements but `{right}` has {right_len}"
            ),
            Self::TooFewCorrespondences { needed, got } => {
                write!(f, "need at least {needed} correspondences, got {got}")
            }
            Self::NonFinite { input, index } => {
                write!(f, "`{input}`[{index}] is NaN or infinite")
            }
            Self::CoincidentPoints { input } => write!(f, "all points of `{input}` coincide"),
            Self::CollinearPoints { input } => write!(f, "the points of `{input}` are collinear"),
            Self::InvalidParameter { name, value } => {
                write!(f, "parameter `{name}` = {value} is out of range")
            }
            Self::NoConsensus { iterations } => write!(
                f,
                "RANSAC found no model with a minimal set of inliers in {iterations} iterations"
            ),
            Self::NoSolution { solver } => write!(f, "{solver}: no valid solution"),
            Self::Decomposition { what } => write!(f, "{what} did not converge"),
            Self::CoordinateTooLarge {
                input,
                index,
                value,
                bound,
            } => write!(
                f,
                "`{input}`[{index}] has a coordinate {value:e}, beyond the bound ±{bound:e}"
            ),
            Self::GridOverflow { index } => {
                write!(f, "grid coordinate of point {index} does not fit in i32")
            }
            Self::IntrinsicsText {
                not_a_number: Some(name),
                ..
            } => write!(f, "`{name}` is not a number: expected fx,fy,cx,cy"),
            Self::IntrinsicsText { fields, .. } => {
                write!(f, "expected four numbers fx,fy,cx,cy, found {fields}")
            }
        }
    }
}

impl core::error::Error for GeometryError {}

/// Shorthand for results of this crate.
pub type Result<T> = core::result::Result<T, GeometryError>;
