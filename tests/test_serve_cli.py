"""`graspd serve` and `graspd detect` as a user runs them: real processes, real ports; graceful
shutdown with a request in flight; a property-based run of schemathesis against the OpenAPI."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from service.api.schemas import DetectOptions
from service.client import load_request

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def serve_process(tmp_path):
    http, grpc_port = _free_port(), _free_port()
    log = (tmp_path / "serve.log").open("w")
    process = subprocess.Popen(
        [BIN / "graspd", "serve", "--host", "127.0.0.1", "--http-port", str(http),
         "--grpc-port", str(grpc_port), "--data-dir", str(tmp_path / "records")],
        stderr=log,
        env={**os.environ, "GRASPD_WORKERS": "1"},
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert process.poll() is None, (tmp_path / "serve.log").read_text()
        try:
            if httpx.get(f"http://127.0.0.1:{http}/readyz").status_code == 200:
                break
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    else:
        process.kill()
        pytest.fail("graspd serve did not become ready in 120 s")
    yield process, http, grpc_port, tmp_path / "serve.log"
    if process.poll() is None:
        process.kill()
        process.wait()


def test_detect_cli_over_http_and_grpc(serve_process, realdata, tmp_path):
    _, http, grpc_port, log = serve_process
    lines = [json.loads(line) for line in log.read_text().splitlines() if line.startswith("{")]
    assert any(e["message"] == "warm-up on the bundled sample scene" for e in lines)
    assert any(e["message"] == "serving" for e in lines)
    table = subprocess.run(
        [BIN / "graspd", "detect", "--url", f"http://127.0.0.1:{http}"],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert "rank effector" in table and "suction" in table and "gripper" in table
    first = table.splitlines()[2].split()  # rank 1: the shipped cards' pick rate, its range
    rate, spread = first[3], first[4]
    low, high = (int(v) for v in spread.strip("()").split("-"))
    assert rate.endswith("%") and low <= int(rate[:-1]) <= high, table
    picture = tmp_path / "grasps.png"
    out = subprocess.run(
        [BIN / "graspd", "detect", str(realdata / "arc-suction"), "--url",
         f"grpc://127.0.0.1:{grpc_port}", "--json", "--end-effector", "suction",
         "--picture", str(picture)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    response = json.loads(out)
    assert [g["rank"] for g in response["grasps"]] == [1, 2, 3, 4, 5]
    best = response["grasps"][0]
    assert best["end_effector"] == "suction" and 0 < best["score"] <= 1
    assert {"bin", "camera", "world"} == set(best["poses"])
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    refused = subprocess.run(
        [BIN / "graspd", "detect", str(tmp_path), "--url", f"http://127.0.0.1:{http}"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert refused.returncode == 2 and "scene.json" in refused.stderr


def test_sigterm_finishes_the_request_in_flight(serve_process, realdata):
    process, http, _, log = serve_process
    request = load_request(realdata / "arc-twocam", DetectOptions(picture=True))
    replies = []

    def send():
        replies.append(
            httpx.post(
                f"http://127.0.0.1:{http}/v1/detect",
                content=request.model_dump_json(),
                headers={"Content-Type": "application/json"},
                timeout=60,
            )
        )

    sender = threading.Thread(target=send)
    sender.start()
    deadline = time.monotonic() + 10
    while "graspd_in_flight 1.0" not in httpx.get(f"http://127.0.0.1:{http}/metrics").text:
        assert time.monotonic() < deadline, "the request never started"
        time.sleep(0.01)
    process.send_signal(signal.SIGTERM)
    refused_by = time.monotonic() + 5  # the ports close at once: new connections are refused
    while True:
        try:
            httpx.get(f"http://127.0.0.1:{http}/healthz", timeout=1)
        except (httpx.ConnectError, httpx.ReadError, httpx.RemoteProtocolError):
            break  # refused, or reset in the moment the port closes
        assert time.monotonic() < refused_by, "new connections still accepted after SIGTERM"
        time.sleep(0.02)
    sender.join(60)
    assert process.wait(60) == 0
    assert replies[0].status_code == 200, replies[0].text
    assert replies[0].json()["grasps"]
    messages = [json.loads(line)["message"] for line in log.read_text().splitlines()]
    assert "shutting down" in messages and messages[-1] == "stopped"


def test_schemathesis_finds_no_server_error_and_no_schema_violation(server, tmp_path):
    result = subprocess.run(
        [BIN / "schemathesis", "run", f"http://127.0.0.1:{server.http_port}/openapi.json",
         "--max-examples", "60", "--seed", "1", "--checks", "all",
         # A scene can be schema-valid yet name images it does not carry: rejecting it is right.
         "--exclude-checks", "positive_data_acceptance"],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,  # its cache stays out of git
    )  # fmt: skip
    assert result.returncode == 0, result.stdout[-4000:]
    assert "passed" in result.stdout


def test_serve_refuses_cuda_where_onnxruntime_cannot_give_it():
    """This CPU machine's onnxruntime has no CUDA provider: `--device cuda` must refuse to start
    and say why, not serve on the CPU."""
    result = subprocess.run(
        [BIN / "graspd", "serve", "--device", "cuda", "--http-port", "0", "--grpc-port", "0"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 1
    assert "device cuda asked for, but this onnxruntime has no CUDAExecutionProvider" in (
        result.stderr
    )
