"""The pose solvers recover seeded synthetic poses, with outliers, and mark the outliers."""

import numpy as np
import pytest

from unicorrn import geometry


def rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def angle_deg(r1, r2):
    cos = (np.trace(r1.T @ r2) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_rigid_recovers_the_transform_and_its_outliers(seed):
    rng = np.random.default_rng(seed)
    r, t = rotation(rng), rng.normal(size=3)
    src = rng.uniform(-1, 1, size=(200, 3))
    tgt = src @ r.T + t
    outliers = rng.choice(200, size=40, replace=False)
    tgt[outliers] += rng.uniform(0.5, 2.0, size=(40, 3))
    pose = geometry.rigid(src, tgt, threshold=0.01, seed=seed)
    assert angle_deg(pose["rotation"], r) < 1e-6
    np.testing.assert_allclose(pose["translation"], t, atol=1e-9)
    m = pose["matrix"]
    assert m.shape == (4, 4) and m.dtype == np.float64
    np.testing.assert_allclose(m[:3, :3], pose["rotation"])
    np.testing.assert_allclose(m[3], [0, 0, 0, 1])
    assert set(pose["inliers"].tolist()) == set(range(200)) - set(outliers.tolist())
    assert pose["num_inliers"] == 160
    assert pose["meaning"].startswith("target from source")
    # float32 inputs work too.
    pose32 = geometry.rigid(src.astype(np.float32), tgt.astype(np.float32), 0.01, seed=seed)
    assert angle_deg(pose32["rotation"], r) < 1e-3


def project(k, r, t, world):
    cam = world @ r.T + t
    return np.stack([k[0] * cam[:, 0] / cam[:, 2] + k[2], k[1] * cam[:, 1] / cam[:, 2] + k[3]], 1)


@pytest.mark.parametrize("seed", [4, 5])
def test_pnp_recovers_the_camera_pose(seed):
    rng = np.random.default_rng(seed)
    k = (520.0, 515.0, 320.0, 240.0)
    r, t = rotation(rng), np.array([0.1, -0.2, 0.3])
    world = rng.uniform(-1, 1, size=(150, 3))
    # Points in front of the camera: move them to z ≈ 4 in the camera frame.
    world = (world + np.array([0, 0, 4.0]) - t) @ r
    pixels = project(k, r, t, world)
    pixels[:30] += rng.uniform(30, 60, size=(30, 2))
    pose = geometry.pnp(pixels, world, k, threshold=2.0, seed=seed)
    assert angle_deg(pose["rotation"], r) < 1e-4
    np.testing.assert_allclose(pose["translation"], t, atol=1e-5)
    assert set(pose["inliers"].tolist()) == set(range(30, 150))
    kmat = np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]])
    same = geometry.pnp(pixels, world, kmat, threshold=2.0, seed=seed)
    np.testing.assert_array_equal(same["rotation"], pose["rotation"])


@pytest.mark.parametrize("seed", [6, 7])
def test_essential_recovers_the_relative_pose(seed):
    rng = np.random.default_rng(seed)
    k = (500.0, 500.0, 320.0, 240.0)
    # A small rotation and a sideways baseline, as two frames of one camera.
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(8.0)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r = np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross
    t = np.array([1.0, 0.1, 0.05])
    t /= np.linalg.norm(t)
    world = rng.uniform([-2, -2, 4], [2, 2, 8], size=(200, 3))
    p1 = project(k, np.eye(3), np.zeros(3), world)
    p2 = project(k, r, t, world)
    p2[:40] += rng.uniform(20, 40, size=(40, 2))
    pose = geometry.essential(p1, p2, k, threshold=1.0, seed=seed)
    assert angle_deg(pose["rotation"], r) < 0.01
    np.testing.assert_allclose(pose["translation"], t, atol=1e-4)
    assert pose["essential"].shape == (3, 3)
    assert set(pose["inliers"].tolist()) == set(range(40, 200))


def test_solvers_refuse_bad_input():
    pts = np.zeros((10, 3))
    with pytest.raises(ValueError, match="src"):
        geometry.rigid(pts[:, :2], pts, 0.1)
    with pytest.raises(ValueError, match="threshold"):
        geometry.rigid(np.random.default_rng(0).normal(size=(10, 3)), pts, -1.0)
    bad = np.ones((10, 3))
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="point 3"):
        geometry.rigid(bad, pts, 0.1)
    with pytest.raises(ValueError, match="intrinsics"):
        geometry.pnp(np.zeros((10, 2)), pts, (1.0, 2.0), 1.0)
