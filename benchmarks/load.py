"""Load and abuse: goodput and latency of a running `graspd serve` under 1 to 32 closed-loop
clients over HTTP and gRPC, with only good requests and with a share of bad ones; and (with
--memory) the server's peak memory under the largest requests it admits.

Every request is the bundled 640x480 sample, both end effectors, with a deadline (X-Timeout-Ms
or the gRPC deadline, --deadline-s). A bad request is one of five client mistakes (an image
that does not decode, a scene without views, a NaN in the scene, a bin that is not an
object, bytes that are not a request). Per row: goodput (answers with grasps per second),
latency percentiles of those answers, the share answered busy (503) or past their deadline
(504), and two counts that must stay 0: `late` (an answer later than its deadline + 0.1 s) and
`wrong` (a 5xx, a good request refused as bad, a bad one not refused as bad). Goodput counts
the answers with grasps that arrive within the row's seconds; those that arrive after it count
for everything else. The clients run in 4 processes on the same machine as the server, start
together, and retry a busy answer at once unless --honour-retry-after.

    python benchmarks/load.py [--clients 1 2 4 8 16 32] [--seconds 20] [--bad-share 0 0.2]
                              [--honour-retry-after] [-- SERVE FLAGS]
    python benchmarks/load.py --url http://HOST:PORT grpc://HOST:PORT ...   # a running server
    python benchmarks/load.py --memory MEGAPIXELS   # peak memory at that pixel budget
    python benchmarks/load.py --cancel VIEWS        # the worker freed after a 504
"""

from __future__ import annotations

import argparse
import io
import json
import os
import random
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import grpc
import httpx
import numpy as np
from PIL import Image

from service.api.pb.graspd.v1 import graspd_pb2
from service.api.proto_convert import to_proto
from service.api.schemas import DetectOptions, DetectRequest
from service.client import load_request
from service.core.scene import sample_scene_dir
from service.core.version import cpu_model
from service.serve.http_server import RETRY_AFTER_S

sys.path.insert(0, str(Path(__file__).resolve().parent))
from model_speed import matmul_peak  # the calibration model_speed prints
from service_bench import Server, status_mib  # the same server process

LATE_MARGIN_S = 0.1
"""An answer may arrive this long after its deadline (the issue's bound), no later."""
GRPC_OUTCOME = {
    "OK": "ok",
    "RESOURCE_EXHAUSTED": "busy",
    "DEADLINE_EXCEEDED": "deadline",
    "INVALID_ARGUMENT": "refused",
    "FAILED_PRECONDITION": "refused",
}
CLIENT_START_S = 5.0
"""Seconds from launching the client processes to their clients' common start (a process
takes 2-3 s to import what it needs)."""
CLIENT_PROCESSES = 4
"""Client processes the benchmark's clients are spread over (threads within each)."""
HTTP_OUTCOME = {200: "ok", 503: "busy", 504: "deadline", 400: "refused", 422: "refused"}


@dataclass(frozen=True)
class Payload:
    """One request in both wire forms, and whether it is a client's mistake."""

    name: str
    http_body: bytes
    grpc_bytes: bytes
    bad: bool


def payloads() -> tuple[Payload, list[Payload]]:
    """The good request (the bundled sample, both end effectors) and the five bad ones."""
    good = load_request(sample_scene_dir(), DetectOptions())

    def both_forms(name: str, request: DetectRequest, bad: bool = True) -> Payload:
        return Payload(
            name,
            request.model_dump_json().encode(),
            to_proto(request, graspd_pb2.DetectRequest).SerializeToString(),
            bad,
        )

    colour = good.scene["views"][0]["color"]
    undecodable = good.model_copy(update={"images": {**good.images, colour: b"\x89PNG junk"}})
    no_views = good.model_copy(update={"scene": {"format": good.scene["format"]}})
    bin_text = good.model_copy(
        update={
            "scene": {**good.scene, "bin": "box"},
            "options": DetectOptions(bin_size={"length_m": 0.5}),
        }
    )
    nan = to_proto(good, graspd_pb2.DetectRequest)
    nan.scene["depth_unit_m"] = float("nan")
    nan_body = json.dumps({"scene": {**good.scene, "depth_unit_m": float("nan")}}).encode()
    bad = [
        both_forms("undecodable image", undecodable),
        both_forms("no views", no_views),
        both_forms("bin not an object", bin_text),
        Payload("NaN in the scene", nan_body, nan.SerializeToString(), True),
        Payload("not a request", b"\xff\xfe not json", b"\xff\xfe not protobuf", True),
    ]
    return both_forms("sample", good, bad=False), bad


