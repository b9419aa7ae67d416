"""Bad inputs raise the right exceptions, with messages naming the argument."""

import subprocess

import numpy as np
import pytest

import unicorrn


@pytest.fixture()
def image():
    return np.zeros((48, 64, 3), dtype=np.uint8)


@pytest.fixture()
def cloud():
    return np.random.default_rng(0).normal(size=(300, 3)).astype(np.float32)


def test_wrong_dtype(model, image, cloud):
    with pytest.raises(ValueError, match=r"img_a: expected .*uint8.*float32"):
        model.match(image.astype(np.float32), image)
    with pytest.raises(ValueError, match=r"points: expected .*float32 or float64.*int64"):
        model.locate(image, cloud.astype(np.int64))
    with pytest.raises(ValueError, match="queries"):
        model.match(image, image, queries=np.zeros((3, 2), dtype=np.complex64))
    with pytest.raises(ValueError, match="img_b"):
        model.match(image, [[1, 2, 3]])


def test_wrong_shape(model, image, cloud):
    with pytest.raises(ValueError, match=r"img_a: .*shape \(H, W, 3\).*\(48, 64\)"):
        model.match(image[..., 0], image)
    with pytest.raises(ValueError, match=r"img_b: .*\(48, 64, 4\)"):
        model.match(image, np.zeros((48, 64, 4), dtype=np.uint8))
    with pytest.raises(ValueError, match=r"queries: expected .*\(N, 2\)"):
        model.match(image, image, queries=np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"tgt: expected .*\(N, 3\)"):
        model.register(cloud, cloud[:, :2])


def test_nan(model, image, cloud):
    bad = cloud.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match="src: point 7 is NaN"):
        model.register(bad, cloud)
    queries = np.array([[1.0, 2.0], [np.inf, 3.0]])
    with pytest.raises(ValueError, match="queries: row 1 is NaN or infinite"):
        model.match(image, image, queries=queries)


def test_empty_cloud_and_empty_queries(model, image, cloud):
    with pytest.raises(ValueError, match="tgt: the cloud is empty"):
        model.register(cloud, np.zeros((0, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="points: the cloud is empty"):
        model.locate(image, np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r"queries: the array is empty \(0 rows\)"):
        model.match(image, image, queries=np.zeros((0, 2)))
    with pytest.raises(ValueError, match=r"queries: the array is empty \(0 rows\)"):
        model.match(image, image, queries=np.zeros((0, 2), dtype=np.int32))


def test_the_pipeline_s_own_refusals_are_value_errors(model, image):
    with pytest.raises(ValueError, match=r"queries: query 0 at \(1000, 5\) lies outside the 64×48"):
        model.match(image, image, queries=np.array([[1000.0, 5.0]]))


def test_bad_options(model, image, cloud):
    with pytest.raises(ValueError, match="mode"):
        model.match(image, image, mode="fine")
    with pytest.raises(ValueError, match="color"):
        model.match(image, image, color="hsv")
    with pytest.raises(ValueError, match="grid_step must be at least 1"):
        model.match(image, image, grid_step=0)
    with pytest.raises(ValueError, match="threshold"):
        model.register(cloud, cloud, threshold=float("nan"))
    with pytest.raises(ValueError, match="not both"):
        model.match(image, image, queries=np.zeros((1, 2)), grid_step=8)


def test_missing_files_and_an_empty_cache(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="no such file"):
        unicorrn.Model.load(weights=tmp_path / "absent.safetensors", preset="tiny")
    with pytest.raises(FileNotFoundError, match="absent.jpg"):
        unicorrn.read_image(tmp_path / "absent.jpg")
    monkeypatch.setenv("UNICORRN_CACHE_DIR", str(tmp_path))
    with pytest.raises(FileNotFoundError) as error:
        unicorrn.Model.load(preset="tiny")
    # The CLI's message, word for word (runtime/model/src/cache.rs).
    assert str(error.value) == (
        f"no weights given and none cached in `{tmp_path}`: run `unicorrn download` "
        "(600 M parameters, at least 2.4 GB; CC BY-NC-SA 4.0) or pass --weights FILE"
    )
    with pytest.raises(ValueError, match="unknown preset"):
        unicorrn.Model.load(weights=__file__, preset="huge")
    with pytest.raises(ValueError, match="precision"):
        unicorrn.Model.load(weights=__file__, preset="tiny", precision="f16")


def test_the_empty_cache_message_equals_the_cli_s(unicorrn_bin, tmp_path, monkeypatch):
    monkeypatch.setenv("UNICORRN_CACHE_DIR", str(tmp_path))
    done = subprocess.run([unicorrn_bin, "info", "--preset", "tiny"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stderr
    with pytest.raises(FileNotFoundError) as error:
        unicorrn.Model.load(preset="tiny")
    assert str(error.value) in done.stderr, (str(error.value), done.stderr)
