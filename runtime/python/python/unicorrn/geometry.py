"""The pose solvers on numpy arrays, no model: one call for each OpenCV / Open3D call.

* :func:`rigid` — Open3D's ``registration_ransac_based_on_correspondence``: ``matrix`` is its
  ``transformation`` (source→target, 4×4 float64).
* :func:`pnp` — OpenCV's ``solvePnPRansac`` (no distortion): ``rotation`` is
  ``cv2.Rodrigues(rvec)[0]``, ``translation`` is ``tvec``; ``inliers`` its inlier indices.
* :func:`essential` — OpenCV's ``findEssentialMat`` + ``recoverPose``: ``x2 = R x1 + t``,
  ``|t| = 1``.

Each returns a dict: ``rotation`` (3×3), ``translation`` (3,), ``matrix`` (4×4),
``inliers`` (int64 indices into the inputs), ``num_inliers``, ``iterations`` and
``meaning``; ``essential`` adds ``essential`` (3×3) and ``in_front``. Bad input raises
``ValueError``; degenerate geometry ``RuntimeError``.
"""

from ._native import essential, pnp, rigid

__all__ = ["rigid", "pnp", "essential"]