@dataclass
class Row:
    """What one (interface, clients, bad share) run saw."""

    interface: str
    clients: int
    bad_share: float
    seconds: float = 0.0
    ok_in_window: int = 0
    latencies_ok_s: list[float] = field(default_factory=list)
    outcomes: dict[str, int] = field(default_factory=dict)
    late: int = 0
    worst_over_deadline_s: float = float("-inf")
    late_outcomes: dict[str, int] = field(default_factory=dict)
    wrong: list[str] = field(default_factory=list)

    def add(self, name: str, bad: bool, outcome: str, latency_s: float, deadline_s: float) -> None:
        self.outcomes[outcome] = self.outcomes.get(outcome, 0) + 1
        if outcome == "ok" and not bad:
            self.latencies_ok_s.append(latency_s)
        self.worst_over_deadline_s = max(self.worst_over_deadline_s, latency_s - deadline_s)
        if latency_s > deadline_s + LATE_MARGIN_S:
            self.late += 1
            self.late_outcomes[outcome] = self.late_outcomes.get(outcome, 0) + 1
        expected = {"refused", "busy"} if bad else {"ok", "busy", "deadline"}
        if outcome not in expected:
            self.wrong.append(f"{name}: {outcome}")

    def summary(self) -> dict:
        answered = sum(self.outcomes.values())
        ok = sorted(self.latencies_ok_s)

        def pct(p: float) -> float | None:
            return None if not ok else 1000 * ok[min(len(ok) - 1, round(p / 100 * (len(ok) - 1)))]

        return {
            "interface": self.interface,
            "clients": self.clients,
            "bad_share": self.bad_share,
            "requests": answered,
            "goodput_per_s": self.ok_in_window / self.seconds,
            "p50_ms": pct(50),
            "p95_ms": pct(95),
            "p99_ms": pct(99),
            "busy_share": self.outcomes.get("busy", 0) / max(answered, 1),
            "deadline_share": self.outcomes.get("deadline", 0) / max(answered, 1),
            "late": self.late,
            "late_outcomes": self.late_outcomes,
            "worst_after_deadline_ms": 1000 * self.worst_over_deadline_s,
            "wrong": len(self.wrong),
            "wrong_examples": sorted(set(self.wrong))[:5],
        }


def _http_once(client: httpx.Client, url: str, payload: Payload, deadline_s: float) -> str:
    reply = client.post(
        f"{url}/v1/detect",
        content=payload.http_body,
        headers={"Content-Type": "application/json", "X-Timeout-Ms": str(int(deadline_s * 1000))},
    )
    return HTTP_OUTCOME.get(reply.status_code, f"http {reply.status_code}")


def _grpc_once(call, payload: Payload, deadline_s: float) -> str:
    try:
        call(payload.grpc_bytes, timeout=deadline_s)
    except grpc.RpcError as exc:
        return GRPC_OUTCOME.get(exc.code().name, f"grpc {exc.code().name}")
    return "ok"


def _client_threads(
    http_url: str,
    grpc_target: str,
    interface: str,
    indices: range,
    seconds: float,
    bad_share: float,
    deadline_s: float,
    seed: int,
    pause_when_busy_s: float,
    start_at: float,
) -> list[tuple[str, bool, str, float, float]]:
    """One closed-loop client thread per index from `start_at` (time.time()) for `seconds`,
    pausing `pause_when_busy_s` after a busy answer: each request's (name, bad, outcome,
    seconds, time.time() of its answer)."""
    good, bad = payloads()
    records: list[tuple[str, bool, str, float, float]] = []
    lock = threading.Lock()
    time.sleep(max(start_at - time.time(), 0.0))  # every process's clients start together
    stop_at = time.monotonic() + seconds

    def client_loop(index: int) -> None:
        rng = random.Random(seed * 1000 + index)
        if interface == "http":
            http = httpx.Client(timeout=deadline_s + 5)
            send = lambda p: _http_once(http, http_url, p, deadline_s)  # noqa: E731
        else:
            channel = grpc.insecure_channel(grpc_target)
            call = channel.unary_unary("/graspd.v1.Graspd/Detect")
            send = lambda p: _grpc_once(call, p, deadline_s)  # noqa: E731
        while time.monotonic() < stop_at:
            payload = rng.choice(bad) if rng.random() < bad_share else good
            start = time.monotonic()
            try:
                outcome = send(payload)
            except httpx.HTTPError as exc:
                outcome = f"transport {type(exc).__name__}"
            with lock:
                latency_s = time.monotonic() - start
                records.append((payload.name, payload.bad, outcome, latency_s, time.time()))
            if outcome == "busy":
                time.sleep(pause_when_busy_s)

    threads = [threading.Thread(target=client_loop, args=(i,)) for i in indices]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return records


