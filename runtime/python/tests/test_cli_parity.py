"""The package's answers equal the CLI's JSON, match for match and pose for pose, with the
tiny fixture weights."""

import subprocess

import numpy as np
import pytest

from conftest import ASSETS, assert_equal_to_json

A, B = ASSETS / "image_a.jpg", ASSETS / "image_b.jpg"
SRC, TGT = ASSETS / "modelnet_pair" / "src.ply", ASSETS / "modelnet_pair" / "tgt.ply"
K = (500.0, 500.0, 320.0, 240.0)


def test_match_grid_with_relative_pose(model, cli, images):
    doc = cli("match", A, B, "--grid-step", 48, "--intrinsics", "500,500,320,240")
    result = model.match(*images, grid_step=48, intrinsics=K)
    assert len(result) > 0
    assert_equal_to_json(result, doc)
    assert "rotation" in result.pose or "error" in result.pose


def test_match_queries_cycle_and_min_confidence(model, cli, images, tmp_path):
    queries = np.array([[10.5, 20.25], [100.0, 200.0], [320.0, 240.0], [600.0, 30.0]])
    path = tmp_path / "queries.npy"
    np.save(path, queries)
    doc = cli("match", A, B, "--queries", path, "--min-confidence", -100)
    assert_equal_to_json(model.match(*images, queries=queries, min_confidence=-100.0), doc)
    # The tiny model's random weights rarely come back within the official 1 px.
    doc = cli("match", A, B, "--mode", "cycle", "--grid-step", 64, "--cycle-radius", 200)
    assert_equal_to_json(model.match(*images, mode="cycle", grid_step=64, cycle_radius=200.0), doc)


def test_match_integer_queries_are_the_official_int32_ones(model, cli, images, tmp_path):
    queries = np.array([[10, 20], [100, 200], [321, 239]], dtype=np.int64)
    path = tmp_path / "queries.txt"
    path.write_text("".join(f"{x},{y}\n" for x, y in queries))
    doc = cli("match", A, B, "--queries", path)
    assert_equal_to_json(model.match(*images, queries=queries), doc)
    assert_equal_to_json(model.match(*images, queries=queries.astype(np.int32)), doc)


def test_match_bgr_input_is_the_rgb_answer(model, images):
    a, b = images
    rgb = model.match(a, b, grid_step=96)
    bgr = model.match(a[..., ::-1].copy(), b[..., ::-1], grid_step=96, color="bgr")
    np.testing.assert_array_equal(rgb.matches, bgr.matches)
    np.testing.assert_array_equal(rgb.confidence, bgr.confidence)


def test_locate_both_ways_with_camera_pose(model, cli, images, clouds):
    image, cloud = images[0], clouds[0]
    doc = cli("locate", A, SRC, "--grid-step", 64, "--intrinsics", "500,500,320,240")
    result = model.locate(image, cloud, grid_step=64, intrinsics=K)
    assert_equal_to_json(result, doc)
    doc = cli("locate", A, SRC, "--reverse", "--max-queries", 300)
    assert_equal_to_json(model.locate(image, cloud, reverse=True, max_queries=300), doc)


def test_register_with_transform(model, cli, clouds):
    # The tiny model's random weights rarely come back within the official 0.02 (1.5 keeps 162 of 400).
    doc = cli("register", SRC, TGT, "--max-queries", 400, "--cycle-radius", 1.5)
    result = model.register(*clouds, max_queries=400, cycle_radius=1.5)
    assert_equal_to_json(result, doc)
    assert result.pose["matrix"].shape == (4, 4) and result.pose["matrix"].dtype == np.float64
    doc = cli("register", SRC, TGT, "--max-queries", 200, "--no-cycle", "--seed", 3)
    assert_equal_to_json(model.register(*clouds, max_queries=200, cycle=False, seed=3), doc)


def test_float32_clouds_give_the_float64_answer_of_f32_values(model, clouds):
    src, tgt = (c.astype(np.float32) for c in clouds)
    narrow = model.register(src, tgt, max_queries=200)
    wide = model.register(src.astype(np.float64), tgt.astype(np.float64), max_queries=200)
    np.testing.assert_array_equal(narrow.matches, wide.matches)
    np.testing.assert_array_equal(narrow.confidence, wide.confidence)


def test_repr_says_what_it_holds(model, images):
    result = model.match(*images, grid_step=128)
    assert repr(result).startswith(f"Matches(img2img, {len(result)} matches, queries: pixels")
    assert "tiny" in repr(model)


def test_coarse_to_fine_refuses_as_the_cli_does(model, unicorrn_bin, weights, images):
    # The tiny model's random coarse matches leave no crop pair to refine: both refuse, with
    # the same message.
    done = subprocess.run(
        [unicorrn_bin, "--threads", "1", "--quiet", "match", str(A), str(B), "--mode",
         "coarse-to-fine", "--grid-step", "64", "--preset", "tiny", "--weights", str(weights)],
        capture_output=True, text=True, timeout=600)
    assert done.returncode == 1, done.stderr
    with pytest.raises(RuntimeError) as error:
        model.match(*images, mode="coarse-to-fine", grid_step=64)
    assert str(error.value) in done.stderr, (str(error.value), done.stderr)
    assert "no crop pair" in str(error.value)
