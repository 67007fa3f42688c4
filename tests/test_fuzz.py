"""A seeded, structure-aware fuzzer against real servers: hundreds of requests made from the
bundled sample by breaking its scene.json, its options and its image bytes in the ways
careless and hostile clients do. No answer may be a server error, and the server must still
serve a good request afterwards."""

from __future__ import annotations

import base64
import copy
import io
import json
import random
import struct
import time
import zlib

import grpc
import httpx
import numpy as np
import pytest
from PIL import Image

from service.api.pb.graspd.v1 import graspd_pb2
from service.client import load_request

pytestmark = pytest.mark.slow

CASES = 250
"""Requests per interface."""
TIME_BOUND_S = 75.0
"""Each interface's fuzzing stops here even if cases are left (they are counted)."""
FUZZ_DEADLINE_MS = 1500
"""Deadline of each fuzzed request: one that gets through validation need not finish."""
NO_DEADLINE = {"X-Timeout-Ms": "30000"}
"""The good request's: as long as the server's own (--request-timeout-s, 10 s) allows."""
DEEP = "__deep__"
"""A placeholder value that the HTTP body replaces with a deeply nested array."""

ODD_VALUES = [
    None, "", "x" * 5000, -1, 0, 1, 1e308, -1e308, float("nan"), float("inf"), True, [], {},
    10**30, [1, 2, 3], {"a": {"b": {"c": 1}}}, "../../etc/passwd", "\u0000", 0.5, DEEP,
]  # fmt: skip


def _png_with_size(width: int, height: int) -> bytes:
    """A PNG whose header claims width x height over a tiny, broken image stream."""
    ihdr = struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    body = struct.pack(">I", len(ihdr)) + chunk + struct.pack(">I", zlib.crc32(chunk))
    return b"\x89PNG\r\n\x1a\n" + body + b"\x00\x00\x00\x00IEND\xaeB`\x82"


def _image(array: np.ndarray, fmt: str = "PNG") -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format=fmt)
    return buffer.getvalue()


def _npy(header_shape: str, dtype: str = "<f4", payload: int = 32) -> bytes:
    header = f"{{'descr': '{dtype}', 'fortran_order': False, 'shape': {header_shape}, }}"
    header += " " * (117 - len(header)) + "\n"
    return (
        b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + bytes(payload)
    )