def run_level(
    http_url: str,
    grpc_target: str,
    interface: str,
    clients: int,
    seconds: float,
    bad_share: float,
    deadline_s: float,
    seed: int = 0,
    processes: int = 1,
    pause_when_busy_s: float = 0.0,
) -> Row:
    """`clients` closed-loop clients for `seconds`, spread over `processes` client processes
    (so that the clients' own Python does not delay what they time), each sending the good
    request or (with probability `bad_share`, seeded) a bad one, and pausing
    `pause_when_busy_s` after a busy answer (0: retrying at once, the worst a gateway does);
    what they saw."""
    shares = [range(i, clients, processes) for i in range(min(processes, clients))]
    start_at = time.time() + CLIENT_START_S
    job = (http_url, grpc_target, interface)
    rest = (seconds, bad_share, deadline_s, seed, pause_when_busy_s, start_at)
    if len(shares) == 1:
        results = [_client_threads(*job, shares[0], *rest)]
    else:
        with ProcessPoolExecutor(len(shares), mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(_client_threads, *job, r, *rest) for r in shares]
            results = [f.result() for f in futures]
    row = Row(interface, clients, bad_share, seconds=seconds)
    for records in results:
        for name, bad, outcome, latency_s, answered_at in records:
            row.add(name, bad, outcome, latency_s, deadline_s)
            row.ok_in_window += outcome == "ok" and not bad and answered_at <= start_at + seconds
    return row


