"""Median milliseconds per pipeline stage over repeated runs.

Scenes: the bundled single-view sample (640x480, rendered) and, when it is there, the real
two-camera scene `../shared/realdata/arc-twocam`. Run:

    python benchmarks/pipeline_bench.py [--runs 10] [--scene DIR ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from service.core.scene import load_scene, sample_scene_dir
from service.core.version import cpu_model
from service.perception.pipeline import preprocess

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata" / "arc-twocam"


def bench(folder: Path, runs: int) -> dict[str, float]:
    """Median ms per stage (and total) of `runs` runs after one warm-up run, plus the time to
    read and decode the scene folder (`load`, not part of the pipeline's total)."""
    scene = load_scene(folder)
    preprocess(scene)
    samples: dict[str, list[float]] = {"load": []}
    for _ in range(runs):
        start = time.perf_counter()
        scene = load_scene(folder)
        samples["load"].append((time.perf_counter() - start) * 1000)
        for stage, ms in preprocess(scene).timings_ms.items():
            samples.setdefault(stage, []).append(ms)
    return {stage: statistics.median(values) for stage, values in samples.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="timed runs per scene (default 10)")
    parser.add_argument(
        "--scene",
        type=Path,
        action="append",
        help="scene folder (default: the sample and arc-twocam)",
    )
    args = parser.parse_args()
    scenes = args.scene or [sample_scene_dir()] + ([REALDATA] if REALDATA.is_dir() else [])
    print(f"# {cpu_model()}, {os.cpu_count()} cores, median of {args.runs} runs, ms")
    for folder in scenes:
        medians = bench(folder, args.runs)
        views = len(load_scene(folder).views)
        print(
            f"{folder.name} ({views} view{'s' if views > 1 else ''}): "
            + ", ".join(f"{k} {v:.1f}" for k, v in medians.items())
        )


if __name__ == "__main__":
    main()
