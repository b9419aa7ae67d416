"""A Python client for `unicorrn serve`, on the `iceoryx2` package from PyPI (0.10):
`pip install "unicorrn[client]"` (or `pip install iceoryx2==0.10.0`).

Everything here follows `runtime/protocol/PROTOCOL.md`: the ctypes structures mirror the
`#[repr(C)]` headers field by field, the payload is written straight into the loaned request
(one `memmove` per section) and the answer is read straight out of the loaned response.

    from unicorrn.client import UnicorrnClient, Image, Cloud
    client = UnicorrnClient("unicorrn")
    rows = client.locate(Image(640, 480, rgb_bytes), Cloud(xyz_float32_bytes),
                         queries=[320.0, 240.0, 10.0, 20.0], timeout=5.0)
    for query, match, confidence in rows: ...
"""

import array
import ctypes
import hashlib
import struct
import time
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple, Union

try:
    import iceoryx2 as iox2
except ImportError as error:  # pragma: no cover - depends on the environment
    raise ImportError(
        "unicorrn.client needs the iceoryx2 package from PyPI: "
        "pip install iceoryx2==0.10.0 (or pip install \"unicorrn[client]\")"
    ) from error

MAGIC = int.from_bytes(b"UCRN", "little")
PROTOCOL_VERSION = 2
SECTION_ALIGN = 64
TAGS_BYTES = 32
FLAG_SOURCE_TAG, FLAG_TARGET_TAG = 4, 8
CACHE_OUTCOMES = {0: "untagged", 1: "hit", 2: "miss", 3: "hash_mismatch", 4: "not_kept"}
DIRECTIONS = {"img2img": 0, "img2pcd": 1, "pcd2img": 2, "pcd2pcd": 3}
STATUS = {0: "ok", 1: "invalid", 2: "busy", 3: "deadline_exceeded", 4: "failed", 5: "shutting_down"}
ERROR_CODES = {
    1: "bad_magic", 2: "unsupported_version", 3: "unknown_direction", 4: "unknown_query_mode",
    5: "reserved_flags", 6: "unsupported_pixel_format", 7: "zero_image_size",
    8: "image_too_large", 9: "unexpected_field", 10: "section_out_of_bounds",
    11: "section_misaligned", 12: "section_length_mismatch", 13: "sections_overlap",
    14: "no_points", 15: "too_many_points", 16: "no_queries", 17: "too_many_queries",
    18: "bad_grid_step", 19: "queries_with_grid", 20: "non_finite_point",
    21: "non_finite_query", 22: "query_outside_image", 23: "payload_too_large",
    24: "model_failed", 25: "response_too_large", 26: "bad_option",
}
FIELDS = {1: "header", 2: "payload", 3: "source_image", 4: "target_image",
          5: "source_points", 6: "target_points", 7: "queries", 8: "response", 9: "tags"}

u32, u64 = ctypes.c_uint32, ctypes.c_uint64


class Section(ctypes.Structure):
    """Where one section lives in the request payload (16 bytes)."""

    _fields_ = [("offset", u64), ("len", u64)]

    @staticmethod
    def type_name() -> str:
        return "UnicorrnSectionV1"


class RequestHeader(ctypes.Structure):
    """The request user header (184 bytes), as in PROTOCOL.md."""

    _fields_ = [
        ("magic", u32), ("version", u32), ("request_id", u64),
        ("direction", u32), ("query_mode", u32), ("flags", u32), ("grid_step", u32),
        ("source_width", u32), ("source_height", u32), ("source_format", u32),
        ("target_width", u32), ("target_height", u32), ("target_format", u32),
        ("source_point_count", u32), ("target_point_count", u32),
        ("query_count", u32), ("deadline_ms", u32),
        ("cycle_radius", ctypes.c_float), ("voxel_size", ctypes.c_float), ("seed", u64),
        ("client_listener_lo", u64), ("client_listener_hi", u64),
        ("source_image", Section), ("target_image", Section),
        ("source_points", Section), ("target_points", Section), ("queries", Section),
    ]

    @staticmethod
    def type_name() -> str:
        return "UnicorrnRequestHeaderV1"


class ResponseHeader(ctypes.Structure):
    """The response user header (72 bytes), as in PROTOCOL.md."""

    _fields_ = [
        ("magic", u32), ("version", u32), ("request_id", u64),
        ("status", u32), ("error_code", u32), ("error_detail", u64), ("error_field", u32),
        ("direction", u32), ("row_count", u32), ("source_dims", u32), ("target_dims", u32),
        ("row_floats", u32), ("queue_us", u64), ("compute_us", u64),
    ]

    @staticmethod
    def type_name() -> str:
        return "UnicorrnResponseHeaderV1"


assert ctypes.sizeof(RequestHeader) == 184 and ctypes.sizeof(ResponseHeader) == 72


