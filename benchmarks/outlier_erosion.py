"""What the statistical outlier filter takes from the parts: for each scene, the points above
the support (SUPPORT_CLEARANCE_M, bin frame) before the filter, the share it removes, its
threshold (the cloud's mean distance to its neighbours plus `outlier_std_ratio` standard
deviations) and the share it would still remove were the threshold never under FLOORS_MM.

On a clean cloud (generated scenes; a low-noise camera) the floor's regular grid makes the
spread small, so the threshold falls to about 4.5 mm and the filter removes edges, steep sides
and thin parts, not just stray readings (docs/picks.md, stop 47). Run:

    python benchmarks/outlier_erosion.py SCENE_DIR [SCENE_DIR ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from service.core.config import SUPPORT_CLEARANCE_M, PipelineConfig
from service.core.scene import load_scene
from service.perception import pipeline
from service.perception.pointcloud import neighbour_distance_cut

FLOORS_MM = (6.0, 8.0)


def filtered_cloud(folder: Path, config: PipelineConfig) -> np.ndarray:
    """The (N, 3) bin-frame cloud the outlier filter is given for the scene in `folder`."""
    given: list[np.ndarray] = []
    original = pipeline.outlier_masks

    def capture(points: np.ndarray, *args) -> tuple[np.ndarray, np.ndarray]:
        given.append(points)
        return original(points, *args)

    pipeline.outlier_masks = capture
    try:
        pipeline.preprocess(load_scene(folder), config)
    finally:
        pipeline.outlier_masks = original
    return given[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", type=Path, nargs="+")
    args = parser.parse_args()
    config = PipelineConfig()
    steps = config.preprocess
    floors = " ".join(f"| removed, floor {f:g} mm" for f in FLOORS_MM)
    print(f"| scene | part points | removed | threshold (mm) {floors} |")
    print("|---|---|---|---|" + "---|" * len(FLOORS_MM))
    totals = np.zeros(2 + len(FLOORS_MM))
    for folder in args.scenes:
        points = filtered_cloud(folder, config)
        mean, threshold = neighbour_distance_cut(
            points, steps.outlier_neighbors, steps.outlier_std_ratio
        )
        part = points[:, 2] > SUPPORT_CLEARANCE_M
        removed = [int((part & (mean >= threshold)).sum())] + [
            int((part & (mean >= max(threshold, f / 1000))).sum()) for f in FLOORS_MM
        ]
        totals += [part.sum(), *removed]
        shares = " ".join(f"| {100 * r / max(part.sum(), 1):.1f} %" for r in removed[1:])
        print(
            f"| {folder.name} | {int(part.sum())} | {100 * removed[0] / max(part.sum(), 1):.1f} % "
            f"| {1000 * threshold:.2f} {shares} |"
        )
    shares = " ".join(f"| {100 * r / max(totals[0], 1):.1f} %" for r in totals[2:])
    print(f"| all | {int(totals[0])} | {100 * totals[1] / max(totals[0], 1):.1f} % | - {shares} |")


if __name__ == "__main__":
    main()
