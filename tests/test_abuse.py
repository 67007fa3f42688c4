"""The service as a hostile or careless client meets it, over real HTTP and gRPC servers on
127.0.0.1: each client mistake is a 4xx / client-error code naming what was wrong; memory is
bounded per request and per server; deadlines stop the work; idle streams cannot starve gRPC."""

from __future__ import annotations

import gc
import importlib
import io
import json
import logging
import socket
import sys
import threading
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import grpc
import httpx
import numpy as np
import pytest
from google.protobuf import struct_pb2
from grpc_health.v1 import health_pb2, health_pb2_grpc
from PIL import Image
from pydantic import ValidationError

from service.api.pb.graspd.v1 import graspd_pb2, graspd_pb2_grpc
from service.api.proto_convert import from_proto, to_proto
from service.api.schemas import DetectOptions, DetectRequest, StreamResult
from service.client import load_request
from service.core.deadline import until
from service.core.errors import BusyError, DeadlineExceededError
from service.core.scene import load_scene
from service.perception.pipeline import preprocess
from service.serve import logs
from service.serve.job_queue import JobQueue
from service.serve.settings import ServerSettings

pytestmark = pytest.mark.slow

GRPC_KIND = {
    "invalid_scene": grpc.StatusCode.INVALID_ARGUMENT,
    "invalid_request": grpc.StatusCode.INVALID_ARGUMENT,
    "payload_too_large": grpc.StatusCode.RESOURCE_EXHAUSTED,
    "busy": grpc.StatusCode.RESOURCE_EXHAUSTED,
}


def http_detect(servers, body: bytes | None = None, **kwargs) -> httpx.Response:
    headers = {"Content-Type": "application/json"} if body is not None else {}
    return httpx.post(
        f"http://127.0.0.1:{servers.http_port}/v1/detect",
        content=body,
        headers={**headers, **kwargs.pop("headers", {})},
        timeout=60,
        **kwargs,
    )


def assert_http(reply: httpx.Response, status: int, kind: str, words: str) -> None:
    assert reply.status_code == status, reply.text
    error = reply.json()["error"]
    assert error["kind"] == kind and words in error["message"], error


def grpc_detect_raw(servers, raw: bytes) -> grpc.RpcError:
    """Send wire bytes as a Detect call; the refusal it must get."""
    with grpc.insecure_channel(f"127.0.0.1:{servers.grpc_port}") as channel:
        call = channel.unary_unary("/graspd.v1.Graspd/Detect")
        with pytest.raises(grpc.RpcError) as refused:
            call(raw, timeout=60)
    return refused.value


def assert_grpc(error: grpc.RpcError, kind: str, words: str) -> None:
    assert error.code() == GRPC_KIND[kind], (error.code(), error.details())
    assert dict(error.trailing_metadata())["graspd-error-kind"] == kind
    assert words in error.details(), error.details()


def both(servers, request: DetectRequest, status: int, kind: str, words: str) -> None:
    """The same request over HTTP and gRPC: the same kind and message."""
    assert_http(http_detect(servers, request.model_dump_json().encode()), status, kind, words)
    raw = to_proto(request, graspd_pb2.DetectRequest).SerializeToString()
    assert_grpc(grpc_detect_raw(servers, raw), kind, words)


def _with_scene(request: DetectRequest, **fields) -> DetectRequest:
    return request.model_copy(update={"scene": {**request.scene, **fields}})


def _npy_header(shape: tuple[int, ...], payload: int) -> bytes:
    """An .npy file of float32 whose header claims `shape`, followed by `payload` bytes."""
    header = f"{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}"
    header += " " * (117 - len(header)) + "\n"
    return (
        b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + bytes(payload)
    )


def _npy_depth(request: DetectRequest, data: bytes) -> DetectRequest:
    scene = json.loads(json.dumps(request.scene))
    scene["views"][0]["depth"] = "depth.npy"
    return request.model_copy(
        update={"scene": scene, "images": {**request.images, "depth.npy": data}}
    )


@pytest.fixture(scope="module")
def sample(sample_scene) -> DetectRequest:
    return load_request(sample_scene, DetectOptions(end_effectors=["suction"], top_k=1))


