"""UniCorrn on numpy arrays: image↔image, image↔point cloud and point cloud↔point cloud
correspondences from one model, on the CPU, with no torch.

    import numpy as np, unicorrn
    model = unicorrn.Model.load()                      # the CLI's cache (`unicorrn download`)
    a, b = unicorrn.read_image("a.jpg"), unicorrn.read_image("b.jpg")   # (H, W, 3) uint8 RGB
    result = model.match(a, b, min_confidence=3.8, intrinsics=(500.0, 500.0, 320.0, 240.0))
    result.queries, result.matches, result.confidence   # pixels of A, pixels of B, logits
    result.pose["rotation"], result.pose["translation"] # camera 2 from camera 1

Conventions (the CLI's JSON's): pixels are ``(x, y)``, x to the right and y down, the
image's top-left corner at ``(0, 0)`` and the first pixel's centre at ``(0.5, 0.5)``; a pose
is ``x_target = R x_source + t`` (``matrix`` its 4×4). ``register``'s ``pose["matrix"]`` is
Open3D's source→target ``transformation`` (4×4 float64); ``locate``'s pose is OpenCV's
``solvePnP`` camera-from-world ``R`` (``cv2.Rodrigues``) and ``tvec``.

Submodules: :mod:`unicorrn.geometry` (the pose solvers, no model), :mod:`unicorrn.client`
(the shared-memory client of ``unicorrn serve``; needs ``iceoryx2``).

The released weights are CC BY-NC-SA 4.0 (non-commercial); this package is MIT OR
Apache-2.0.
"""

__all__ = ["Model", "Matches", "read_image", "read_cloud", "__version__"]

_NATIVE = frozenset(__all__)
_SUBMODULES = frozenset(["geometry", "client"])


def __getattr__(name):
    # The native module is imported on first use, so that `unicorrn.client` (pure Python)
    # imports without it, e.g. from a source checkout; submodules load on first access.
    if name in _NATIVE:
        from . import _native

        return getattr(_native, name)
    if name in _SUBMODULES:
        import importlib

        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'unicorrn' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _NATIVE | _SUBMODULES)
