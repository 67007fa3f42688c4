"""The running service's resident memory: a fresh `graspd serve` process (its defaults, or
the flags given after --) after 50 and after --memory-requests requests from 2 clients (both end
effectors, the bundled sample), so that growth would show. Also the server process the other
service benchmarks share (latency.py, load.py). Latency and throughput: benchmarks/latency.py.

    python benchmarks/service_bench.py [--memory-requests 500] [-- SERVE FLAGS]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--memory-requests", type=int, default=500)
    parser.add_argument("serve_flags", nargs="*", help="passed to graspd serve (after --)")
    args = parser.parse_args()
    request = load_request(sample_scene_dir(), DetectOptions())
    with Server(args.serve_flags) as server, GraspdClient(server.http) as client:
        rss, sent = {}, 0
        with ThreadPoolExecutor(2) as pool:
            for mark in (50, args.memory_requests):
                list(pool.map(lambda _: client.detect(request), range(mark - sent)))
                sent = mark
                rss[mark] = status_mib(server.process.pid)
        print(
            f"resident memory of a fresh server (2 clients, both end effectors): {rss[50]:.0f} "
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
        self.records = tempfile.TemporaryDirectory(prefix="graspd-records-")
        self.process = subprocess.Popen(
            [graspd, "serve", "--host", "127.0.0.1", "--http-port", str(http),
             "--grpc-port", str(grpc_port), "--data-dir", self.records.name, *flags],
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
        self.records.cleanup()


if __name__ == "__main__":
    sys.exit(main())
