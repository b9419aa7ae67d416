//! Poses as Python dicts with the keys and meanings of the CLI's JSON (`runtime/cli/src/report.rs`):
//! `rotation` (3×3), `translation` (3,), `matrix` (4×4, float64), `inliers` (int64 indices
//! into the matches), `num_inliers`, `iterations`, `meaning`; a relative pose adds
//! `essential` and `in_front`. A pose that could not be estimated is `{"error": message}`,
//! as in the JSON.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use unicorrn_geometry::{RansacEstimate, RelativePose, RigidTransform};
use unicorrn_pipeline::PipelineError;

use crate::arrays::{indices, table};

/// What a request's pose came to, made without the GIL and turned into a dict with it.
pub(crate) enum PoseOutcome {
    /// A rigid transform, with what it means (`"target from source: …"`).
    Rigid(
        &'static str,
        Result<RansacEstimate<RigidTransform>, PipelineError>,
    ),
    /// A relative pose of two cameras.
    Relative(Result<RansacEstimate<RelativePose>, PipelineError>),
}

/// What a camera-in-cloud pose means (the CLI's `locate` JSON).
pub(crate) const CAMERA_FROM_CLOUD: &str = "camera from cloud: x_cam = R X + t";
/// What a registration's transform means (the CLI's `register` JSON).
pub(crate) const TARGET_FROM_SOURCE: &str = "target from source: x_tgt = R x_src + t";
/// What a relative pose means (the CLI's `match` JSON).
pub(crate) const CAMERA2_FROM_CAMERA1: &str =
    "camera 2 from camera 1: x2 = R x1 + t, |t| = 1 (scale is unobservable)";
/// What a PnP pose means (`unicorrn.geometry.pnp`).
pub(crate) const CAMERA_FROM_WORLD: &str = "camera from world: x_cam = R X + t";

fn finite_transform(t: &RigidTransform) -> bool {
    t.rotation.is_finite() && t.translation.is_finite()
}

/// The transform's keys into `dict`.
fn put_transform(dict: &Bound<'_, PyDict>, t: &RigidTransform) -> PyResult<()> {
    let py = dict.py();
    dict.set_item("rotation", table(py, &t.rotation_rows())?)?;
    dict.set_item(
        "translation",
        numpy::PyArray1::from_slice(py, &t.translation.to_array()),
    )?;
    dict.set_item("matrix", table(py, &t.to_matrix4())?)?;
    Ok(())
}

/// A RANSAC estimate of a rigid transform as a dict.
pub(crate) fn rigid_dict<'py>(
    py: Python<'py>,
    meaning: &str,
    estimate: &RansacEstimate<RigidTransform>,
) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    put_transform(&dict, &estimate.model)?;
    dict.set_item("meaning", meaning)?;
    dict.set_item("inliers", indices(py, &estimate.inliers)?)?;
    dict.set_item("num_inliers", estimate.inliers.len())?;
    dict.set_item("iterations", estimate.iterations)?;
    Ok(dict)
}

/// A RANSAC estimate of a relative pose as a dict: the rigid keys plus `essential` (3×3,
/// row-major) and `in_front`.
pub(crate) fn relative_dict<'py>(
    py: Python<'py>,
    estimate: &RansacEstimate<RelativePose>,
) -> PyResult<Bound<'py, PyDict>> {
    let rigid = RansacEstimate {
        model: estimate.model.pose,
        inliers: estimate.inliers.clone(),
        iterations: estimate.iterations,
    };
    let dict = rigid_dict(py, CAMERA2_FROM_CAMERA1, &rigid)?;
    let essential = estimate.model.essential.transpose().to_cols_array_2d();
    dict.set_item("essential", table(py, &essential)?)?;
    dict.set_item("in_front", estimate.model.in_front)?;
    Ok(dict)
}

fn error_dict<'py>(py: Python<'py>, message: String) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("error", message)?;
    Ok(dict)
}

impl PoseOutcome {
    /// The dict, or `{"error": …}` when the estimate failed or is not finite (the CLI's
    /// `pose_or_error`).
    pub(crate) fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        const NOT_FINITE: &str = "the estimated pose is NaN or infinite";
        match self {
            Self::Rigid(meaning, Ok(e)) if finite_transform(&e.model) => rigid_dict(py, meaning, e),
            Self::Relative(Ok(e))
                if finite_transform(&e.model.pose) && e.model.essential.is_finite() =>
            {
                relative_dict(py, e)
            }
            Self::Rigid(_, Ok(_)) | Self::Relative(Ok(_)) => error_dict(py, NOT_FINITE.to_owned()),
            Self::Rigid(_, Err(e)) | Self::Relative(Err(e)) => error_dict(py, e.to_string()),
        }
    }
}