def _table(rows: list[dict]) -> str:
    lines = [
        "| interface | clients | bad | requests | goodput /s | p50 ms | p95 ms | p99 ms | 503 | "
        "504 | late | wrong |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ms = [("-" if r[k] is None else f"{r[k]:.0f}") for k in ("p50_ms", "p95_ms", "p99_ms")]
        lines.append(
            f"| {r['interface']} | {r['clients']} | {r['bad_share']:.0%} | {r['requests']} | "
            f"{r['goodput_per_s']:.2f} | {' | '.join(ms)} | {r['busy_share']:.0%} | "
            f"{r['deadline_share']:.0%} | {r['late']} | {r['wrong']} |"
        )
    return "\n".join(lines)


def _large_request(pixels: int) -> DetectRequest:
    """The sample scene upscaled to 4096x3072 views (nearest neighbour, intrinsics scaled), as
    many views as fit in `pixels`."""
    base = load_request(sample_scene_dir(), DetectOptions())
    view = dict(base.scene["views"][0])
    width, height = 4096, 3072
    scale = width / 640

    def upscaled(name: str) -> bytes:
        image = Image.open(io.BytesIO(base.images[name])).resize((width, height), Image.NEAREST)
        buffer = io.BytesIO()
        image.save(buffer, format="PNG")
        return buffer.getvalue()

    images = {"color.png": upscaled(view["color"]), "depth.png": upscaled(view["depth"])}
    view.update(
        color="color.png",
        depth="depth.png",
        intrinsics={k: v * scale for k, v in view["intrinsics"].items()},
        camera_to_world=np.eye(4).tolist(),
    )
    count = max(1, pixels // (width * height))
    scene = {**base.scene, "views": [view] * count}
    return DetectRequest(scene=scene, images=images, options=DetectOptions())


def measure_memory(serve_flags: list[str], megapixels_in_flight: float, workers: int) -> dict:
    """Peak resident memory of a fresh server while `workers` of its largest admitted requests
    run at once, against the bound the pixel budget promises."""
    flags = [
        *serve_flags,
        "--megapixels-in-flight", str(megapixels_in_flight),
        "--workers", str(workers),
        "--request-timeout-s", "300",
    ]  # fmt: skip
    with Server(flags) as server:
        idle = status_mib(server.process.pid, "VmHWM")
        request = _large_request(int(megapixels_in_flight * 1e6) // workers)
        body = request.model_dump_json().encode()
        views = len(request.scene["views"])
        replies: list[int] = []

        def send() -> None:
            reply = httpx.post(
                f"{server.http}/v1/detect",
                content=body,
                headers={"Content-Type": "application/json"},
                timeout=600,
            )
            replies.append(reply.status_code)

        threads = [threading.Thread(target=send) for _ in range(workers)]
        start = time.monotonic()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        peak = status_mib(server.process.pid, "VmHWM")
    bytes_per_pixel = 135  # service.serve.settings.PEAK_BYTES_PER_PIXEL, the bound's rate
    bound = idle + megapixels_in_flight * 1e6 * bytes_per_pixel / 2**20
    return {
        "requests": workers,
        "views_per_request": views,
        "megapixels_per_request": views * 4096 * 3072 / 1e6,
        "answers": replies,
        "seconds": time.monotonic() - start,
        "idle_peak_mib": idle,
        "peak_mib": peak,
        "bound_mib": bound,
    }


def measure_cancel(serve_flags: list[str], views: int, deadline_s: float) -> dict:
    """How long a worker goes on after the client got its 504: a request of `views` 4096x3072
    views with a short deadline, then /metrics polled until nothing is in flight."""
    with Server(serve_flags) as server:
        body = _large_request(views * 4096 * 3072).model_dump_json().encode()
        start = time.monotonic()
        reply = httpx.post(
            f"{server.http}/v1/detect",
            content=body,
            headers={
                "Content-Type": "application/json",
                "X-Timeout-Ms": str(int(deadline_s * 1000)),
            },
            timeout=600,
        )
        answered = time.monotonic() - start
        while "graspd_in_flight 0.0" not in httpx.get(f"{server.http}/metrics").text:
            time.sleep(0.02)
        freed = time.monotonic() - start
    return {
        "views": views,
        "deadline_s": deadline_s,
        "status": reply.status_code,
        "answered_s": answered,
        "worker_free_s": freed,
        "worked_after_answer_s": freed - answered,
    }


@dataclass
class RunningServer:
    """A server this benchmark did not start (`--url`): its addresses, nothing to stop."""

    http: str
    grpc: str

    def __enter__(self) -> RunningServer:
        httpx.get(f"{self.http}/readyz").raise_for_status()
        return self

    def __exit__(self, *exc) -> None:
        return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    parser.add_argument("--seconds", type=float, default=20.0, help="per row")
    parser.add_argument("--bad-share", type=float, nargs="+", default=[0.0, 0.2])
    parser.add_argument("--deadline-s", type=float, default=10.0)
    parser.add_argument("--interfaces", nargs="+", default=["http", "grpc"])
    parser.add_argument(
        "--honour-retry-after",
        action="store_true",
        help=f"clients wait the {RETRY_AFTER_S} s a busy answer asks for (HTTP Retry-After) "
        "before trying again, instead of at once",
    )
    parser.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    parser.add_argument(
        "--memory",
        type=float,
        default=None,
        metavar="MEGAPIXELS",
        help="instead: peak memory with --megapixels-in-flight MEGAPIXELS, 2 workers",
    )
    parser.add_argument(
        "--cancel",
        type=int,
        default=None,
        metavar="VIEWS",
        help="instead: how long the worker goes on after the 504 of a VIEWS-view 4096x3072 "
        "request with a 3 s deadline",
    )
    parser.add_argument(
        "--url",
        default=None,
        metavar="HTTP_URL GRPC_URL",
        nargs=2,
        help="load a server already running there (e.g. the container of deploy/smoke.sh: "
        "http://HOST:PORT grpc://HOST:PORT) instead of starting one",
    )
    parser.add_argument("serve_flags", nargs="*", help="passed to graspd serve (after --)")
    args = parser.parse_args()
    if args.url and (args.serve_flags or args.memory is not None or args.cancel is not None):
        parser.error("--url loads a running server: no serve flags, --memory or --cancel with it")

    calibration = {"cpu": cpu_model(), "matmul_gflops": round(matmul_peak(), 1)}
    if args.memory is not None:
        result = measure_memory(args.serve_flags, args.memory, 2)
        print(json.dumps({**calibration, **result}, indent=1))
        return 0
    if args.cancel is not None:
        result = measure_cancel(args.serve_flags, args.cancel, 3.0)
        print(json.dumps({**calibration, **result}, indent=1))
        return 0
    rows = []
    with RunningServer(*args.url) if args.url else Server(args.serve_flags) as server:
        grpc_target = server.grpc.removeprefix("grpc://")
        print(
            f"{calibration['cpu']}, {os.cpu_count()} cores; float32 matmul "
            f"{calibration['matmul_gflops']:.0f} GFLOP/s (this run's calibration)"
        )
        served = f"running at {args.url[0]}" if args.url else " ".join(args.serve_flags)
        print(
            f"server: {served or 'defaults'}; {args.seconds:g} s a row; "
            f"clients {'wait' if args.honour_retry_after else 'do not wait'} after a busy answer"
        )
        for bad_share in args.bad_share:
            for interface in args.interfaces:
                for clients in args.clients:
                    row = run_level(
                        server.http,
                        grpc_target,
                        interface,
                        clients,
                        args.seconds,
                        bad_share,
                        args.deadline_s,
                        processes=min(CLIENT_PROCESSES, clients),
                        pause_when_busy_s=RETRY_AFTER_S if args.honour_retry_after else 0.0,
                    )
                    rows.append(row.summary())
                    print(_table(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(_table(rows))
    if args.out is not None:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0 if all(r["late"] == 0 and r["wrong"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