def _paths(value, prefix=()):
    """Every path into a JSON value (dict keys and list indices)."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, (*prefix, i))


def _set(value, path, new):
    if not path:
        return new
    parent = value
    for key in path[:-1]:
        parent = parent[key]
    parent[path[-1]] = new
    return value


def _delete(value, path):
    parent = value
    for key in path[:-1]:
        parent = parent[key]
    parent.pop(path[-1])  # a dict's key or a list's index
    return value


def mutate_json(rng: random.Random, value):
    """One structural change: a value replaced, a key deleted or added, a list repeated."""
    value = copy.deepcopy(value)
    paths = list(_paths(value))
    path = rng.choice(paths)
    action = rng.random()
    if action < 0.55:
        return _set(value, path, rng.choice(ODD_VALUES))
    if action < 0.7 and path:
        return _delete(value, path)
    target = value
    for key in path:
        target = target[key]
    if isinstance(target, dict):
        target[rng.choice(["extra", "views", "bin", "kind", "fx", "z" * 300])] = rng.choice(
            ODD_VALUES
        )
    elif isinstance(target, list) and target:
        target.extend([target[0]] * rng.choice([1, 16, 40]))
    else:
        _set(value, path, rng.choice(ODD_VALUES))
    return value


def mutate_image(rng: random.Random, data: bytes) -> bytes:
    """Broken image bytes of the kinds cameras and clients send."""
    choice = rng.randrange(9)
    if choice == 0:
        return data[: rng.randrange(len(data))]
    if choice == 1:
        flipped = bytearray(data)
        for _ in range(rng.randrange(1, 50)):
            flipped[rng.randrange(len(flipped))] ^= 0xFF
        return bytes(flipped)
    if choice == 2:
        return b""
    if choice == 3:
        return rng.randbytes(rng.randrange(1, 4000))
    if choice == 4:
        return _png_with_size(rng.choice([1, 65535, 100000]), rng.choice([1, 65535, 7]))
    if choice == 5:
        return _image(np.zeros((rng.randrange(1, 60), rng.randrange(1, 60)), np.uint8))
    if choice == 6:
        return _image(np.zeros((480, 640, 3), np.uint8), rng.choice(["JPEG", "BMP", "TIFF"]))
    if choice == 7:
        return _npy(rng.choice(["(480, 640)", "(100000, 100000)", "(-1, 5)", "()", "(480,)"]))
    return _npy("(480, 640)", rng.choice(["|O", "<i8", "<c16", "|b1"]), payload=480 * 640 * 4)


def fuzzed_requests(rng: random.Random, good: dict, count: int):
    """`count` request bodies (as dicts) broken in one or two places each."""
    for _ in range(count):
        request = copy.deepcopy(good)
        for _ in range(rng.choice([1, 1, 2])):
            part = rng.random()
            if part < 0.45:
                request["scene"] = mutate_json(rng, request["scene"])
            elif part < 0.65:
                request["options"] = mutate_json(rng, request["options"])
            elif part < 0.95:
                name = rng.choice(sorted(request["images"]))
                request["images"][name] = mutate_image(rng, request["images"][name])
            else:
                request = mutate_json(rng, request)
        yield request


def _http_body(request) -> bytes:
    def encode(value):
        if isinstance(value, bytes):
            return base64.b64encode(value).decode()
        raise TypeError(type(value))

    text = json.dumps(request, default=encode)  # NaN and Infinity as JSON's literals
    return text.replace(json.dumps(DEEP), "[" * 3000 + "]" * 3000).encode()


@pytest.fixture(scope="module")
def good_request(sample_scene) -> dict:
    request = load_request(sample_scene)
    return {
        "scene": request.scene,
        "images": dict(request.images),
        "options": {"end_effectors": ["suction"], "top_k": 1, "frames": ["bin"]},
    }


def test_fuzzed_http_requests_get_no_server_error(server, good_request):
    url = f"http://127.0.0.1:{server.http_port}/v1/detect"
    headers = {"Content-Type": "application/json", "X-Timeout-Ms": str(FUZZ_DEADLINE_MS)}
    statuses: dict[int, int] = {}
    started = time.monotonic()
    with httpx.Client(timeout=30) as client:
        for i, request in enumerate(fuzzed_requests(random.Random(16), good_request, CASES)):
            if time.monotonic() - started > TIME_BOUND_S:
                break
            reply = client.post(url, content=_http_body(request), headers=headers)
            statuses[reply.status_code] = statuses.get(reply.status_code, 0) + 1
            assert reply.status_code < 500 or reply.status_code in (503, 504), (i, reply.text)
            if reply.status_code >= 400:
                assert reply.json()["error"]["message"]
        # then a good request is answered, within the server's own deadline (the fuzz's
        # 1.5 s is for requests that need not finish; a slow machine takes longer than that)
        good = client.post(url, content=_http_body(good_request), headers=headers | NO_DEADLINE)
    assert sum(statuses.values()) >= 100, statuses
    assert len(statuses) >= 3, f"the fuzzer hardly varies its requests: {statuses}"
    assert good.status_code == 200, good.text


def _to_struct_or_none(request):
    """The request as a protobuf message, or None where protobuf cannot carry it."""
    message = graspd_pb2.DetectRequest()
    try:
        if isinstance(request.get("scene"), dict):
            message.scene.update(
                json.loads(json.dumps(request["scene"]).replace('"__deep__"', "1"))
            )
        for name, data in (request.get("images") or {}).items():
            message.images[str(name)] = data if isinstance(data, bytes) else str(data).encode()
        options = request.get("options")
        if isinstance(options, dict):
            for key in ("top_k", "camera_view"):
                if isinstance(options.get(key), int) and abs(options[key]) < 2**31:
                    setattr(message.options, key, options[key])
            for key in ("end_effectors", "frames"):
                if isinstance(options.get(key), list):
                    getattr(message.options, key).extend(str(v) for v in options[key])
    except (ValueError, TypeError, AttributeError):
        return None
    return message


def test_fuzzed_grpc_requests_get_no_server_error(server, good_request):
    rng = random.Random(17)
    channel = grpc.insecure_channel(f"127.0.0.1:{server.grpc_port}")
    call = channel.unary_unary("/graspd.v1.Graspd/Detect")
    codes: dict[str, int] = {}
    started = time.monotonic()
    good_bytes = _to_struct_or_none(good_request).SerializeToString()
    for request in fuzzed_requests(rng, good_request, CASES):
        if time.monotonic() - started > TIME_BOUND_S:
            break
        message = _to_struct_or_none(request)
        if message is None or rng.random() < 0.2:  # or break the wire bytes themselves
            raw = bytearray(good_bytes)
            for _ in range(rng.randrange(1, 20)):
                raw[rng.randrange(len(raw))] = rng.randrange(256)
            raw = bytes(raw)
        else:
            raw = message.SerializeToString()
        try:
            call(raw, timeout=FUZZ_DEADLINE_MS / 1000 + 1)
            code = "OK"
        except grpc.RpcError as exc:
            code = exc.code().name
        codes[code] = codes.get(code, 0) + 1
        assert code not in ("INTERNAL", "UNKNOWN"), codes
    reply = graspd_pb2.DetectResponse.FromString(call(good_bytes, timeout=30))
    channel.close()
    assert sum(codes.values()) >= 100, codes
    assert len(codes) >= 2, codes
    assert reply.grasps
