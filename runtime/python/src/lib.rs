//! The `unicorrn` Python package's native module, `unicorrn._native`: the model
//! (`model.rs`: `Model.load`, `match`, `locate`, `register`), its results (`result.rs`:
//! `Matches`), the pose solvers (`geometry.rs`: `rigid`, `pnp`, `essential`) and file readers
//! (`read_image`, `read_cloud`), on numpy arrays. The pure-Python parts (`unicorrn/`,
//! `geometry.py`, the shared-memory `client.py`, the stubs) are in `python/`.
//!
//! * Inputs are checked in `arrays.rs` (dtype, shape, NaN, emptiness: `ValueError` naming the
//!   argument); every request is one `unicorrn_pipeline::Request` with the CLI's defaults, so
//!   the answers equal the CLI's JSON.
//! * Requests run on a worker thread while the caller waits without the GIL (`wait.rs`):
//!   threads run requests side by side, and Ctrl-C interrupts a wait.
//! * Errors become Python exceptions carrying our messages (`errors.rs`); nothing panics
//!   across the boundary (pyo3 turns a panic into `PanicException`, and the worker's is a
//!   `RuntimeError`).
#![forbid(unsafe_code)]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a runtime crate"
)]

mod arrays;
mod errors;
mod geometry;
mod model;
mod pose;
mod result;
mod wait;

use std::path::PathBuf;

use numpy::ndarray::Array3;
use numpy::{PyArray2, PyArray3};
use pyo3::prelude::*;

use crate::errors::{not_found, runtime_error, value_error};

/// Reads a PNG or JPEG file into an ``(H, W, 3)`` uint8 RGB array, as the CLI reads it.
///
/// Raises:
///     FileNotFoundError: no such file.
///     ValueError: not a PNG or JPEG, truncated, or too large.
#[pyfunction]
fn read_image(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyArray3<u8>>> {
    if !path.exists() {
        return Err(not_found(format!("image {}: no such file", path.display())));
    }
    let image = py
        .detach(|| {
            let bytes = unicorrn_model::read_file_sniffed(
                &path,
                "image",
                unicorrn_model::MAX_IMAGE_FILE_BYTES,
                &|_| Ok(()),
            )
            .map_err(|e| e.to_string())?;
            unicorrn_model::decode_image(&bytes)
                .map_err(|e| format!("image {}: {e}", path.display()))
        })
        .map_err(value_error)?;
    let array = Array3::from_shape_vec((image.height, image.width, 3), image.data)
        .map_err(|e| runtime_error(format!("the decoded image: {e}")))?;
    Ok(PyArray3::from_owned_array(py, array))
}

/// Reads a point cloud file (PLY, PCD, NPY ``(N, 3)`` or XYZ text) into an ``(N, 3)``
/// float64 array, as the CLI reads it.
///
/// Raises:
///     FileNotFoundError: no such file.
///     ValueError: malformed or too large.
#[pyfunction]
fn read_cloud(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyArray2<f64>>> {
    if !path.exists() {
        return Err(not_found(format!(
            "point cloud {}: no such file",
            path.display()
        )));
    }
    let points = py
        .detach(|| unicorrn_model::read_cloud_file(&path))
        .map_err(|e| value_error(format!("point cloud {}: {e}", path.display())))?;
    arrays::table(py, &points)
}

/// The native module.
#[pymodule]
fn _native(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add("__version__", env!("CARGO_PKG_VERSION"))?;
    module.add_class::<model::Model>()?;
    module.add_class::<result::Matches>()?;
    module.add_function(wrap_pyfunction!(read_image, module)?)?;
    module.add_function(wrap_pyfunction!(read_cloud, module)?)?;
    module.add_function(wrap_pyfunction!(geometry::rigid, module)?)?;
    module.add_function(wrap_pyfunction!(geometry::pnp, module)?)?;
    module.add_function(wrap_pyfunction!(geometry::essential, module)?)?;
    Ok(())
}
