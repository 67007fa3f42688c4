"""Latency of the running service, RGB-D in to ranked poses out, with the machine it ran on:
p50 / p95 / p99 at the client and per stage (the response's `timings_ms`), over HTTP (JSON with
base64 images, and multipart) and gRPC, for suction / gripper / both, with 1 and 2 concurrent
clients, on the bundled sample, the two-view real scene (arc-twocam) and the one-view real
scene (arc-suction); then throughput at 2 and 4 clients for a range of --workers.

In the same run, before the server starts: the CPU (model, flags), a float32 matmul peak
(numpy's, and onnxruntime's, whose MLAS the networks run on), and each shipped network's
isolated onnxruntime latency on the sampled points of each scene, so that the service's
overhead over the bare networks is a ratio that the machine's speed does not move. The server
is a real `graspd serve` process (its defaults, or the flags after --).

    python benchmarks/latency.py [--requests 30] [--scenes sample arc-twocam arc-suction]
        [--clients 1 2] [--workers 1 2 3] [-- SERVE FLAGS]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
from model_speed import (  # the calibration every benchmark prints, and the networks' own
    flops,
    matmul_peak,
    onnxruntime_matmul_peak,
)
from service_bench import Server, status_mib  # the same server process

from service.api.schemas import DetectOptions, DetectRequest, DetectResponse
from service.client import GraspdClient, load_request
from service.core.scene import sample_scene_dir
from service.core.version import cpu_model

ROOT = Path(__file__).resolve().parent.parent
REALDATA = Path(os.environ.get("GRASPD_REALDATA", ROOT.parent / "shared" / "realdata"))
SCENES = {
    "sample": sample_scene_dir(),
    "sample-cell": sample_scene_dir(),
    "arc-twocam": REALDATA / "arc-twocam",
    "arc-suction": REALDATA / "arc-suction",
}
CELL_SCENES = {"sample-cell"}
"""Scenes sent as a commissioned cell (`graspd cell init` on the scene, then the request names
the cell): localization refines the profile's pose instead of searching."""
EFFECTORS = {"suction": ["suction"], "gripper": ["gripper"], "both": ["suction", "gripper"]}
INTERFACES = ("HTTP", "HTTP multipart", "gRPC")
FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_bf16", "amx_int8")
"""The CPU flags that decide which precisions onnxruntime can run fast."""


def machine() -> str:
    """CPU model, the flags in FLAGS it has, core count and onnxruntime's version."""
    import onnxruntime as ort

    info = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    flags = set(
        next((line.split(":", 1)[1].split() for line in info.splitlines() if "flags" in line), [])
    )
    has = [f for f in FLAGS if f in flags] or ["none of " + ", ".join(FLAGS)]
    return (
        f'"{cpu_model()}", {os.cpu_count()} cores, flags: {" ".join(has)}; '
        f"onnxruntime {ort.__version__}"
    )


def isolated_networks(
    scenes: dict[str, Path], serve_flags: list[str], runs: int
) -> dict[tuple[str, str], float]:
    """Median seconds of each shipped network's onnxruntime call on each scene's sampled
    points, loaded as the server loads it (its --models and --threads), in this process: the
    call as a request for that end effector alone makes it (its neighbour ranking included);
    printed beside it, the ranking alone and the network given the ranked lists."""
    from service.cli.options import add_settings_flags, settings_from_flags
    from service.grasping.detector import Detector, scene_from_request
    from service.perception.pipeline import preprocess
    from service.serve.settings import ServerSettings

    parser = argparse.ArgumentParser()
    add_settings_flags(parser, ServerSettings)
    settings = settings_from_flags(ServerSettings, parser.parse_args(serve_flags))
    policy = {"suction": settings.suction_scorer, "gripper": settings.gripper_scorer}
    detector = Detector(settings.models, policy, settings.num_points, threads=settings.threads)
    seconds, parts = {}, {}
    for name, folder in scenes.items():
        result = preprocess(scene_from_request(load_request(folder)), detector.pipeline)
        i = result.sample
        cloud = result.points_bin[i], result.colors[i], result.normals_bin[i]
        for effector, loaded in detector.models.items():
            network = loaded.network
            seconds[(name, effector)] = _median_s(runs, network.scores, *cloud)
            if network.graph_size is not None:
                lists = network.rank_neighbours(cloud[0])
                parts[(name, effector)] = (
                    _median_s(runs, network.rank_neighbours, cloud[0]),
                    _median_s(runs, network.scores, *cloud, lists),
                )
    cards = {e: m.card for e, m in detector.models.items()}
    for effector, card in cards.items():
        gflop = flops(card.effector, card.variant, card.head, card.points) / 1e9
        texts = []
        for scene in scenes:
            whole = seconds[(scene, effector)]
            text = f"{scene} {whole * 1000:.0f} ms ({gflop / whole:.0f} GFLOP/s)"
            if (scene, effector) in parts:
                ranking, alone = parts[(scene, effector)]
                text += (
                    f" = ranking {ranking * 1000:.0f} + network {alone * 1000:.0f} ms "
                    f"({gflop / alone:.0f} GFLOP/s)"
                )
            texts.append(text)
        print(
            f"- {effector} network ({card.onnx.file}, {card.variant}, {card.head}, "
            f"{card.points} points, {gflop:.1f} GFLOP): " + ", ".join(texts)
        )
    return seconds


