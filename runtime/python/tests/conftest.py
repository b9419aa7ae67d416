"""Shared fixtures: the tiny fixture model (the weights the CLI's tests use), the sample
assets, and the `unicorrn` binary the answers are compared with.

Environment:
    UNICORRN_BIN          the `unicorrn` binary (`cargo build -p unicorrn-cli`); required.
    UNICORRN_FIXTURE_DIR  the tiny fixtures (default: ../shared/fixtures/tiny next to the
                          repository).
"""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

import unicorrn

REPO = pathlib.Path(__file__).resolve().parents[3]
ASSETS = REPO / "tests" / "assets"


def fixture_dir() -> pathlib.Path:
    return pathlib.Path(
        os.environ.get("UNICORRN_FIXTURE_DIR", REPO.parent / "shared" / "fixtures" / "tiny")
    )


@pytest.fixture(scope="session")
def weights() -> pathlib.Path:
    path = fixture_dir() / "weights.safetensors"
    assert path.is_file(), f"the tiny fixture weights are not at {path} (set UNICORRN_FIXTURE_DIR)"
    return path


@pytest.fixture(scope="session")
def model(weights) -> "unicorrn.Model":
    return unicorrn.Model.load(weights=weights, preset="tiny", threads=1)


@pytest.fixture(scope="session")
def unicorrn_bin() -> str:
    path = os.environ.get("UNICORRN_BIN")
    assert path and os.access(path, os.X_OK), (
        "set UNICORRN_BIN to the `unicorrn` binary (cargo build -p unicorrn-cli), "
        f"not {path!r}"
    )
    return path


@pytest.fixture(scope="session")
def cli(unicorrn_bin, weights):
    """Runs `unicorrn --threads 1 --quiet COMMAND ARGS --preset tiny --weights W` and returns
    its JSON."""

    def run(command, *args):
        argv = [unicorrn_bin, "--threads", "1", "--quiet", command, *map(str, args),
                "--preset", "tiny", "--weights", str(weights)]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"{argv}: {done.stderr}"
        return json.loads(done.stdout)

    return run


@pytest.fixture(scope="session")
def images():
    return (unicorrn.read_image(ASSETS / "image_a.jpg"),
            unicorrn.read_image(ASSETS / "image_b.jpg"))


@pytest.fixture(scope="session")
def clouds():
    pair = ASSETS / "modelnet_pair"
    return unicorrn.read_cloud(pair / "src.ply"), unicorrn.read_cloud(pair / "tgt.ply")


def assert_equal_to_json(result, doc):
    """Every match row and the pose of `result` equal the CLI's JSON document `doc`."""
    rows = doc["matches"]
    assert len(result) == doc["num_matches"] == len(rows)
    # An empty answer would make the comparison vacuous.
    assert len(rows) > 0, "no matches to compare"
    dim = {"pixels": 2, "points": 3}
    assert result.query_space == doc["query_space"]
    assert result.match_space == doc["match_space"]
    assert result.direction == doc["direction"]
    np.testing.assert_array_equal(result.index, [r["index"] for r in rows])
    np.testing.assert_array_equal(result.queries, np.array([r["query"] for r in rows]))
    np.testing.assert_array_equal(result.matches, np.array([r["match"] for r in rows]))
    assert result.queries.shape == (len(rows), dim[result.query_space])
    assert result.matches.shape == (len(rows), dim[result.match_space])
    # The JSON writes each f32 confidence as its shortest decimal.
    np.testing.assert_array_equal(
        result.confidence, np.array([r["confidence"] for r in rows], dtype=np.float32))
    if "pose" in doc:
        assert_pose_equal(result.pose, doc["pose"])
    else:
        assert result.pose is None


def assert_pose_equal(pose, expected):
    assert pose is not None
    assert set(pose) == set(expected), (sorted(pose), sorted(expected))
    for key, value in expected.items():
        if isinstance(value, (list, float, int)) and not isinstance(value, bool):
            np.testing.assert_array_equal(np.asarray(pose[key]), np.asarray(value), err_msg=key)
        else:
            assert pose[key] == value, key
