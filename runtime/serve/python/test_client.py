"""Checks the Python client against a server running the echo handler
(`unicorrn-serve-testkit server NAME`); run by `runtime/serve/tests/python_client.rs`.

    python test_client.py --service NAME
    python test_client.py --service NAME --expect-server-gone   # the server is killed mid-request
    python test_client.py --service NAME --model    # a model server (testkit model-server): the cache

Every answer is checked row by row against the echo rule (runtime/serve/src/echo.rs):
match coordinate j = query[j mod source_dims] + j + 1, confidence from the byte digests.
"""

import argparse
import array
import math
import struct
import sys

from unicorrn.client import (
    Cloud, Image, Refused, RequestHeader, Section, ServerGone, UnicorrnClient, MAGIC,
    PROTOCOL_VERSION, content_hash,
)


def digest(data) -> int:
    return sum(memoryview(data).cast("B")) % 2**32


def confidence(source: bytes, target: bytes) -> float:
    return float((digest(source) * 31 + digest(target)) % 2**20)


def check_rows(rows, queries, source_dims, target_dims, conf, what):
    assert len(rows) == len(queries), f"{what}: {len(rows)} rows for {len(queries)} queries"
    for i, (query, match, c) in enumerate(rows):
        want = queries[i]
        assert len(query) == source_dims and len(match) == target_dims, what
        assert all(math.isclose(a, b) for a, b in zip(query, want)), f"{what} row {i}: {query} != {want}"
        expected = [want[j % source_dims] + j + 1 for j in range(target_dims)]
        assert all(math.isclose(a, b) for a, b in zip(match, expected)), f"{what} row {i}: {match} != {expected}"
        assert c == conf, f"{what} row {i}: confidence {c} != {conf}"


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--service", required=True)
    parser.add_argument("--expect-server-gone", action="store_true")
    parser.add_argument("--model", action="store_true")
    args = parser.parse_args()
    client = UnicorrnClient(args.service)
    if args.expect_server_gone:
        return expect_server_gone(client)
    if args.model:
        return check_cache(client)
    checks = 0

    # The content hash agrees with the Rust one (runtime/protocol/src/hash.rs's test values).
    assert content_hash(Image(4, 3, bytes(range(36)))) == 0xD44F0F33AB529DBE
    points = struct.pack("<6f", 0.5, -1.0, 2.0, 3.25, 0.0, 1e-3)
    assert content_hash(Cloud(points)) == 0x3393432E9A5DBE35
    checks += 1

    # img2pcd with explicit pixel queries (a keyframe against a local map).
    w, h = 40, 30
    rgb = bytes((i * 7 + 3) % 256 for i in range(w * h * 3))
    cloud = array.array("f", [float(i % 17) - 8.0 for i in range(3 * 200)])
    queries = [(1.0, 2.0), (39.0, 29.0), (20.5, 10.25)]
    rows = client.locate(Image(w, h, rgb), Cloud(cloud), queries=[c for q in queries for c in q])
    check_rows(rows, queries, 2, 3, confidence(rgb, cloud.tobytes()), "locate")
    checks += 1

    # pcd2pcd on a grid: every 50th source point is a query.
    target = array.array("f", [0.5 * i for i in range(3 * 120)])
    rows = client.register(Cloud(cloud), Cloud(target), grid_step=50)
    grid = [tuple(cloud[3 * p:3 * p + 3]) for p in range(0, 200, 50)]
    check_rows(rows, grid, 3, 3, confidence(cloud.tobytes(), target.tobytes()), "register")
    checks += 1

    # img2img: two frames, grid of 10 px -> 4 x 3 queries.
    rgb2 = bytes(reversed(rgb))
    rows = client.match_images(Image(w, h, rgb), Image(w, h, rgb2), grid_step=10)
    grid = [(float(x), float(y)) for y in range(0, 30, 10) for x in range(0, 40, 10)]
    check_rows(rows, grid, 2, 2, confidence(rgb, rgb2), "match_images")
    checks += 1

    # Hostile requests get their own error codes, and the server keeps answering.
    def refused(edit, sections_edit=None):
        header = RequestHeader()
        header.magic, header.version, header.request_id = MAGIC, PROTOCOL_VERSION, 77
        header.direction, header.query_mode, header.query_count = 3, 0, 1
        header.source_point_count = header.target_point_count = 2
        points = struct.pack("6f", 1, 2, 3, 4, 5, 6)
        query = struct.pack("3f", 0, 0, 0)
        header.source_points, header.target_points, header.queries = (
            Section(0, 24), Section(64, 24), Section(128, 12))
        sections = [(0, points), (64, points), (128, query)]
        edit(header)
        if sections_edit:
            sections = sections_edit(sections)
        try:
            client.request_raw(header, 140, sections, 5.0)
        except Refused as e:
            return e
        raise AssertionError("a hostile request was answered with rows")

    e = refused(lambda h: setattr(h, "version", 9))
    assert (e.status, e.code, e.detail) == ("invalid", "unsupported_version", 9), e
    e = refused(lambda h: setattr(h, "target_point_count", 10**8))
    assert (e.code, e.field) == ("too_many_points", "target_points"), e
    e = refused(lambda h: setattr(h, "queries", Section(126, 12)))
    assert (e.code, e.field) == ("section_misaligned", "queries"), e
    nan = struct.pack("3f", float("nan"), 0, 0)
    e = refused(lambda h: None, lambda s: [s[0], (64, nan + s[1][1][12:]), s[2]])
    assert (e.code, e.field, e.detail) == ("non_finite_point", "target_points", 0), e
    inf = struct.pack("3f", 0, 0, float("inf"))
    e = refused(lambda h: None, lambda s: [s[0], s[1], (128, inf)])
    assert (e.code, e.field, e.detail) == ("non_finite_query", "queries", 2), e
    checks += 5

    rows = client.locate(Image(w, h, rgb), Cloud(cloud), queries=[1.0, 2.0])
    check_rows(rows, [(1.0, 2.0)], 2, 3, confidence(rgb, cloud.tobytes()), "after hostile")
    checks += 1

    # Tagged sides (version 2): the tag block passes the server's checks and the rows are
    # the same; the echo server keeps no cache, so both sides are reported untagged.
    rows = client.locate(Image(w, h, rgb), Cloud(cloud), queries=[1.0, 2.0], frame_ids=(7, 8))
    check_rows(rows, [(1.0, 2.0)], 2, 3, confidence(rgb, cloud.tobytes()), "tagged")
    assert client.last_cache == ("untagged", "untagged"), client.last_cache
    checks += 1
    print(f"python client: {checks} checks passed")
    return 0


