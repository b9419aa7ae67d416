//! Our errors as Python exceptions, with our messages: `ValueError` for input the caller
//! can fix, `FileNotFoundError` for a missing file, `RuntimeError` for the rest.

use pyo3::PyErr;
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use unicorrn_geometry::GeometryError;
use unicorrn_pipeline::PipelineError;

/// A `ValueError` with `message`.
pub(crate) fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// A `RuntimeError` with `message`.
pub(crate) fn runtime_error(message: impl Into<String>) -> PyErr {
    PyRuntimeError::new_err(message.into())
}

/// A `FileNotFoundError` with `message`.
pub(crate) fn not_found(message: impl Into<String>) -> PyErr {
    PyFileNotFoundError::new_err(message.into())
}

/// A pipeline's refusal: `ValueError` when it is about the inputs (a side that cannot be
/// prepared, queries, a mode the direction does not take), `RuntimeError` otherwise. A
/// refusal of the queries names the argument, as the CLI names the query file.
pub(crate) fn pipeline_error(error: &PipelineError) -> PyErr {
    if error.is_about_queries() {
        return value_error(format!("queries: {error}"));
    }
    let about_input = matches!(
        error,
        PipelineError::Input { .. }
            | PipelineError::Preprocess(_)
            | PipelineError::Side { .. }
            | PipelineError::Image(_)
    );
    if about_input {
        value_error(error.to_string())
    } else {
        runtime_error(error.to_string())
    }
}

/// A pose solver's refusal: `ValueError` for inputs it cannot take (lengths, NaN, too few
/// correspondences, a parameter out of range), `RuntimeError` for degenerate geometry.
pub(crate) fn geometry_error(error: &GeometryError) -> PyErr {
    match error {
        GeometryError::LengthMismatch { .. }
        | GeometryError::NonFinite { .. }
        | GeometryError::InvalidParameter { .. }
        | GeometryError::TooFewCorrespondences { .. } => value_error(error.to_string()),
        _ => runtime_error(error.to_string()),
    }
}