def _median_s(runs: int, call, *args) -> float:
    """Median seconds of `runs` calls of `call(*args)`, after one untimed."""
    call(*args)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        call(*args)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def percentile(values: list[float], p: float) -> float:
    """The p-th percentile of `values`, nearest rank."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(p / 100 * (len(ordered) - 1)))]


def spread(values: list[float]) -> str:
    """p50/p95/p99 of `values`, rounded."""
    return "/".join(f"{percentile(values, p):.0f}" for p in (50, 95, 99))


class Row:
    """One configuration's requests: client-side milliseconds and the server's stages."""

    def __init__(self) -> None:
        self.client_ms: list[float] = []
        self.stages_ms: dict[str, list[float]] = {}
        self.elapsed_s = 0.0

    def add(self, client_ms: float, response: DetectResponse) -> None:
        self.client_ms.append(client_ms)
        for stage, ms in response.timings_ms.items():
            self.stages_ms.setdefault(stage, []).append(ms)


def multipart_detect(http: httpx.Client, request: DetectRequest) -> DetectResponse:
    """POST /v1/detect as a multipart upload: the images as raw file parts, no base64; the
    request's options and cell as fields."""
    files = [("scene", ("scene.json", json.dumps(request.scene).encode(), "application/json"))]
    files += [
        (name, (name, data, "application/octet-stream")) for name, data in request.images.items()
    ]
    fields = {"options": request.options.model_dump_json()}
    if request.cell:
        fields["cell"] = request.cell
    reply = http.post("/v1/detect", files=files, data=fields)
    reply.raise_for_status()
    return DetectResponse.model_validate_json(reply.content)


def run_row(server: Server, interface: str, request: DetectRequest, clients: int, n: int) -> Row:
    """`n` requests from `clients` concurrent clients (each its own connection), after one
    warm-up request per client."""
    row = Row()

    def one_client(count: int) -> list[tuple[float, DetectResponse]]:
        if interface == "HTTP multipart":
            with httpx.Client(base_url=server.http, timeout=60) as http:
                send = lambda: multipart_detect(http, request)  # noqa: E731
                return _timed(send, count)
        url = server.grpc if interface == "gRPC" else server.http
        with GraspdClient(url) as client:
            return _timed(lambda: client.detect(request), count)

    shares = [n // clients + (k < n % clients) for k in range(clients)]
    start = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        for results in pool.map(one_client, shares):
            for ms, response in results:
                row.add(ms, response)
    row.elapsed_s = time.perf_counter() - start
    return row


def _timed(send, count: int) -> list[tuple[float, DetectResponse]]:
    send()
    out = []
    for _ in range(count):
        start = time.perf_counter()
        response = send()
        out.append(((time.perf_counter() - start) * 1000, response))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=30, help="timed requests per row")
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    parser.add_argument("--clients", nargs="+", type=int, default=[1, 2])
    parser.add_argument(
        "--workers", nargs="*", type=int, default=[1, 2, 3], help="throughput sweep (none: skip)"
    )
    parser.add_argument("serve_flags", nargs="*", help="passed to graspd serve (after --)")
    args = parser.parse_args()
    scenes = {name: SCENES[name] for name in args.scenes}
    for name, folder in scenes.items():
        if not folder.is_dir():
            raise SystemExit(f"scene {name}: {folder} not found (set GRASPD_REALDATA)")

    print(f"# {machine()}; {_peaks()} (measured now)")
    print(f"\nisolated networks, median of {args.requests} onnxruntime calls:")
    isolated = isolated_networks(scenes, args.serve_flags, args.requests)
    requests = {
        (name, label): load_request(
            folder,
            DetectOptions(end_effectors=effectors),
            cell=name if name in CELL_SCENES else "",
        )
        for name, folder in scenes.items()
        for label, effectors in EFFECTORS.items()
    }
    with tempfile.TemporaryDirectory() as cells:
        flags = list(args.serve_flags)
        if CELL_SCENES & set(scenes):
            flags = [*flags, "--cells", _commission(scenes, Path(cells))]
        rows, networks = _run_rows(flags, requests, args.clients, args.requests)
        _print_client_table(rows, isolated, networks, args.requests)
        _print_stage_table(rows)
        if args.workers:  # with the same flags: a cell scene first needs its profile
            _print_throughput(args.workers, flags, requests[(next(iter(scenes)), "both")])
    print(f"\nat the end: {_peaks()}")
    return 0