@dataclass
class Image:
    """An RGB8 image: `width * height * 3` bytes, row-major, no padding."""

    width: int
    height: int
    rgb: Union[bytes, bytearray, memoryview]


@dataclass
class Cloud:
    """A point cloud: float32 `x, y, z` per point (bytes, or an `array('f')`)."""

    points: Union[bytes, bytearray, memoryview, array.array]

    def count(self) -> int:
        return len(_as_bytes(self.points)) // 12


class Refused(Exception):
    """The server answered with a non-ok status."""

    def __init__(self, header: ResponseHeader):
        self.status = STATUS.get(header.status, str(header.status))
        self.code = ERROR_CODES.get(header.error_code)
        self.field = FIELDS.get(header.error_field)
        self.detail = header.error_detail
        super().__init__(f"{self.status}: {self.code} in {self.field} (value {self.detail})")


class ServerGone(Exception):
    """No server is attached, or it died while the request was pending.

    A killed server cannot remove itself from the service; the client reclaims its dead node
    (`Node.try_cleanup_dead_nodes`, as the Rust client does) before it counts the servers, so a
    SIGKILL is reported within one liveness check (0.1 s), not only after the timeout.
    """


def _as_bytes(data) -> memoryview:
    view = memoryview(data)
    return view.cast("B") if view.format != "B" or view.ndim != 1 else view


def _copy_into(address: int, data) -> None:
    view = _as_bytes(data)
    if len(view) == 0:
        return
    if view.readonly:
        ctypes.memmove(address, bytes(view), len(view))
    else:
        source = (ctypes.c_char * len(view)).from_buffer(view)
        ctypes.memmove(address, source, len(view))


Row = Tuple[Tuple[float, ...], Tuple[float, ...], float]


