"""End-to-end figures of the running service on this machine: latency p50 / p95 of one
640x480 scene (the bundled sample) over HTTP and gRPC for suction, gripper and both; the
throughput of 4 concurrent clients; the server's resident memory after 50 and after 500
requests. The server is a real `graspd serve` process with its defaults (or the flags given
after --), timed from the client: encoding, transfer, queueing, detection, decoding.

    python benchmarks/service_bench.py [--runs 20] [--memory-requests 500] [-- SERVE FLAGS]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from service.api.schemas import DetectOptions
from service.client import GraspdClient, load_request
from service.core.scene import sample_scene_dir

EFFECTORS = {"suction": ["suction"], "gripper": ["gripper"], "both": []}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def status_mib(pid: int, field: str = "VmRSS") -> float:
    """A memory field of /proc/PID/status in MiB (VmRSS: resident now; VmHWM: its peak)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/{pid}/status")


def _percentile(values: list[float], p: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(p / 100 * (len(ordered) - 1)))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=20, help="timed requests per row")
    parser.add_argument("--memory-requests", type=int, default=500)
    parser.add_argument("serve_flags", nargs="*", help="passed to graspd serve (after --)")
    args = parser.parse_args()

    with Server(args.serve_flags) as server:
        scorers = httpx.get(f"{server.http}/v1/models").json()["scorers"]
        print(
            f"server: {' '.join(args.serve_flags) or 'defaults'}; scorers: "
            + ", ".join(f"{e} {s['scorer']}" for e, s in scorers.items())
        )
        clients = {"HTTP": GraspdClient(server.http), "gRPC": GraspdClient(server.grpc)}
        scene = sample_scene_dir()
        print(f"\nlatency of one 640x480 scene, {args.runs} requests each, client-side (ms)\n")
        print("| interface | end effectors | p50 | p95 | server total p50 |")
        print("|---|---|---|---|---|")
        for name, client in clients.items():
            for label, effectors in EFFECTORS.items():
                request = load_request(scene, DetectOptions(end_effectors=effectors))
                client.detect(request)
                times, server_ms = [], []
                for _ in range(args.runs):
                    start = time.perf_counter()
                    response = client.detect(request)
                    times.append((time.perf_counter() - start) * 1000)
                    server_ms.append(response.timings_ms["total"])
                print(
                    f"| {name} | {label} | {statistics.median(times):.0f} | "
                    f"{_percentile(times, 95):.0f} | {statistics.median(server_ms):.0f} |"
                )
        request = load_request(scene, DetectOptions())
        total = 10 * 4
        with ThreadPoolExecutor(4) as pool:
            start = time.perf_counter()
            list(pool.map(lambda _: clients["HTTP"].detect(request), range(total)))
            elapsed = time.perf_counter() - start
        print(
            "\nthroughput, 4 concurrent HTTP clients, both end effectors: "
            f"{total / elapsed:.2f} requests/s ({total} requests in {elapsed:.1f} s)"
        )
        for client in clients.values():
            client.close()

    with Server(args.serve_flags) as server, GraspdClient(server.http) as client:
        rss, sent = {}, 0
        with ThreadPoolExecutor(2) as pool:
            for mark in (50, args.memory_requests):
                list(pool.map(lambda _: client.detect(request), range(mark - sent)))
                sent = mark
                rss[mark] = status_mib(server.process.pid)
        print(
            f"\nresident memory of a fresh server (2 clients, both end effectors): {rss[50]:.0f} "
            f"MiB after 50 requests, {rss[args.memory_requests]:.0f} MiB after "
            f"{args.memory_requests} ({rss[args.memory_requests] - rss[50]:+.0f} MiB)"
        )
    return 0


class Server:
    """A `graspd serve` process on free ports, ready on entry, stopped on exit."""

    def __init__(self, flags: list[str]) -> None:
        http, grpc_port = _free_port(), _free_port()
        self.http, self.grpc = f"http://127.0.0.1:{http}", f"grpc://127.0.0.1:{grpc_port}"
        graspd = Path(sys.executable).parent / "graspd"
        self.process = subprocess.Popen(
            [graspd, "serve", "--host", "127.0.0.1", "--http-port", str(http),
             "--grpc-port", str(grpc_port), *flags],
            stderr=subprocess.DEVNULL,
        )  # fmt: skip

    def __enter__(self) -> Server:
        while True:
            try:
                if httpx.get(f"{self.http}/readyz").status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            if self.process.poll() is not None:
                raise SystemExit("graspd serve exited")
            time.sleep(0.2)

    def __exit__(self, *exc) -> None:
        self.process.terminate()
        self.process.wait(30)


if __name__ == "__main__":
    sys.exit(main())
