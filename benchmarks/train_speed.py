"""Where a training step goes: samples per second and the share of each phase (the batch's
sampling and features, the fast variant's k-NN graph, forward with the loss, backward, Adam),
per network, at each point count and torch thread count, timed on the training loop's own step
(training.gcn.train_gcn.train_step) over cached training scenes.

    python benchmarks/train_speed.py --data data [--points 2048 8192] [--threads 1 2]

Prints the CPU, its bf16 / AMX flags and this run's float32 matmul calibration beside the
figures (machines differ from session to session).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from service.core.config import PipelineConfig
from service.core.version import cpu_model
from training.data.cache import cached_scenes
from training.data.dataset import folders_by_split
from training.gcn.train_config import TrainConfig
from training.gcn.train_gcn import MODEL_NEUTRAL, PHASES, make_model, train_step

sys.path.insert(0, str(Path(__file__).resolve().parent))
from model_speed import matmul_peak  # the calibration every benchmark prints

NETWORKS = {
    "suction": {"effector": "suction"},
    "gripper multi-angle": {"effector": "gripper", "head": "multi-angle"},
}
"""The networks timed: the shipped suction network and the gripper head the service loads."""
CPU_FLAGS = ("avx512f", "avx512_bf16", "amx_bf16", "amx_int8", "avx512_vnni")


def cpu_flags() -> list[str]:
    """Which of CPU_FLAGS this CPU has (Linux /proc/cpuinfo)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return []
    flags = set(next((ln for ln in text.splitlines() if ln.startswith("flags")), "").split())
    return [f for f in CPU_FLAGS if f in flags]


class _Clock:
    """The seconds of each phase of one step, as train_step reports their ends."""

    def __init__(self) -> None:
        self.marks, self.spent = [time.perf_counter()], {}

    def __call__(self, phase: str) -> None:
        self.marks.append(time.perf_counter())
        self.spent[phase] = self.marks[-1] - self.marks[-2]


def time_steps(scenes, config: TrainConfig, steps: int, warmup: int) -> dict:
    """`steps` timed training steps after `warmup` untimed ones: samples per second and the
    median seconds of each phase."""
    torch.manual_seed(config.seed)
    model = make_model(config).train()
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    loss_fn = torch.nn.CrossEntropyLoss(ignore_index=MODEL_NEUTRAL)
    phases: dict[str, list[float]] = {p: [] for p in PHASES}
    totals = []
    for step in range(warmup + steps):
        rng = np.random.default_rng([config.seed, step])
        clock = _Clock()
        train_step(model, optimiser, loss_fn, scenes, config, rng, clock)
        if step >= warmup:
            totals.append(clock.marks[-1] - clock.marks[0])
            for phase, seconds in clock.spent.items():
                phases[phase].append(seconds)
    median_step = statistics.median(totals)
    return {
        "samples_per_s": config.batch_size() / median_step,
        "step_s": median_step,
        "phases_s": {p: statistics.median(v) for p, v in phases.items()},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a dataset with cached scenes")
    parser.add_argument("--networks", nargs="+", default=list(NETWORKS), choices=list(NETWORKS))
    parser.add_argument("--points", type=int, nargs="+", default=[2048, 8192])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--steps", type=int, default=8, help="timed steps per row")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps first")
    parser.add_argument("--scenes", type=int, default=40, help="training scenes sampled from")
    parser.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    args = parser.parse_args()

    folders = folders_by_split(args.data).get("train", [])[: args.scenes]
    if not folders:
        raise SystemExit(f"{args.data}: no train scenes")
    calibration = {
        "cpu": cpu_model(),
        "flags": cpu_flags(),
        "matmul_gflops": round(matmul_peak(), 1),
    }
    print(
        f"{calibration['cpu']}; flags {' '.join(calibration['flags']) or 'none of note'}; "
        f"float32 matmul {calibration['matmul_gflops']:.0f} GFLOP/s (this run's calibration); "
        f"torch {torch.__version__}; {len(folders)} cached training scenes"
    )
    print(
        "| network | points | threads | batch | samples/s | step s | " + " | ".join(PHASES) + " |"
    )
    print("|---" * (6 + len(PHASES)) + "|")
    rows = []
    for name in args.networks:
        for points in args.points:
            config = TrainConfig(**NETWORKS[name], points=points)
            pipeline = PipelineConfig(preprocess=config.preprocess)
            scenes = cached_scenes(folders, args.data / "cache", pipeline, 1, config.labels)
            for threads in args.threads:
                torch.set_num_threads(threads)
                row = {
                    "network": name,
                    "points": points,
                    "threads": threads,
                    "batch": config.batch_size(),
                    **time_steps(scenes, config, args.steps, args.warmup),
                }
                rows.append(row)
                shares = " | ".join(
                    f"{100 * row['phases_s'][p] / row['step_s']:.0f} %" for p in PHASES
                )
                print(
                    f"| {name} | {points} | {threads} | {row['batch']} | "
                    f"{row['samples_per_s']:.2f} | {row['step_s']:.2f} | {shares} |",
                    flush=True,
                )
    if args.out:
        args.out.write_text(json.dumps({**calibration, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
