"""`unicorrn.client` talks to a running `unicorrn serve` (the tiny weights), and its answer
equals the local model's.

Skipped, saying why, when iceoryx2 is not importable, unless UNICORRN_REQUIRE_PYTHON=1."""

import os
import subprocess
import uuid

import numpy as np
import pytest

try:
    from unicorrn import client
except ImportError as error:
    if os.environ.get("UNICORRN_REQUIRE_PYTHON") == "1":
        raise
    print(f"skipped: {error}")
    pytest.skip(f"unicorrn.client is not importable: {error}", allow_module_level=True)


@pytest.fixture()
def server(unicorrn_bin, weights):
    service = f"unicorrn-pytest-{uuid.uuid4().hex[:12]}"
    process = subprocess.Popen(
        [unicorrn_bin, "--threads", "1", "serve", "--service", service,
         "--preset", "tiny", "--weights", str(weights)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    log = []
    try:
        # The server prints "serving …" once its services exist.
        for line in process.stderr:
            log.append(line)
            if line.startswith("serving "):
                break
        else:
            raise AssertionError(f"the server stopped before serving: {''.join(log)}")
        yield service
    finally:
        process.terminate()
        process.wait(timeout=60)


def test_the_client_gets_the_local_answer_from_a_server(server, model, images, clouds):
    image = images[0]
    cloud = clouds[0].astype(np.float32)
    c = client.UnicorrnClient(server)
    height, width, _ = image.shape
    rows = c.locate(client.Image(width, height, image.tobytes()),
                    client.Cloud(cloud.tobytes()), grid_step=64, timeout=120.0)
    local = model.locate(image, cloud, grid_step=64)
    assert len(rows) == len(local) > 0
    queries = np.array([q for q, _, _ in rows])
    matches = np.array([m for _, m, _ in rows])
    confidence = np.array([conf for _, _, conf in rows], dtype=np.float32)
    # The wire carries f32.
    np.testing.assert_array_equal(queries, local.queries.astype(np.float32))
    np.testing.assert_array_equal(matches, local.matches.astype(np.float32))
    np.testing.assert_array_equal(confidence, local.confidence)