# --- client mistakes that were a 500 -------------------------------------------------------------


def test_json_nested_10000_deep(server, sample):
    deep = b"[" * 10000 + b"]" * 10000
    reply = httpx.post(
        f"http://127.0.0.1:{server.http_port}/v1/detect", files={"scene": ("scene.json", deep)}
    )
    assert_http(reply, 400, "invalid_scene", "nested too deeply")
    reply = http_detect(server, b'{"scene": ' + deep + b"}")
    assert_http(reply, 422, "invalid_request", "recursion limit")
    assert len(reply.json()["error"]["message"]) < 300, "the message quotes the whole body"
    nested = struct_pb2.Struct()
    inner = nested
    for _ in range(34):
        inner = inner.get_or_create_struct("a")
    message = graspd_pb2.DetectRequest()
    message.scene.CopyFrom(nested)
    assert_grpc(grpc_detect_raw(server, message.SerializeToString()), "invalid_request", "nested")


@pytest.mark.parametrize("bin_value", ["box", [0.5, 0.4], 3])
def test_scene_bin_not_an_object_with_options_bin_size(server, sample, bin_value):
    request = _with_scene(sample, bin=bin_value).model_copy(
        update={"options": DetectOptions(bin_size={"length_m": 0.5}, top_k=1)}
    )
    both(server, request, 400, "invalid_scene", "bin: expected an object")


def test_npy_header_claiming_100000_by_100000(server, sample):
    huge = _npy_depth(sample, _npy_header((100000, 100000), 64))
    both(server, huge, 400, "invalid_scene", "over the 12582912 pixels an image may have")
    short = _npy_depth(sample, _npy_header((480, 640), 64))  # within the limits, data missing
    both(server, short, 400, "invalid_scene", "the file has")


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_nan_and_infinity_in_the_scene(server, sample, value):
    body = json.dumps({"scene": {**sample.scene, "depth_unit_m": value}}).encode()
    assert_http(http_detect(server, body), 400, "invalid_scene", "depth_unit_m")
    message = to_proto(sample, graspd_pb2.DetectRequest)
    message.scene["views"][0]["intrinsics"]["fx"] = value
    error = grpc_detect_raw(server, message.SerializeToString())
    assert_grpc(error, "invalid_scene", "scene.views[0].intrinsics.fx: NaN or Infinity")


def test_a_camera_1e30_metres_away(server, sample):
    """Found by the fuzzer: a rim histogram over heights 1e30 m apart asked for exabytes."""
    far = np.eye(4)
    far[2, 3] = 1e30
    view = {**sample.scene["views"][0], "camera_to_world": far.tolist()}
    request = _with_scene(sample, views=[view])
    both(server, request, 400, "invalid_scene", "metres across")


def test_undecodable_grpc_bytes(server):
    assert_grpc(grpc_detect_raw(server, b"\xff\xfe\x00 not protobuf"), "invalid_request", "bytes")
    # the HTTP counterpart: a body that is not JSON
    assert_http(http_detect(server, b"\xff\xfe\x00"), 422, "invalid_request", "request body")


def test_stream_errors_carry_the_schema_kinds(server, sample):
    nan = to_proto(sample, graspd_pb2.DetectRequest)
    nan.scene["depth_unit_m"] = float("nan")
    nan.request_id = "nan"
    good = to_proto(sample.model_copy(update={"request_id": "good"}), graspd_pb2.DetectRequest)
    messages = [nan.SerializeToString(), b"\xff garbage", good.SerializeToString()]
    with grpc.insecure_channel(f"127.0.0.1:{server.grpc_port}") as channel:
        stream = channel.stream_stream(
            "/graspd.v1.Graspd/DetectStream",
            response_deserializer=graspd_pb2.StreamResult.FromString,
        )
        results = [from_proto(r, StreamResult) for r in stream(iter(messages), timeout=60)]
    assert [(r.request_id, r.error and r.error.kind) for r in results] == [
        ("nan", "invalid_scene"),
        ("", "invalid_request"),
        ("good", None),
    ]