def check_cache(client) -> int:
    """Against a model server: a tagged pair misses, then hits, with the same rows; a frame
    id reused for other content misses again."""
    w, h = 160, 120
    a = bytes((i * 37) % 251 for i in range(w * h * 3))
    b = bytes((i * 11 + 5) % 253 for i in range(w * h * 3))
    plain = client.match_images(Image(w, h, a), Image(w, h, b), grid_step=32, seed=5)
    assert client.last_cache == ("untagged", "untagged"), client.last_cache
    first = client.match_images(Image(w, h, a), Image(w, h, b), grid_step=32, seed=5,
                                frame_ids=(1, 2))
    assert client.last_cache == ("miss", "miss"), client.last_cache
    again = client.match_images(Image(w, h, a), Image(w, h, b), grid_step=32, seed=5,
                                frame_ids=(1, 2))
    assert client.last_cache == ("hit", "hit"), client.last_cache
    bits = lambda rows: [struct.pack("<f", v) for row in rows for part in row[:2]
                         for v in part] + [struct.pack("<f", row[2]) for row in rows]
    assert bits(first) == bits(plain) and bits(again) == bits(plain), "cached rows differ"
    client.match_images(Image(w, h, b), Image(w, h, b), grid_step=32, seed=5, frame_ids=(1, 2))
    assert client.last_cache == ("miss", "hit"), client.last_cache
    print("python client: cache checks passed")
    return 0


def expect_server_gone(client) -> int:
    """One request to a server that is killed while it holds it (the test's gate): the client
    must say `ServerGone`, well before its 60 s timeout."""
    cloud = array.array("f", [float(i) for i in range(30)])
    try:
        client.register(Cloud(cloud), Cloud(cloud), grid_step=3, timeout=60.0)
    except ServerGone as e:
        print(f"server gone reported: {e}")
        return 0
    raise AssertionError("a killed server's request was answered")


if __name__ == "__main__":
    sys.exit(main())
