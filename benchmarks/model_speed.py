"""Inference cost of the affordance networks on this CPU with onnxruntime, as the service runs
them: latency (median of --runs), peak resident memory (each network in its own process) and
the FLOPs of one inference next to this machine's measured float32 matmul peak.

Networks: suction (14 layers, one cloud) in both variants; gripper (7 layers) per rotation, all
16 rotated clouds in one call, in both variants; the gripper's multi-angle head (one pass, 16
angles); and the shipped models in models/ (loaded through their cards).

    python benchmarks/model_speed.py [--points 2048] [--runs 10]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from service.core.config import DEFAULT_NUM_POINTS

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = {
    "suction paper": ("suction", "paper", "per-rotation"),
    "suction fast": ("suction", "fast", "per-rotation"),
    "gripper x16 paper": ("gripper", "paper", "per-rotation"),
    "gripper x16 fast": ("gripper", "fast", "per-rotation"),
    "gripper multi-angle fast": ("gripper", "fast", "multi-angle"),
}


def flops(effector: str, variant: str, head: str, n: int, k: int = 16, c: int = 64) -> float:
    """Multiply-adds x 2 of one inference (16 passes for the per-rotation gripper): the
    per-point linear layers, the per-edge layers of the paper variant and the k-NN distance
    matrices; max, gather and top-k are not counted."""
    layers, cin = (14, 9) if effector == "suction" else (7, 6)
    angles = 16 if head == "multi-angle" else 1
    local = c * layers
    mac = n * n * 3  # xyz k-NN (the head's graph; the fast variant's shared graph)
    widths = [cin] + [c] * (layers - 1)
    for i, w in enumerate(widths):
        if variant == "fast":
            mac += n * 2 * w * c
        else:
            mac += n * k * 2 * w * c
            if i > 0:
                mac += n * n * c  # feature-space k-NN of the block
    mac += n * local * 1024  # fusion
    mac += 1024 * 512 + n * local * 512  # prediction: global share once, local share per point
    mac += n * 512 * 256 + n * 256 * 3 * angles
    passes = 16 if effector == "gripper" and head == "per-rotation" else 1
    shared = (passes - 1) * n * n * 3 if variant == "fast" else 0  # one graph, 16 rotations
    return 2.0 * (mac * passes - shared)


def matmul_peak(size: int = 2048, runs: int = 5) -> float:
    """GFLOP/s of a float32 numpy matmul, best of `runs`."""
    a = np.random.default_rng(0).standard_normal((size, size), dtype=np.float32)
    best = 0.0
    for _ in range(runs):
        start = time.perf_counter()
        a @ a
        best = max(best, 2 * size**3 / (time.perf_counter() - start) / 1e9)
    return best


def onnxruntime_matmul_peak(size: int = 2048, runs: int = 5) -> float:
    """GFLOP/s of a float32 MatMul in onnxruntime on every core, best of `runs`: the networks'
    own matrix products (MLAS), which on some CPUs run at twice numpy's (OpenBLAS; an AMD EPYC
    with AVX-512: 420-481 against 189-261), so a network's share of the peak is read against it.
    Needs the `onnx` package (the training extras) to write the one-node graph."""
    import onnxruntime as ort
    from onnx import TensorProto, helper

    square = [size, size]
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["a", "b"], ["c"])],
        "matmul",
        [helper.make_tensor_value_info(n, TensorProto.FLOAT, square) for n in ("a", "b")],
        [helper.make_tensor_value_info("c", TensorProto.FLOAT, square)],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    a = np.random.default_rng(0).standard_normal((size, size), dtype=np.float32)
    best = 0.0
    for _ in range(runs):
        start = time.perf_counter()
        session.run(None, {"a": a, "b": a})
        best = max(best, 2 * size**3 / (time.perf_counter() - start) / 1e9)
    return best


def measure_one(onnx_path: str, effector: str, head: str, n: int, runs: int) -> dict:
    """Latency and peak memory of one network, in this process (run as a child)."""
    from service.grasping.inference import AffordanceModel

    rss_before = _peak_rss_kib()
    model = AffordanceModel(Path(onnx_path), effector, head)
    rng = np.random.default_rng(0)
    cloud = (
        rng.uniform([-0.3, -0.2, 0], [0.3, 0.2, 0.2], (n, 3)),
        rng.uniform(0, 1, (n, 3)),
        rng.normal(size=(n, 3)),
    )
    model.scores(*cloud)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        model.scores(*cloud)
        times.append(time.perf_counter() - start)
    peak = _peak_rss_kib()
    return {
        "median_s": statistics.median(times),
        "peak_rss_mib": peak / 1024,
        "model_mib": (peak - rss_before) / 1024,
    }


def _peak_rss_kib() -> int:
    """This process's peak resident memory (VmHWM: unlike ru_maxrss, not inherited across
    fork and exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def child(path: Path, effector: str, head: str, n: int, runs: int) -> dict:
    """`measure_one` in a fresh process, so that peak memory is this network's alone."""
    command = [sys.executable, __file__, "--one", str(path), effector, head]
    out = subprocess.run(
        [*command, "--points", str(n), "--runs", str(runs)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    if out.returncode:
        raise SystemExit(f"measuring {path} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--points", type=int, default=DEFAULT_NUM_POINTS)
    parser.add_argument("--skip-paper", action="store_true", help="leave out the paper variant")
    parser.add_argument("--one", nargs=3, metavar=("ONNX", "EFFECTOR", "HEAD"), help="internal")
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure_one(*args.one, args.points, args.runs)))
        return
    import onnxruntime as ort
    import torch

    from service.grasping.model_card import find_cards
    from training.gcn.deepgcn import gripper_model, suction_model
    from training.gcn.onnx_export import export

    peak = matmul_peak()
    n = args.points
    print(
        f"# onnxruntime {ort.__version__}, {os.cpu_count()} cores, {n} points, median of "
        f"{args.runs}; float32 matmul peak measured {peak:.0f} GFLOP/s"
    )
    print("| network | latency s | GFLOP | GFLOP/s achieved | peak RSS MiB | of it the network |")
    print("|---|---|---|---|---|---|")
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as folder:
        for name, (effector, variant, head) in CONFIGS.items():
            if args.skip_paper and variant == "paper":
                continue
            model = (
                suction_model(variant) if effector == "suction" else gripper_model(variant, head)
            )
            path = export(model.eval(), effector, Path(folder) / f"{name}.onnx")
            _row(name, child(path, effector, head, n, args.runs), flops(effector, variant, head, n))
        shipped = find_cards(ROOT / "models") if (ROOT / "models").is_dir() else {}
        total = 0.0
        for card in shipped.values():
            figures = child(
                ROOT / "models" / card.onnx.file, card.effector, card.head, card.points, args.runs
            )
            total += figures["median_s"]
            _row(
                f"shipped {card.onnx.file} ({card.variant}, {card.head}, {card.points} points)",
                figures,
                flops(card.effector, card.variant, card.head, card.points),
            )
        if len(shipped) == 2:
            print(f"\nshipped suction + all 16 gripper angles: {total:.3f} s (target 1 s)")


def _row(name: str, figures: dict, flop: float) -> None:
    rate = flop / figures["median_s"] / 1e9
    print(
        f"| {name} | {figures['median_s']:.3f} | {flop / 1e9:.1f} | {rate:.0f} | "
        f"{figures['peak_rss_mib']:.0f} | {figures['model_mib']:.0f} |"
    )


if __name__ == "__main__":
    main()
