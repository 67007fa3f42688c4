"""Counts over a dataset, read from its files: what `graspd-data stats` prints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from training.data.annotation_tools import BAD, GOOD, NEUTRAL
from training.data.dataset import scene_folders
from training.data.labelled_scene import load_labelled_scene
from training.sim.truth import TRUTH_FILE


def dataset_stats(root: Path) -> dict:
    """Scenes per split, parts per scene, suction pixel classes, gripper lines per scene."""
    splits: dict[str, int] = {}
    parts, pixels, lines_good, lines_bad = [], np.zeros(3), [], []
    for folder, split in scene_folders(root):
        splits[split] = splits.get(split, 0) + 1
        labelled = load_labelled_scene(folder)
        truth = folder / TRUTH_FILE
        if truth.exists():
            parts.append(len(json.loads(truth.read_text())["parts"]))
        for mask in labelled.suction_masks.values():
            pixels += np.bincount(mask.ravel(), minlength=3)[:3]
        if labelled.spec.gripper:
            labels = [line.label for line in labelled.gripper_lines]
            lines_good.append(labels.count(GOOD))
            lines_bad.append(labels.count(BAD))
    total = max(pixels.sum(), 1)
    on_parts = max(pixels[GOOD] + pixels[BAD], 1)
    return {
        "scenes": sum(splits.values()),
        "splits": splits,
        "parts_per_scene": _summary(parts),
        "suction_pixels": {
            "good": pixels[GOOD] / total,
            "bad": pixels[BAD] / total,
            "neutral": pixels[NEUTRAL] / total,
            "good_of_labelled": pixels[GOOD] / on_parts,
        },
        "gripper_lines_per_scene": {"good": _summary(lines_good), "bad": _summary(lines_bad)},
    }


def _summary(values: list[int]) -> dict | None:
    if not values:
        return None
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "min": int(a.min()), "max": int(a.max())}


def format_stats(stats: dict) -> str:
    """A few readable lines."""
    lines = [
        f"scenes: {stats['scenes']}  "
        + "  ".join(f"{k}: {v}" for k, v in sorted(stats["splits"].items()))
    ]
    p = stats["parts_per_scene"]
    if p:
        lines.append(f"parts per scene: mean {p['mean']:.1f}, min {p['min']}, max {p['max']}")
    s = stats["suction_pixels"]
    lines.append(
        f"suction pixels: good {100 * s['good']:.1f} %, bad {100 * s['bad']:.1f} %, neutral "
        f"{100 * s['neutral']:.1f} % (good among labelled {100 * s['good_of_labelled']:.1f} %)"
    )
    g = stats["gripper_lines_per_scene"]
    if g["good"]:
        lines.append(
            f"gripper lines per scene: good mean {g['good']['mean']:.1f} "
            f"({g['good']['min']}-{g['good']['max']}), bad mean {g['bad']['mean']:.1f} "
            f"({g['bad']['min']}-{g['bad']['max']})"
        )
    return "\n".join(lines)
