"""Median milliseconds of the detector's stages (the `timings_ms` every answer carries:
preprocessing stages, each end effector's scoring and pose building, the total), in-process
with the shipped models and the server's default scorers, over scenes of a dataset split (or
the bundled sample), after one warm-up request. Run:

    python benchmarks/grasp_stages.py [--data data --split val --scenes 12]
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from service.client import load_request
from service.core.scene import sample_scene_dir
from service.core.version import cpu_model
from service.grasping.detector import Detector
from service.serve.settings import ServerSettings

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, help="a graspd-data folder (default: the sample)")
    parser.add_argument("--split", default="val")
    parser.add_argument("--scenes", type=int, default=12)
    args = parser.parse_args()
    if args.data is None:
        folders = [sample_scene_dir()] * args.scenes
    else:
        from training.data.dataset import folders_by_split

        folders = folders_by_split(args.data)[args.split][: args.scenes]
    settings = ServerSettings()
    policy = {"suction": settings.suction_scorer, "gripper": settings.gripper_scorer}
    detector = Detector(ROOT / "models", policy)
    detector.detect(load_request(folders[0]))
    stages: dict[str, list[float]] = {}
    for folder in folders:
        for stage, ms in detector.detect(load_request(folder)).timings_ms.items():
            stages.setdefault(stage, []).append(ms)
    print(f"{cpu_model()}; {len(folders)} scenes; scorers {policy}")
    for stage, values in stages.items():
        print(f"{stage:>12}: {statistics.median(values):7.1f} ms median")


if __name__ == "__main__":
    main()