def _peaks() -> str:
    """numpy's float32 matmul (every benchmark's calibration) and onnxruntime's, which the
    networks' products run on: their share of the peak is read against the latter."""
    return (
        f"float32 matmul peak {matmul_peak():.0f} GFLOP/s (numpy), "
        f"{onnxruntime_matmul_peak():.0f} GFLOP/s (onnxruntime)"
    )


def _commission(scenes: dict[str, Path], cells: Path) -> str:
    """A cell profile for each cell scene (`graspd cell init`), in `cells`."""
    graspd = Path(sys.executable).parent / "graspd"
    for name in CELL_SCENES & set(scenes):
        command = [graspd, "cell", "init", scenes[name], "--out", cells / f"{name}.json"]
        subprocess.run(command, check=True, capture_output=True)
    return str(cells)


def _run_rows(
    flags: list[str], requests: dict, clients_list: list[int], n: int
) -> tuple[dict[tuple[str, str, str, int], Row], list[str]]:
    """Every row, on one server; and the end effectors it scores with a network."""
    rows: dict[tuple[str, str, str, int], Row] = {}
    with Server(flags) as server:
        scorers = httpx.get(f"{server.http}/v1/models").json()["scorers"]
        networks = [e for e, s in scorers.items() if s["scorer"] in ("model", "hybrid")]
        print(
            f"\nserver: {' '.join(flags) or 'defaults'}; scorers: "
            + ", ".join(f"{e} {s['scorer']}" for e, s in scorers.items())
        )
        for (name, label), request in requests.items():
            for interface in INTERFACES:
                for clients in clients_list:
                    rows[(name, label, interface, clients)] = run_row(
                        server, interface, request, clients, n
                    )
        pid = server.process.pid
        print(
            f"server memory after its rows: resident {status_mib(pid):.0f} MiB, "
            f"peak {status_mib(pid, 'VmHWM'):.0f} MiB"
        )
    return rows, networks


def _print_client_table(rows, isolated, networks: list[str], n: int) -> None:
    print(f"\nclient-side ms, p50/p95/p99 of {n} requests per row; x networks: client p50 over")
    print("the isolated networks the row runs (median, same scene)\n")
    print("| scene | end effectors | interface | clients | client p50/p95/p99 | server total "
          "p50/p95/p99 | requests/s | x networks |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for (name, label, interface, clients), row in rows.items():
        bare = sum(isolated[(name, e)] for e in EFFECTORS[label] if e in networks) * 1000
        ratio = f"{statistics.median(row.client_ms) / bare:.2f}" if bare else "no network"
        print(
            f"| {name} | {label} | {interface} | {clients} | {spread(row.client_ms)} | "
            f"{spread(row.stages_ms['total'])} | {len(row.client_ms) / row.elapsed_s:.2f} | "
            f"{ratio} |"
        )


def _print_stage_table(rows) -> None:
    single = {k: r for k, r in rows.items() if k[2] == "HTTP" and k[3] == 1}
    stages = list(dict.fromkeys(s for r in single.values() for s in r.stages_ms))
    print("\nserver stages, ms p50/p95/p99 (HTTP JSON, 1 client)\n")
    print("| scene | end effectors | " + " | ".join(stages) + " |")
    print("|---|---|" + "---|" * len(stages))
    for (name, label, _, _), row in single.items():
        cells = [spread(row.stages_ms[s]) if s in row.stages_ms else "" for s in stages]
        print(f"| {name} | {label} | " + " | ".join(cells) + " |")


def _print_throughput(workers: list[int], flags: list[str], request: DetectRequest) -> None:
    print("\nthroughput, both end effectors, HTTP JSON: requests/s (client p50 ms)\n")
    print("| --workers | 2 clients | 4 clients |")
    print("|---|---|---|")
    for count in workers:
        with Server([*flags, "--workers", str(count)]) as server:
            cells = []
            for clients in (2, 4):
                row = run_row(server, "HTTP", request, clients, 10 * clients)
                rate = len(row.client_ms) / row.elapsed_s
                cells.append(f"{rate:.2f} ({statistics.median(row.client_ms):.0f})")
        print(f"| {count} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    sys.exit(main())
