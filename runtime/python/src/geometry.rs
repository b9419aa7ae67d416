//! `unicorrn.geometry`: the pose solvers on numpy arrays, one for one with the OpenCV and
//! Open3D calls they replace. Each returns a dict with the keys of the CLI's JSON pose.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use unicorrn_geometry::{RansacOptions, essential_ransac, pnp_ransac, rigid_ransac};

use crate::arrays::{float_rows, intrinsics};
use crate::errors::geometry_error;
use crate::pose::{CAMERA_FROM_WORLD, TARGET_FROM_SOURCE, relative_dict, rigid_dict};

fn options(threshold: f64, confidence: f64, max_iterations: usize, seed: u64) -> RansacOptions {
    RansacOptions::new(threshold)
        .with_confidence(confidence)
        .with_max_iterations(max_iterations)
        .with_seed(seed)
}

/// The rigid transform mapping ``src[i]`` onto ``tgt[i]``, by RANSAC over 3-point Kabsch
/// fits (what Open3D's ``registration_ransac_based_on_correspondence`` estimates).
///
/// Args:
///     src, tgt: ``(N, 3)`` float32 / float64 corresponding points, ``N >= 3``.
///     threshold: the inlier distance, in the points' units.
///     confidence: stop once an all-inlier sample was drawn with this probability (0.999).
///     max_iterations: at most this many samples (10 000).
///     seed: seeds the sampler (same inputs and seed, same answer).
///
/// Returns:
///     dict: ``rotation`` (3×3), ``translation`` (3,), ``matrix`` (4×4 float64:
///     ``x_tgt = R x_src + t``, Open3D's ``transformation``), ``inliers`` (int64 indices),
///     ``num_inliers``, ``iterations``, ``meaning``.
///
/// Raises:
///     ValueError: wrong shapes or dtypes, NaN, too few points, a bad parameter.
///     RuntimeError: degenerate points (coincident or collinear).
#[pyfunction]
#[pyo3(signature = (src, tgt, threshold, confidence=0.999, max_iterations=10_000, seed=0))]
pub(crate) fn rigid<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    tgt: &Bound<'py, PyAny>,
    threshold: f64,
    confidence: f64,
    max_iterations: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let src = float_rows::<3>("src", "point", src)?;
    let tgt = float_rows::<3>("tgt", "point", tgt)?;
    let options = options(threshold, confidence, max_iterations, seed);
    let estimate = py
        .detach(|| rigid_ransac(&src, &tgt, &options))
        .map_err(|e| geometry_error(&e))?;
    rigid_dict(py, TARGET_FROM_SOURCE, &estimate)
}

/// The camera pose from pixel ↔ world correspondences, by RANSAC over P3P with a
/// Levenberg–Marquardt refinement (what OpenCV's ``solvePnPRansac`` estimates).
///
/// Args:
///     pixels: ``(N, 2)`` pixels ``(x, y)`` (x right, y down; OpenCV's convention), ``N >= 4``.
///     points: ``(N, 3)`` world points.
///     intrinsics: ``(fx, fy, cx, cy)`` or a 3×3 ``K`` (no distortion).
///     threshold: the inlier reprojection error in pixels (8.0, as ``unicorrn locate``).
///     confidence, max_iterations, seed: as :func:`rigid`.
///
/// Returns:
///     dict: ``rotation``, ``translation`` (``x_cam = R X + t``: OpenCV's
///     ``cv2.Rodrigues(rvec)[0]`` and ``tvec``), ``matrix`` (4×4 camera-from-world),
///     ``inliers``, ``num_inliers``, ``iterations``, ``meaning``.
#[pyfunction]
#[pyo3(signature = (pixels, points, intrinsics, threshold=8.0, confidence=0.999, max_iterations=10_000, seed=0))]
#[expect(clippy::too_many_arguments, reason = "Python keyword arguments")]
pub(crate) fn pnp<'py>(
    py: Python<'py>,
    pixels: &Bound<'py, PyAny>,
    points: &Bound<'py, PyAny>,
    intrinsics: &Bound<'py, PyAny>,
    threshold: f64,
    confidence: f64,
    max_iterations: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let pixels = float_rows::<2>("pixels", "row", pixels)?;
    let points = float_rows::<3>("points", "point", points)?;
    let k = self::intrinsics("intrinsics", intrinsics)?;
    let options = options(threshold, confidence, max_iterations, seed);
    let estimate = py
        .detach(|| pnp_ransac(&pixels, &points, &k, &options))
        .map_err(|e| geometry_error(&e))?;
    rigid_dict(py, CAMERA_FROM_WORLD, &estimate)
}

/// The relative pose of two calibrated cameras from pixel correspondences, by RANSAC over
/// the 5-point essential matrix (what OpenCV's ``findEssentialMat`` + ``recoverPose``
/// estimate).
///
/// Args:
///     pixels1, pixels2: ``(N, 2)`` pixels of cameras 1 and 2, ``N >= 5``.
///     intrinsics: ``(fx, fy, cx, cy)`` or a 3×3 ``K`` of camera 1 (and of camera 2 unless
///         ``intrinsics2`` is given).
///     threshold: the inlier threshold in pixels (1.0, as ``unicorrn match``), converted
///         by the mean focal length as the official benchmark does.
///     intrinsics2: camera 2's, when it differs.
///     confidence, max_iterations, seed: as :func:`rigid`.
///
/// Returns:
///     dict: ``rotation``, ``translation`` (``x2 = R x1 + t``, ``|t| = 1``), ``matrix``,
///     ``essential`` (3×3), ``in_front``, ``inliers``, ``num_inliers``, ``iterations``,
///     ``meaning``.
#[pyfunction]
#[pyo3(signature = (pixels1, pixels2, intrinsics, threshold=1.0, intrinsics2=None, confidence=0.999, max_iterations=10_000, seed=0))]
#[expect(clippy::too_many_arguments, reason = "Python keyword arguments")]
pub(crate) fn essential<'py>(
    py: Python<'py>,
    pixels1: &Bound<'py, PyAny>,
    pixels2: &Bound<'py, PyAny>,
    intrinsics: &Bound<'py, PyAny>,
    threshold: f64,
    intrinsics2: Option<&Bound<'py, PyAny>>,
    confidence: f64,
    max_iterations: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let p1 = float_rows::<2>("pixels1", "row", pixels1)?;
    let p2 = float_rows::<2>("pixels2", "row", pixels2)?;
    let k1 = self::intrinsics("intrinsics", intrinsics)?;
    let k2 = match intrinsics2 {
        Some(k) => self::intrinsics("intrinsics2", k)?,
        None => k1,
    };
    let options = options(threshold, confidence, max_iterations, seed);
    let estimate = py
        .detach(|| essential_ransac(&p1, &p2, &k1, &k2, &options))
        .map_err(|e| geometry_error(&e))?;
    relative_dict(py, &estimate)
}