class UnicorrnClient:
    """A blocking client for one `unicorrn serve --service NAME`."""

    def __init__(self, service: str = "unicorrn"):
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
        name = iox2.ServiceName.new
        self.service = (
            self.node.service_builder(name(service))
            .request_response(iox2.Slice[ctypes.c_uint8], iox2.Slice[ctypes.c_float])
            .request_header(RequestHeader)
            .response_header(ResponseHeader)
            .open()
        )
        self.client = (
            self.service.client_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
            .create()
        )
        wake_server = self.node.service_builder(name(service + "/wake-server")).event().open()
        wake_client = self.node.service_builder(name(service + "/wake-client")).event().open()
        self.notifier = wake_server.notifier_builder().create()
        self.listener = wake_client.listener_builder().create()
        self.next_id = 1
        self.last_cache = ("untagged", "untagged")

    def match_images(self, source: Image, target: Image, **kw) -> List[Row]:
        return self.request(source, target, **kw)

    def locate(self, image: Image, cloud: Cloud, **kw) -> List[Row]:
        return self.request(image, cloud, **kw)

    def register(self, source: Cloud, target: Cloud, **kw) -> List[Row]:
        return self.request(source, target, **kw)

    def request(self, source, target, queries: Optional[Sequence[float]] = None,
                grid_step: int = 0, timeout: float = 10.0, cycle: Optional[float] = None,
                coarse_to_fine: bool = False, voxel_size: float = 0.0,
                seed: int = 0,
                frame_ids: Tuple[Optional[int], Optional[int]] = (None, None)) -> List[Row]:
        """Sends one request and returns its rows `(query, match, confidence)`.

        Give `queries` (flat x, y or x, y, z floats) or a `grid_step`. `cycle` (a radius,
        0 for the official one) and `coarse_to_fine` pick the pipeline mode as the local
        commands do. `frame_ids` (source, target) tags the sides that have one with its
        content hash, so that the server's feature cache skips the backbone of an input it
        has seen under that id; `self.last_cache` then says what it did per side ("hit",
        "miss", ...). Raises `Refused` for a non-ok answer, `ServerGone`, or `TimeoutError`.
        """
        h = RequestHeader()
        h.flags = (1 if cycle is not None else 0) | (2 if coarse_to_fine else 0)
        h.cycle_radius = cycle or 0.0
        h.voxel_size, h.seed = voxel_size, seed
        h.magic, h.version = MAGIC, PROTOCOL_VERSION
        h.request_id = self.next_id
        self.next_id += 1
        source_is_image, target_is_image = isinstance(source, Image), isinstance(target, Image)
        h.direction = {(True, True): 0, (True, False): 1, (False, True): 2, (False, False): 3}[
            (source_is_image, target_is_image)]
        sections = []
        cursor = 0
        if frame_ids != (None, None):
            tags = b""
            for side, frame_id, flag in ((source, frame_ids[0], FLAG_SOURCE_TAG),
                                         (target, frame_ids[1], FLAG_TARGET_TAG)):
                if frame_id is None:
                    tags += bytes(16)
                else:
                    h.flags |= flag
                    tags += struct.pack("<QQ", frame_id, content_hash(side))
            sections.append((0, tags))
            cursor = TAGS_BYTES

        def place(data) -> Section:
            nonlocal cursor
            length = len(_as_bytes(data))
            if length == 0:
                return Section(0, 0)
            offset = -(-cursor // SECTION_ALIGN) * SECTION_ALIGN
            cursor = offset + length
            sections.append((offset, data))
            return Section(offset, length)

        for side, prefix in ((source, "source"), (target, "target")):
            if isinstance(side, Image):
                setattr(h, prefix + "_width", side.width)
                setattr(h, prefix + "_height", side.height)
                setattr(h, prefix + "_format", 1)
                setattr(h, prefix + "_image", place(side.rgb))
            else:
                setattr(h, prefix + "_point_count", side.count())
                setattr(h, prefix + "_points", place(side.points))
        if queries is not None:
            q = queries if isinstance(queries, array.array) else array.array("f", queries)
            h.query_mode, h.query_count = 0, len(q) // (2 if source_is_image else 3)
            h.queries = place(q)
        else:
            h.query_mode, h.grid_step = 1, grid_step
        return self.request_raw(h, cursor, sections, timeout)

    def request_raw(self, header: RequestHeader, length: int, sections, timeout: float) -> List[Row]:
        """Sends `header` with a payload of `length` bytes holding `(offset, data)` sections
        (zeros elsewhere): the hook for hand-made or hostile requests."""
        if self._server_gone():
            raise ServerGone("no server is attached to the service")
        header.deadline_ms = max(1, int(timeout * 1000))
        listener_id = self.listener.id.value
        header.client_listener_lo = listener_id & (2**64 - 1)
        header.client_listener_hi = listener_id >> 64
        request = self.client.loan_slice_uninit(length)
        address = request.payload_ptr
        ctypes.memset(address, 0, length)
        for offset, data in sections:
            _copy_into(address + offset, data)
        ctypes.memmove(request.user_header_ptr, ctypes.addressof(header), ctypes.sizeof(header))
        # Drop wake-ups left over from earlier requests.
        self.listener.try_wait()
        pending = request.assume_init().send()
        try:
            self.notifier.notify()
            return self._wait(pending, header.request_id, timeout)
        finally:
            # Release the request slot now, not when the garbage collector gets to it (an
            # exception's traceback would keep it alive past the next request).
            pending.delete()

    def _wait(self, pending, request_id: int, timeout: float) -> List[Row]:
        deadline = time.monotonic() + timeout
        checks = 0
        while True:
            response = pending.receive()
            if response is not None:
                try:
                    answer = ResponseHeader.from_buffer_copy(
                        (ctypes.c_char * ctypes.sizeof(ResponseHeader)).from_address(
                            response.user_header_ptr))
                    if answer.request_id != request_id:
                        continue
                    if answer.status != 0:
                        raise Refused(answer)
                    report = answer.error_detail if answer.version >= 2 else 0
                    self.last_cache = tuple(
                        CACHE_OUTCOMES.get((report >> shift) & 0xFF, "untagged")
                        for shift in (0, 8))
                    return _rows(answer, response.payload_ptr)
                finally:
                    response.delete()
            # Liveness from the server count: `is_connected` is also false before the server
            # has taken the request and right after it answered.
            if checks > 0 and self._server_gone():
                if pending.has_response:
                    continue
                raise ServerGone("the server went away while the request was pending")
            checks += 1
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no answer within {timeout} s")
            self.listener.timed_wait(iox2.Duration.from_secs_f64(min(left, 0.1)))


    def _server_gone(self) -> bool:
        """`True` when no live server is attached: dead nodes (a killed server's) are
        reclaimed first, or the service would still count them."""
        self.node.try_cleanup_dead_nodes()
        return self.service.dynamic_config.number_of_servers == 0


def content_hash(side) -> int:
    """The protocol's content hash of an `Image` or `Cloud` (PROTOCOL.md, Frame tags):
    BLAKE2b-64 of the size, then the bytes."""
    if isinstance(side, Image):
        digest = hashlib.blake2b(struct.pack("<II", side.width, side.height), digest_size=8)
        digest.update(_as_bytes(side.rgb))
    else:
        digest = hashlib.blake2b(struct.pack("<I", side.count()), digest_size=8)
        digest.update(_as_bytes(side.points))
    return int.from_bytes(digest.digest(), "little")


def _rows(header: ResponseHeader, address: int) -> List[Row]:
    n, f, s = header.row_count, header.row_floats, header.source_dims
    if n == 0:
        return []
    floats = list((ctypes.c_float * (n * f)).from_address(address))
    rows = []
    for i in range(n):
        row = floats[i * f:(i + 1) * f]
        rows.append((tuple(row[:s]), tuple(row[s:f - 1]), row[f - 1]))
    return rows
