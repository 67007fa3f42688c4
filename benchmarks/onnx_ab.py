"""Two ONNX files of one network timed against each other on a noisy machine: the same seeded
cloud, the files' calls alternating round by round in one process (onnxruntime as the service
runs it), so that a change of the machine's speed moves both alike; and the largest difference
between their probabilities; with the CPU model and a float32 matmul peak before and after.

    git show b406a71:models/suction.onnx > /tmp/suction-before.onnx
    python benchmarks/onnx_ab.py /tmp/suction-before.onnx models/suction.onnx --effector suction
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
from model_speed import matmul_peak  # the calibration every benchmark prints

from service.core.config import DEFAULT_NUM_POINTS
from service.core.version import cpu_model
from service.grasping.inference import AffordanceModel
from training.gcn.regraph import random_cloud


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--effector", choices=["suction", "gripper"], required=True)
    parser.add_argument(
        "--head", default=None, help="per-rotation or multi-angle (default: suction's "
        "per-rotation, the gripper's multi-angle, as shipped)"
    )  # fmt: skip
    parser.add_argument("--points", type=int, default=DEFAULT_NUM_POINTS)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--calls", type=int, default=8, help="timed calls per file per round")
    args = parser.parse_args()
    head = args.head or ("per-rotation" if args.effector == "suction" else "multi-angle")
    print(f'# "{cpu_model()}"; float32 matmul peak {matmul_peak():.0f} GFLOP/s (measured now)')
    cloud = random_cloud(np.random.default_rng(0), args.points)
    models = {name: AffordanceModel(getattr(args, name), args.effector, head) for name in
              ("before", "after")}  # fmt: skip
    medians: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(args.rounds):
        for name, model in models.items():
            model.scores(*cloud)
            times = []
            for _ in range(args.calls):
                start = time.perf_counter()
                model.scores(*cloud)
                times.append((time.perf_counter() - start) * 1000)
            medians[name].append(statistics.median(times))
    worst = float(np.abs(models["before"].scores(*cloud) - models["after"].scores(*cloud)).max())
    for name, values in medians.items():
        print(
            f"{name}: {getattr(args, name)}: median {statistics.median(values):.1f} ms "
            f"(rounds: {', '.join(f'{v:.0f}' for v in values)})"
        )
    change = statistics.median(medians["after"]) / statistics.median(medians["before"]) - 1
    print(f"after against before: {change:+.0%}; largest probability difference {worst:.1e}")
    print(f"float32 matmul peak at the end: {matmul_peak():.0f} GFLOP/s")


if __name__ == "__main__":
    main()