def test_client_leaving_mid_body_is_not_an_internal_error(server, sample):
    body = sample.model_dump_json().encode()
    with socket.create_connection(("127.0.0.1", server.http_port)) as sock:
        sock.sendall(
            b"POST /v1/detect HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            + f"Content-Length: {len(body)}\r\n\r\n".encode()
            + body[: len(body) // 3]
        )
    deadline = time.monotonic() + 10
    metrics = ""
    while 'outcome="client_disconnected"' not in metrics:
        assert time.monotonic() < deadline, metrics
        time.sleep(0.05)
        metrics = httpx.get(f"http://127.0.0.1:{server.http_port}/metrics").text
    assert 'outcome="internal"' not in metrics
    assert http_detect(server, body).status_code == 200


def test_numpy_warnings_are_json_log_lines(capfd):
    logs.configure("info")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            np.float32(1) / np.float32(0)
    finally:
        logging.captureWarnings(False)
    lines = [line for line in capfd.readouterr().err.splitlines() if line.strip()]
    assert lines and all(json.loads(line)["logger"] == "py.warnings" for line in lines), lines


def test_an_empty_api_key_is_refused():
    with pytest.raises(ValidationError, match="leave --api-key"):
        ServerSettings(api_key="")
    with pytest.raises(ValidationError, match="leave --api-key"):
        ServerSettings(api_key="  ")


def test_serving_every_interface_without_a_key_says_so(start_servers, caplog):
    with caplog.at_level(logging.WARNING, logger="graspd.server"):
        start_servers(host="0.0.0.0", warmup=False)
    assert any("no API key" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="graspd.server"):
        start_servers(host="127.0.0.1", warmup=False)
    assert not any("no API key" in r.getMessage() for r in caplog.records)


# --- memory: pixels per request and in flight ----------------------------------------------------


def _png(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


def test_pixel_budgets(sample, start_servers):
    servers = start_servers(warmup=False, max_request_megapixels=0.5, megapixels_in_flight=0.4)
    assert servers.settings.max_request_pixels == 400_000, "never over the server's budget"
    two_views = _with_scene(
        sample,
        views=[{**sample.scene["views"][0], "camera_to_world": np.eye(4).tolist()}] * 2,
    )
    both(servers, two_views, 413, "payload_too_large", "0.6 megapixels together")
    assert http_detect(servers, sample.model_dump_json().encode()).status_code == 200


def test_pixels_in_flight_are_bounded(sample):
    queue = JobQueue(workers=1, capacity=4, max_pixels=500_000)
    release = threading.Event()
    with queue.reserve() as place:
        running = place.submit(lambda deadline: release.wait(10), pixels=300_000)
    with pytest.raises(BusyError, match="megapixels"), queue.reserve() as place:
        place.submit(lambda deadline: None, pixels=300_000)
    with queue.reserve() as place:  # a small one still fits
        small = place.submit(lambda deadline: None, pixels=100_000)
    release.set()
    running.result(10), small.result(10)
    assert queue.pixels == 0 and queue.in_flight == 0
    with queue.reserve() as place:  # and once they are done, the large one too
        place.submit(lambda deadline: None, pixels=300_000).result(10)


def test_a_request_waits_for_a_place_in_the_queue():
    queue = JobQueue(workers=1, capacity=0, max_pixels=10**6)
    first = queue.reserve()
    started = time.monotonic()
    with pytest.raises(BusyError, match="busy"):
        queue.reserve(wait_s=0.2)
    assert time.monotonic() - started >= 0.2
    got = []
    waiter = threading.Thread(target=lambda: got.append(queue.reserve(wait_s=30)))
    waiter.start()
    while queue.waiting == 0:
        time.sleep(0.001)
    with pytest.raises(BusyError):  # as many wait as the queue has places: one
        queue.reserve(wait_s=30)
    first.release()
    waiter.join(5)
    assert len(got) == 1 and queue.waiting == 0
    got[0].release()
    queue.reserve().release()


def detection_running(servers, body: bytes, **kwargs) -> threading.Thread:
    """A thread whose request is running on the server's worker once this returns."""
    holder = threading.Thread(target=http_detect, args=(servers, body), kwargs=kwargs)
    holder.start()
    deadline = time.monotonic() + 10
    while (
        "graspd_in_flight 1.0"
        not in httpx.get(f"http://127.0.0.1:{servers.http_port}/metrics").text
    ):
        assert time.monotonic() < deadline
        time.sleep(0.005)
    return holder


def test_busy_is_decided_before_the_body_is_read(sample, start_servers):
    servers = start_servers(workers=1, queue=0, warmup=False, busy_wait_s=0.0)
    body = sample.model_dump_json().encode()
    holder = detection_running(servers, body)
    with socket.create_connection(("127.0.0.1", servers.http_port), timeout=10) as sock:
        sock.sendall(
            b"POST /v1/detect HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 30000000\r\n\r\n"  # and no body at all
        )
        answer = b""
        while b"}}" not in answer:  # the headers and the JSON error, whatever the packets
            answer += sock.recv(4096)
    holder.join(60)
    answer = answer.decode()
    assert answer.startswith("HTTP/1.1 503"), answer
    assert '"kind":"busy"' in answer


def test_a_full_server_holds_a_request_for_a_place(sample, start_servers):
    """Every place taken: one request waits for a place (--busy-wait-s) and is served, one more
    is refused at once (as many wait as the queue has places); a wait is cut short by the
    request's own deadline, with a 503, not a 504."""
    servers = start_servers(workers=1, queue=0, warmup=False, busy_wait_s=60.0)
    body = sample.model_dump_json().encode()
    barrier = threading.Barrier(3)

    def one(_):
        barrier.wait()
        return http_detect(servers, body).status_code

    with ThreadPoolExecutor(3) as pool:
        assert sorted(pool.map(one, range(3))) == [200, 200, 503]

    holder = detection_running(servers, body)
    started = time.monotonic()
    reply = http_detect(servers, body, headers={"X-Timeout-Ms": "200"})
    waited_s = time.monotonic() - started
    holder.join(60)
    assert_http(reply, 503, "busy", "retry")
    assert 0.1 < waited_s < 5, waited_s


def test_a_request_without_the_key_takes_no_place(sample, start_servers):
    """On a full server, a request without the API key is answered 401 at once: it neither
    waits for a place nor takes one from a client that has the key."""
    servers = start_servers(workers=1, queue=0, warmup=False, busy_wait_s=60.0, api_key="k")
    body = sample.model_dump_json().encode()
    holder = detection_running(servers, body, headers={"X-API-Key": "k"})
    reply = http_detect(servers, body)
    still_running = holder.is_alive()  # the 401 did not wait for the place it holds
    holder.join(60)
    assert_http(reply, 401, "unauthenticated", "API key")
    assert still_running


# --- deadlines stop the work ---------------------------------------------------------------------


def test_checkpoints_stop_preprocessing_between_stages_and_hypotheses(sample_scene):
    unposed = replace(load_scene(sample_scene), T_world_bin=None)
    stages: list[str] = []

    def record(stage: str) -> None:
        stages.append(stage)

    preprocess(unposed, checkpoint=record)
    in_order = [s for i, s in enumerate(stages) if i == 0 or s != stages[i - 1]]
    assert in_order == ["points", "localize", "crop", "voxel", "outliers", "normals", "sample"]
    assert stages.count("points") == 2  # the stage, and its one view
    assert stages.count("localize") > 4  # the search's steps and each hypothesis
    with pytest.raises(DeadlineExceededError, match="stopped before points"):
        preprocess(unposed, checkpoint=until(time.monotonic() - 1))


def test_an_expired_request_frees_its_worker(sample_scene, start_servers):
    servers = start_servers(workers=1, warmup=False)
    request = load_request(sample_scene, DetectOptions(top_k=1))
    scene = {k: v for k, v in request.scene.items() if k != "bin_pose"}  # localize it
    request = request.model_copy(update={"scene": scene})
    body = request.model_dump_json().encode()
    start = time.monotonic()
    assert http_detect(servers, body).status_code == 200
    full_s = time.monotonic() - start
    fresh = start_servers(workers=1, warmup=False)  # no estimate yet: it is admitted
    start = time.monotonic()
    reply = http_detect(fresh, body, headers={"X-Timeout-Ms": str(int(full_s * 1000 / 5))})
    assert_http(reply, 504, "deadline_exceeded", "deadline")
    metrics = f"http://127.0.0.1:{fresh.http_port}/metrics"
    while "graspd_in_flight 0.0" not in httpx.get(metrics).text:
        time.sleep(0.005)
    freed_s = time.monotonic() - start
    assert freed_s < 0.75 * full_s, (freed_s, full_s)


# --- gRPC cannot be starved ----------------------------------------------------------------------


def test_idle_streams_neither_block_health_nor_stay_open(start_servers):
    servers = start_servers(warmup=False, workers=1, queue=0, max_streams=3, stream_idle_s=2.0)
    channel = grpc.insecure_channel(f"127.0.0.1:{servers.grpc_port}")
    stub = graspd_pb2_grpc.GraspdStub(channel)
    idle = threading.Event()
    streams = [stub.DetectStream(iter(idle.wait, True), timeout=30) for _ in range(3)]
    time.sleep(0.3)  # all three open and waiting for a first message
    health = health_pb2_grpc.HealthStub(channel)
    for _ in range(20):
        reply = health.Check(health_pb2.HealthCheckRequest(service=""), timeout=2)
        assert reply.status == health_pb2.HealthCheckResponse.SERVING
    with pytest.raises(grpc.RpcError) as refused:
        list(stub.DetectStream(iter(idle.wait, True), timeout=5))
    assert refused.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert "--max-streams" in refused.value.details()
    for stream in streams:  # each is cancelled after 2 s without a message
        with pytest.raises(grpc.RpcError) as cancelled:
            list(stream)
        assert cancelled.value.code() == grpc.StatusCode.CANCELLED
    idle.set()
    channel.close()


# --- the load benchmark, bounded -----------------------------------------------------------------


def _load_benchmark():
    """benchmarks/load.py as a module its client processes can import too."""
    benchmarks = str(Path(__file__).resolve().parent.parent / "benchmarks")
    if benchmarks not in sys.path:
        sys.path.insert(0, benchmarks)
    return importlib.import_module("load")


def test_what_start_up_made_is_frozen_out_of_the_collector(tmp_path):
    """While serving, a full collection scans only what requests made: scanning a started
    server's 186 000 objects took 114 ms with the GIL held, and one such collection in the
    middle of the overload test below stalled every thread 142-164 ms. Stopping thaws them."""
    from service.serve.servers import Servers
    from service.serve.settings import ServerSettings

    servers = Servers(
        ServerSettings(host="127.0.0.1", http_port=0, grpc_port=0, data_dir=tmp_path, warmup=False)
    )
    servers.start()
    try:
        assert gc.get_freeze_count() > 10 * len(gc.get_objects())
    finally:
        servers.stop()
    assert gc.get_freeze_count() == 0


@pytest.mark.parametrize("interface", ["http", "grpc"])
def test_the_load_benchmark_bounded(start_servers, interface):
    """benchmarks/load.py's rows, short: 8 clients and a 20 % share of bad requests on a server
    with few places and a short deadline; no answer late, none wrong, some served, some
    refused as busy. The clients wait the Retry-After a busy answer asks for (retrying at once,
    they starve a server that shares its process with the tests)."""
    load = _load_benchmark()
    servers = start_servers(workers=1, queue=2)
    row = load.run_level(
        f"http://127.0.0.1:{servers.http_port}",
        f"127.0.0.1:{servers.grpc_port}",
        interface,
        clients=8,
        seconds=6,
        bad_share=0.2,
        deadline_s=3.0,
        processes=2,  # the clients' Python out of the server's process, as in the benchmark
        pause_when_busy_s=load.RETRY_AFTER_S,
    ).summary()
    assert row["late"] == 0 and row["wrong"] == 0, row
    assert row["goodput_per_s"] > 0 and row["busy_share"] > 0, row
